"""The report of ``flexdesign analyze``: plots and ``analysis.json``.

:func:`analysis_data` computes everything (a plain, JSON-ready dict); :func:`write_analysis` writes
the plots (PNG, matplotlib's Agg backend) and the JSON into a folder, each file whole
(:mod:`flexdesign.files`); NaN and infinities are written as ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.controllers import get_law, law_for
from flexdesign.defaults import DELAY_SAMPLES
from flexdesign.dwells import nominal_dwells
from flexdesign.files import atomic_path, write_json
from flexdesign.params import ParameterSet

from .check import CheckResult, check_stability, convergence_plot
from .filter import FilterAnalysis, analyse_filter, filter_bode_plot
from .gainmap import GainMap, gain_map, gain_map_plot
from .linearize import POINTS, discretise, linearise
from .margins import (
    LoopAnalysis,
    PointAnalysis,
    analyse_loop,
    analyse_point,
    loop_bode_plot,
    mode_poles,
    pole_map_plot,
    root_locus_km,
    root_locus_plot,
)
from .noise import NoiseComparison, compare_noise
from .shaping import resolve_shaper
from .spillover import SpilloverRow, spillover, spillover_plot

__all__ = ["SCHEMA", "CHECK_FILE", "WrittenAnalysis", "analysis_data", "check_data", "write_analysis",
           "write_check"]

#: Identifier of the layout of ``analysis.json``.
SCHEMA = "flexdesign.analysis/1"
_DELAY = DELAY_SAMPLES
#: The file ``flexdesign check --out DIR`` writes (:func:`write_check`).
CHECK_FILE = "check.json"


def _poles(p) -> list:
    return [[float(np.real(x)), float(np.imag(x))] for x in sorted(p, key=lambda c: (c.real, c.imag))]


def _loop_json(la: LoopAnalysis) -> dict[str, Any]:
    m = la.margins
    out = {
        "closed_loop_poles": _poles(la.poles),
        "pole_plane": "z" if la.dt else "s",
        "stable": la.stability.stable,
        "marginal": la.stability.marginal,
        "max_real_part": la.stability.max_real_part,
        "least_damped_pole": la.stability.least_damped,
        "least_damping": la.stability.least_damping,
        "mode_damping": [{"mode": mp.mode, "frequency_hz": mp.frequency_hz, "damping": mp.damping,
                          "open_loop_frequency_hz": mp.open_loop_frequency_hz,
                          "energy_share": mp.participation, "hub_share": mp.hub_share}
                         for mp in la.modes],
        "worst_pole": la.worst_pole,
        "worst_pole_is": la.worst_pole_description,
        "gain_margin_db": m.gain_margin_db,
        "phase_margin_deg": m.phase_margin_deg,
        "delay_margin_s": m.delay_margin_s,
        "peak_sensitivity": m.peak_sensitivity,
        "peak_sensitivity_db": 20 * math.log10(m.peak_sensitivity) if m.peak_sensitivity > 0 else None,
        "gain_crossovers_hz": [w / (2 * math.pi) for w in m.gain_crossovers_rad_s],
        "phase_crossovers_hz": [w / (2 * math.pi) for w in m.phase_crossovers_rad_s],
    }
    if la.dt:
        out["max_abs_z"] = la.stability.max_abs_z
        out["sample_period_s"] = la.dt
        out["delay_samples"] = la.delay_samples
    return out


def _point_json(pa: PointAnalysis) -> dict[str, Any]:
    op = pa.model.point
    out = {"name": op.name, "description": op.description, "time_s": op.time,
           "theta_d_rad": op.theta_d, "theta_d_dot_rad_s": op.theta_d_dot,
           "friction_treatment": op.friction, "frozen_estimates": dict(op.estimates),
           "voltage_V": op.voltage, "controller_voltage_V": op.controller_voltage}
    continuous = pa.model.loop is not None  # a discrete-time law has no continuous-time loop
    if continuous:
        out.update(_loop_json(pa.loop("continuous")))
        out["without_strain_feedback"] = _loop_json(pa.loop("continuous_no_strain"))
        out["mode_damping_without_strain_feedback"] = out["without_strain_feedback"]["mode_damping"]
    out["sampled"] = _loop_json(pa.loop("sampled"))
    out["sampled_no_delay"] = _loop_json(pa.loop("sampled_no_delay"))
    if continuous and op.name == "dwell" and pa.model.params.friction.model == "static":
        # the branch the model takes at rest: hub locked, voltage without effect, loop open
        stuck = linearise(pa.model.params, point="dwell", friction="stuck", modes=pa.model.modes)
        la = analyse_loop(stuck.closed_loop, stuck.loop, label="continuous_stuck",
                          modal_frequencies_hz=stuck.modal_frequencies_hz,
                          energy=stuck.energy)
        out["stuck_hub"] = {"note": "Karnopp stick branch: hub locked (t_stick), no loop gain",
                            "closed_loop_poles": _poles(la.poles), "stable": la.stability.stable,
                            "marginal": la.stability.marginal,
                            "mode_damping": [{"mode": mp.mode, "frequency_hz": mp.frequency_hz,
                                              "damping": mp.damping}
                                             for mp in mode_poles(
                                                 stuck.plant,
                                                 modal_frequencies_hz=stuck.modal_frequencies_hz,
                                                 energy=stuck.energy)]}
    return out


def _filter_json(fa: FilterAnalysis) -> dict[str, Any]:
    return {"time_constant_s": fa.time_constant_s, "bandwidth_hz": fa.bandwidth_hz,
            "bandwidth_closed_form_hz": fa.bandwidth_closed_form_hz,
            "modal_frequencies_hz": [m.frequency_hz for m in fa.modes],
            "attenuation_db": [m.attenuation_db for m in fa.modes],
            "phase_deg": [m.phase_deg for m in fa.modes],
            "modes": [{"mode": m.mode, "frequency_hz": m.frequency_hz,
                       "attenuation_db": m.attenuation_db, "phase_deg": m.phase_deg}
                      for m in fa.modes]}


def _spill_json(rows: tuple[SpilloverRow, ...]) -> list[dict[str, Any]]:
    return [{"modes": r.modes, "highest_mode_hz": r.highest_mode_hz, "stable": r.stable,
             "max_real_part": r.max_real_part, "least_damped_pole": r.least_damped_pole,
             "least_damping": r.least_damping, "sampled_stable": r.sampled_stable,
             "sampled_max_abs_z": r.sampled_max_abs_z,
             "sampled_least_damped_pole": r.sampled_least_damped_pole,
             "sampled_least_damping": r.sampled_least_damping, "delay_samples": r.delay_samples}
            for r in rows]


def _convergence_json(chk: CheckResult) -> dict[str, Any]:
    tol = chk.tolerances
    return {
        "modes_used": chk.modes_used, "converged": chk.converged, "max_modes": chk.max_modes,
        "rule": ("first N whose figures at N+1 and N+2 are all within the tolerances of their "
                 "values at N, with the same stability verdict and the same crossovers"),
        "tolerances": {"gain_margin_db": tol.gain_margin_db,
                       "phase_margin_deg": tol.phase_margin_deg,
                       "delay_margin_relative": tol.delay_margin_rel,
                       "least_damping": tol.least_damping, "max_abs_z": tol.max_abs_z,
                       "lag_margin_relative": tol.lag_margin_rel,
                       "lag_margin_s": tol.lag_margin_s},
        "rows": [{"modes": row.modes, "highest_mode_hz": row.highest_mode_hz,
                  "loops": [{"point": v.point, "loop": v.loop, "stable": v.stable,
                             "gain_margin_db": v.gain_margin_db,
                             "phase_margin_deg": v.phase_margin_deg,
                             "delay_margin_s": v.delay_margin_s, "lag_margin_s": v.lag_margin_s,
                             "least_damping": v.least_damping,
                             "max_abs_z": v.max_abs_z, "worst_pole": v.worst_pole,
                             "failures": list(v.failures)} for v in row.verdicts]}
                 for row in chk.convergence],
    }


def _noise_json(nc: NoiseComparison, dwell: NoiseComparison | None) -> dict[str, Any]:
    def block(c: NoiseComparison) -> dict[str, Any]:
        return {"point": c.point,
                "predicted_rms_V": {k: v.rms_V for k, v in c.predicted.items()},
                "predicted_encoder_rms_V": {k: v.encoder_rms_V for k, v in c.predicted.items()},
                "predicted_strain_rms_V": {k: v.strain_rms_V for k, v in c.predicted.items()},
                "predicted_rms_true_estimates_V": {k: v.rms_V
                                                   for k, v in c.predicted_true_estimates.items()},
                "simulated_rms_V": dict(c.simulated_rms_V),
                "frozen_estimates": c.estimates, "friction_treatment": c.friction,
                "sources": list(c.sources),
                "simulation_duration_s": c.duration_s, "highpass_hz": c.highpass_hz}

    out = block(nc)
    some = next(iter(nc.predicted.values()))
    out["encoder_quantisation_std_rad"] = some.quantisation_std
    out["strain_noise_std_1_m"] = some.strain_std
    if "filtered" in nc.predicted:
        out["filtered"] = "controller 'adaptive' (k_D acts on s_hat, filter (24))"
        out["unfiltered"] = "controller 'unfiltered' (k_D acts on s)"
    out["method"] = ("predicted: sampled linear loop (no computation delay, as simulated) driven by "
                     "white quantisation noise (Delta^2/12) and strain noise, estimates frozen at "
                     "their simulated means; simulated: RMS of u(noisy sensors) - u(ideal sensors), "
                     "high-passed, over the point's windows (middle half of each move)")
    if dwell is not None:
        out["dwell"] = block(dwell)
    return out


def _map_json(g: GainMap) -> dict[str, Any]:
    return {"x_name": g.x_name, "y_name": g.y_name, "x": g.x, "y": g.y, "nominal": g.nominal,
            "stable": g.stable, "sampled_stable": g.sampled_stable,
            "least_damping": g.least_damping, "continuous_least_damping": g.continuous_least_damping,
            "delay_samples": g.delay_samples,
            "performance": "least damping ratio of the sampled loop's oscillatory poles"}


def check_data(chk: CheckResult) -> dict[str, Any]:
    """The check's verdict and its convergence table, JSON-ready: ``analysis.json``'s ``check``
    and ``convergence``, and ``check.json`` of ``flexdesign check``."""
    return {"check": {"passed": chk.passed, "failures": list(chk.failures),
                  "min_phase_margin_deg": chk.min_phase_margin_deg,
                  "min_gain_margin_db": chk.min_gain_margin_db,
                  "delay_samples": chk.delay_samples, "modes_used": chk.modes_used,
                  "converged": chk.converged, "lag_margin_s": chk.lag_margin_s,
                  "lag_margin_converged": chk.lag_margin_converged,
                  "lag_margin_note": ("the largest first-order lag at the plant input, beyond "
                                      "the drive's own tau_e, with which every loop still "
                                      "passes; per loop in convergence.rows"),
                  "verdicts": [v.figures() for v in chk.verdicts]},
            "convergence": _convergence_json(chk)}


def analysis_data(params: ParameterSet, *, progress: Callable[[str], None] | None = None,
                  noise_duration: float = 12.0, map_points: int = 15) -> tuple[dict[str, Any], dict]:
    """Compute the whole analysis.

    Returns
    -------
    data : dict
        JSON-ready content of ``analysis.json`` (not yet sanitised).
    objects : dict
        The result objects, for plotting (keys ``filter``, ``points``, ``locus``, ``spillover``,
        ``maps``, ``check``).
    """
    say = progress or (lambda _msg: None)
    law = law_for(params)
    paper = law.same_table(get_law("adaptive"))
    say("stability check, converged in the number of modes")
    chk = check_stability(params, delay_samples=_DELAY)
    n = chk.modes_used
    fa = locus = None
    if paper:
        say(f"filter (24) at N = {n}")
        fa = analyse_filter(params, modes=n)
    points = []
    for name in POINTS:
        say(f"operating point {name}: linearise, poles, margins (N = {n})")
        points.append(analyse_point(params, point=name, delay_samples=_DELAY, modes=n))
    if paper:
        say("root locus against k_m")
        locus = root_locus_km(params, point="dwell", modes=n)
    say("spillover N = 1..8")
    spill = spillover(params, point="dwell", delay_samples=_DELAY)
    say("the nominal run's dwells: stick and ringing")
    dwells = nominal_dwells(resolve_shaper(params)[0])
    say("noise: prediction and simulation")
    noise = compare_noise(params, point="peak_velocity", duration=noise_duration)
    noise_dwell = compare_noise(params, point="dwell", duration=noise_duration)
    maps = []
    from .gainmap import default_grid

    for xn, yn in ((("k", "k_m"), ("k_D", "T")) if paper else ()):
        say(f"gain map {xn}-{yn}")
        maps.append(gain_map(params, x_name=xn, y_name=yn,
                             x=default_grid(params, xn, points=map_points),
                             y=default_grid(params, yn, points=map_points), delay_samples=_DELAY,
                             modes=n))
    data = {
        "schema": SCHEMA,
        "parameter_set": params.name,
        "law": params.controller.law,
        "settings": {
            "modes": n,
            "modes_note": ("number of assumed modes of the linear analysis: the N at which the "
                           "check's margins converged (see 'convergence'); the noise simulation "
                           "uses the configured link.modes"),
            "simulation_modes": params.link.modes,
            "sample_rate_hz": params.sensors.sample_rate,
            "computation_delay_samples": _DELAY,
            "linearisation": ("CasADi Jacobians of flexdesign.closedloop plant and controller; "
                              "estimates frozen (adaptation removed); friction 'sliding' (viscous "
                              "slope only at rest); tanh(s/gamma_1) by its slope; see "
                              "flexdesign.analysis.linearize"),
            "without_strain_feedback": "controller's w0pp and w0pp_dot inputs disconnected",
            "drive": {"tau_e_s": params.drive.tau_e, "u_max_V": params.drive.u_max,
                      "note": "first-order lag tau_e at the plant input, in the linear models; "
                              "the voltage limit is not reached at the operating points"},
            "gauge_filter_hz": params.sensors.gauge_filter_hz,
        },
        "filter": None if fa is None else _filter_json(fa),
        "operating_points": [_point_json(pa) for pa in points],
        "root_locus_k_m": None if locus is None else {
            "values": locus.values, "nominal": locus.nominal,
            "max_real_part": [float(np.max(p.real)) for p in locus.poles]},
        "spillover": _spill_json(spill),
        "noise": _noise_json(noise, noise_dwell),
        "gain_maps": [_map_json(g) for g in maps],
        **check_data(chk),
        "dwells": dwells.as_dict(),
    }
    if not paper:
        data["not_applicable"] = ("filter (24), the root locus in k_m and the gain maps (k, k_m), "
                                  "(k_D, T) belong to the paper's law; the configured law is "
                                  f"{law.name!r}")
    objects = {"filter": fa, "points": points, "locus": locus, "spillover": spill, "maps": maps,
               "check": chk}
    return data, objects


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def _plots(objects: dict, out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    fa, points = objects["filter"], objects["points"]
    model = points[0].model
    # Bode of the loop (continuous and sampled) and of the filter
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    loops = [("continuous", model.loop)] if model.loop is not None else []
    loops += [(f"sampled, {_DELAY}-sample delay", discretise(model, delay_samples=_DELAY).loop),
              ("sampled, no delay", discretise(model, delay_samples=0).loop)]
    loop_bode_plot(loops, modal_frequencies_hz=model.modal_frequencies_hz, axes=axes)
    _save(fig, out_dir / "bode_loop.png")
    files.append("bode_loop.png")
    if fa is not None:
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        filter_bode_plot(fa, axes=axes)
        _save(fig, out_dir / "bode_filter.png")
        files.append("bode_filter.png")
    fig, ax = plt.subplots(1, 2, figsize=(12, 5))
    pole_map_plot(points, ax=ax[0])
    pole_map_plot(points[:1], ax=ax[1], labels=("continuous", "sampled", "sampled_no_delay"))
    ax[1].set_xlim(-150, 50)
    ax[1].set_ylim(-50, 1000)
    ax[1].set_title("zoom: dwell, continuous vs sampled")
    _save(fig, out_dir / "pole_map.png")
    files.append("pole_map.png")
    if objects["locus"] is not None:
        fig, ax = plt.subplots(figsize=(7, 5))
        root_locus_plot(objects["locus"], ax=ax, max_frequency_rad_s=1500.0)
        ax.set_xlim(-400, 20)
        _save(fig, out_dir / "root_locus_k_m.png")
        files.append("root_locus_k_m.png")
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    spillover_plot(objects["spillover"], axes=axes)
    _save(fig, out_dir / "spillover.png")
    files.append("spillover.png")
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    convergence_plot(objects["check"], axes=axes)
    _save(fig, out_dir / "convergence.png")
    files.append("convergence.png")
    for g in objects["maps"]:
        fig, axes = plt.subplots(1, 2, figsize=(12, 5))
        gain_map_plot(g, axes=axes)
        name = f"gain_map_{g.x_name}_{g.y_name}.png"
        _save(fig, out_dir / name)
        files.append(name)
    return files


@dataclass(frozen=True)
class WrittenAnalysis:
    """What :func:`write_analysis` wrote and the check it computed.

    Attributes
    ----------
    path : Path
        ``analysis.json``.
    plots : tuple of Path
        The plots, in the order of ``analysis.json``'s ``plots``.
    check : CheckResult
        The converged check the analysis ran at.
    """

    path: Path
    plots: tuple[Path, ...]
    check: CheckResult


def write_analysis(params: ParameterSet, out_dir: Path, *,
                   progress: Callable[[str], None] | None = None) -> WrittenAnalysis:
    """Compute the analysis and write the plots and ``analysis.json`` into ``out_dir``.

    Parameters
    ----------
    params : ParameterSet
        Parameter set to analyse.
    out_dir : Path
        Output folder (created if missing).
    progress : callable, optional
        Called with a short message before each stage.

    Returns
    -------
    WrittenAnalysis
        The paths written (``analysis.json`` and the plots) and the check.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    data, objects = analysis_data(params, progress=progress)
    if progress:
        progress("plots")
    data["plots"] = _plots(objects, out_dir)
    return WrittenAnalysis(write_json(out_dir / "analysis.json", data),
                           tuple(out_dir / name for name in data["plots"]), objects["check"])


def write_check(chk: CheckResult, params: ParameterSet, out_dir: Path) -> Path:
    """Write ``check.json`` (:data:`CHECK_FILE`): the parameter set's name, its law and
    :func:`check_data` of ``chk``, whole; returns its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return write_json(out_dir / CHECK_FILE, {"schema": SCHEMA, "parameter_set": params.name,
                                             "law": params.controller.law, **check_data(chk)})
