"""What ``flexdesign identify`` writes: the identified config, the report, the plots and the
uncertainty spec, from an :class:`~flexdesign.analysis.identify.Identification`.

Files (in ``results/identify/`` unless told otherwise), each written whole and only after the fit
succeeded:

- ``identified.toml``: a config every other command reads -- the start config's keys with the
  estimates in place (:func:`flexdesign.configtext.config_overrides`), each estimate's standard
  error as a comment;
- ``identify.json``: the estimates, their standard errors (under the sensors' error models, and
  as if the residuals were white; ``standard_errors`` says how they were computed and, for the
  static friction model, that stick-slip makes local minima), the correlation matrix, the
  singular values of the scaled sensitivity, the keys the data cannot determine, the cost, the
  fit of each log (NRMSE %, start and identified), the residuals' whiteness (Ljung-Box), the
  modes read from the data against both models', and with validation logs their fits;
- ``fit.png`` (measured against simulated hub angle and curvature, residuals), ``whiteness.png``
  (the residuals' autocorrelation), ``frf.png`` (the Welch estimates u -> theta_dot and u ->
  curvature of the first log beside the start's and the identified model's responses);
- with ``uncertainty_out``: an uncertainty spec (:mod:`flexdesign.uncertainty`) of the identified
  keys with their correlations, :func:`uncertainty_text`.

The models' outputs on a log are simulated from the initial state the fit estimated for it
(identified) or from rest at its first angle (start, and every validation log: a validation log
starts at rest, as ``flexdesign excite``'s experiments do).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..configtext import config_overrides, config_text, portable_overrides, toml_value
from ..errors import ParameterError
from ..files import write_atomic, write_json
from ..params import ParameterSet, key_info
from ..plots import save_figure
from ..rig import RigLog
from ..uncertainty import nest_overrides
from .frf import arm_frf, frf_plot, modal_estimates, model_frf, model_modes
from .identify import GAUGE_OFFSET, Identification, simulate_record
from .residuals import fit_plot, nrmse_fit, whiteness, whiteness_plot

__all__ = ["IdentifyReport", "identified_params", "identify_report", "write_identification",
           "uncertainty_text", "CHANNELS"]

#: The logged channels: name, unit, what.
CHANNELS = (("theta", "rad", "hub angle"), ("w0pp", "1/m", "gauge curvature"))
#: The angle's residual is quantisation-limited (its whiteness test not counted) while its RMS is
#: below this many times the quantisation's standard deviation Delta / sqrt(12).
QUANTISATION_LIMITED = 2.0
#: Truncation of the normals of an uncertainty spec, in standard errors on each side.
TRUNCATION_SE = 4.0


def identified_params(params: ParameterSet, ident: Identification) -> ParameterSet:
    """The configuration with the estimates in place (the gauge offset is the log's, not the
    arm's: it is left out)."""
    values = {k: v for k, v in ident.values().items() if k != GAUGE_OFFSET}
    return params.with_overrides(nest_overrides(values))


@dataclass(frozen=True)
class IdentifyReport:
    """The report of an identification (``as_dict`` is identify.json) and the series its plots
    draw."""

    data: dict[str, Any]
    series: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return self.data

    def summary(self) -> str:
        """Lines for the terminal: each estimate with its error, the fit, whiteness, warnings."""
        d = self.data
        lines = [f"identified {len(d['keys'])} key(s) from {d['samples']} samples of "
                 f"{len(d['logs'])} log(s) in {d['wall_time_s']:.1f} s ({d['solver']['status']}):"]
        width = max(len(k) for k in d["keys"])
        for k, e in d["keys"].items():
            rel = e["relative_error"]
            rel_txt = f"{100 * rel:.2g} %" if math.isfinite(rel) else "inf"
            lines.append(f"  {k:<{width}}  {e['estimate']:.6g} +- {e['standard_error']:.3g} "
                         f"{e['unit']}  ({rel_txt}; start {e['start']:.6g})"
                         + ("  UNIDENTIFIABLE" if k in d["unidentifiable"] else ""))
        for log in d["logs"]:
            fits = ", ".join(f"{c} {log['fit_percent']['identified'][c]:.1f} % (start "
                             f"{log['fit_percent']['start'][c]:.1f} %)" for c, _, _ in CHANNELS)
            lines.append(f"  fit of {log['name']}: {fits}")
        for log in d.get("validation", []):
            fits = ", ".join(f"{c} {log['fit_percent']['identified'][c]:.1f} % (start "
                             f"{log['fit_percent']['start'][c]:.1f} %)" for c, _, _ in CHANNELS)
            lines.append(f"  validation on {log['name']}: {fits}")
        white = d["whiteness"]
        bad = [c for c, w in white.items() if not w["white"] and w["counts"]]
        limited = [c for c, w in white.items() if not w["counts"]]
        lines.append("  residuals: " + ("white (Ljung-Box" + (
            f"; {', '.join(limited)} within its quantisation, not tested)" if limited else ")")
            if not bad else
                                         "NOT white in " + ", ".join(
                                             f"{c} (p = {white[c]['p_value']:.2g})" for c in bad)
                                         + ": the model misses something the data hold "
                                           "(structure, N, friction model), so the errors "
                                           "above are too small"))
        for k, why in d["unidentifiable"].items():
            lines.append(f"  {k}: unidentifiable from these data: {why}")
        if d["standard_errors"]["local_minima_with_stick_slip"]:
            lines.append("  note: with stick-slip friction the cost has local minima (a small "
                         "change of the keys makes or unmakes a stick event); the restarts leave "
                         "most of them, not all, and in one the errors above do not cover the "
                         "truth (docs/identify.md measures how often)")
        if not d["solver"]["stationary"]:
            lines.append("  WARNING: the fit stopped at a kink of the cost (stick-slip switches "
                         "the friction there), not at a stationary point: the estimates may lie "
                         "further from the optimum than their errors say; a log with less "
                         "sticking (larger reversals, flexdesign excite --amplitude) or more "
                         "--starts helps")
        return "\n".join(lines)


def _fits(rec: RigLog, start: np.ndarray, identified: np.ndarray) -> dict[str, dict[str, float]]:
    measured = {"theta": rec.theta, "w0pp": rec.gauge}
    return {label: {c: nrmse_fit(measured[c], y[i]) for i, (c, _, _) in enumerate(CHANNELS)}
            for label, y in (("start", start), ("identified", identified))}


def identify_report(params: ParameterSet, ident: Identification, records: list[RigLog], *,
                    validate: list[RigLog] | None = None, sources: list[str] | None = None
                    ) -> IdentifyReport:
    """The report of ``ident`` (module docstring) with the models simulated on every log."""
    final = identified_params(params, ident)
    offset = ident.values().get(GAUGE_OFFSET, 0.0)
    keys = {}
    for i, k in enumerate(ident.keys):
        est, se = float(ident.estimate[i]), float(ident.standard_error[i])
        keys[k.key] = {"estimate": est, "standard_error": se,
                       "standard_error_white": float(ident.standard_error_white[i]),
                       "relative_error": se / abs(est) if est else math.inf,
                       "start": k.start, "unit": k.unit, "bounds": [k.lower, k.upper]}
    logs, series, residual = [], [], {c: [] for c, _, _ in CHANNELS}
    for rec, x0 in zip(records, ident.initial_states, strict=True):
        start = simulate_record(params, rec)
        fitted = simulate_record(final, rec, x0=x0)
        fitted[1] += offset
        for i, (c, _, _) in enumerate(CHANNELS):
            residual[c].append((rec.theta, rec.gauge)[i] - fitted[i])
        logs.append({"name": rec.name, "samples": len(rec), "duration_s": float(rec.t[-1] - rec.t[0]),
                     "initial_state": x0.tolist(), "fit_percent": _fits(rec, start, fitted)})
        series.append({"record": rec, "start": start, "identified": fitted})
    tests = {c: whiteness(np.concatenate(r)) for c, r in residual.items()}
    # the encoder's quantisation error follows the angle, so it is not white however right the
    # model: the angle's test counts only where its residual is beyond the quantisation's
    rms = {c: float(np.sqrt(np.mean(np.concatenate(r) ** 2))) for c, r in residual.items()}
    counts = {"theta": rms["theta"] > QUANTISATION_LIMITED * ident.noise[0], "w0pp": True}
    validation = []
    for rec in validate or []:
        start = simulate_record(params, rec)
        fitted = simulate_record(final, rec)
        fitted[1] += offset
        validation.append({"name": rec.name, "samples": len(rec),
                           "fit_percent": _fits(rec, start, fitted)})
    first = records[0]
    frf = arm_frf(first.t, first.u, theta=first.theta, w0pp=first.gauge)
    modes_data = _modes_from_data(frf["w0pp"], params)
    data = {
        "config": {"source": (sources or ["(preset)"])[0], "preset": params.name},
        "keys": keys,
        "correlation": {"keys": list(keys), "matrix": ident.correlation.tolist()},
        "singular_values": ident.singular_values.tolist(),
        "unidentifiable": ident.unidentifiable,
        "cost": {"identified": ident.cost, "start": ident.start_cost,
                 "variance_factor": ident.variance_factor},
        "noise": {"theta_rad": float(ident.noise[0]), "w0pp_per_m": float(ident.noise[1])},
        "samples": ident.samples,
        "wall_time_s": ident.wall_time_s,
        "solver": {"status": ident.status, "iterations": ident.iterations, "starts": ident.starts,
                   "stationary": ident.stationary,
                   "method": "multiple shooting, IPOPT with a Gauss-Newton Hessian "
                             "(flexdesign.analysis.identify)"},
        "standard_errors": {
            "method": "linearised at the estimate, under the sensors' error models: the "
                      "encoder's quantisation error of the fitted angle, the gauge's white "
                      "noise (flexdesign.analysis.identify); standard_error_white: as if the "
                      "residuals were white",
            "local_minima_with_stick_slip": params.friction.model == "static"},
        "logs": logs,
        "whiteness": {c: {"white": bool(w.white), "p_value": float(w.p_value),
                          "ljung_box": float(w.ljung_box), "lags": int(w.lags[-1]),
                          "outside_band": float(w.outside), "residual_rms": rms[c],
                          "counts": bool(counts[c])} for c, w in tests.items()},
        "residuals_white": all(w.white for c, w in tests.items() if counts[c]),
        "modes": {"data": [_mode(m) for m in modes_data],
                  "start": [_mode(m) for m in model_modes(params)],
                  "identified": [_mode(m) for m in model_modes(final)]},
    }
    if validation:
        data["validation"] = validation
    return IdentifyReport(data, {"logs": series, "whiteness": tests, "frf": frf,
                                 "modes": modes_data, "start": params, "identified": final})


def _modes_from_data(frf, params: ParameterSet) -> list:
    """The modes of the data, each looked for in a band of 0.6 to 1.4 times the start model's
    frequency of it (a mode the record does not resolve, or the input does not excite, is left
    out): a search without bands can take a bump of noise above the excited band for a mode."""
    out = []
    for m in model_modes(params):
        band = (0.6 * m.frequency_hz, min(1.4 * m.frequency_hz, frf.f[-1]))
        try:
            out += modal_estimates(frf, bands=[band])
        except ParameterError:
            continue
    return out


def _mode(m) -> dict[str, float]:
    return {"frequency_hz": float(m.frequency_hz), "damping": float(m.damping)}


def uncertainty_text(ident: Identification, params: ParameterSet, *, runs: int = 100,
                     seed: int = 0) -> str:
    """An uncertainty spec of the identified keys: normals at the estimates with the standard
    errors, truncated at ``TRUNCATION_SE`` errors and inside each key's admissible range,
    drawn together with the fit's correlations (the spec's ``[correlation]`` table, a Gaussian
    copula); the keys the data cannot determine are left out (named)."""
    names = [k.key for k in ident.keys]
    left = [k for k in names if k in ident.unidentifiable or k == GAUGE_OFFSET]
    kept = [i for i, k in enumerate(names) if k not in left]
    lines = ["# Uncertainty of the identified keys (flexdesign identify): normal at the estimate "
             "with its standard error,",
             f"# truncated at +-{TRUNCATION_SE:g} errors, drawn with the fit's correlations."]
    if left:
        lines.append("# Left out (not a key of the arm, or not determined by the data): "
                     + ", ".join(left))
    lines += ["", f"runs = {runs}", f"seed = {seed}", 'noise = "per-run"', ""]
    for i in kept:
        k = ident.keys[i]
        est, se = float(ident.estimate[i]), float(ident.standard_error[i])
        info = key_info(params, k.key)
        low, high = est - TRUNCATION_SE * se, est + TRUNCATION_SE * se
        if info.min is not None:
            low = max(low, info.min if not info.min_exclusive else info.min + 1e-6 * abs(est))
        if info.max is not None:
            high = min(high, info.max)
        lines += [f"[{k.key}]", 'distribution = "normal"', f"mean = {toml_value(est)}",
                  f"std = {toml_value(se)}", f"low = {toml_value(low)}",
                  f"high = {toml_value(high)}", ""]
    if len(kept) > 1:
        corr = ident.correlation[np.ix_(kept, kept)]
        # a correlation of +-1 to the last digit is not positive definite: shrink towards the
        # identity by the least amount that makes it so
        shrink = 0.0
        while np.linalg.eigvalsh((1 - shrink) * corr + shrink * np.eye(len(kept))).min() <= 1e-9:
            shrink = max(2 * shrink, 1e-6)
        corr = (1 - shrink) * corr + shrink * np.eye(len(kept))
        rows = ",\n          ".join("[" + ", ".join(f"{v:.6f}" if i != j else "1.0"
                                                     for j, v in enumerate(row)) + "]"
                                     for i, row in enumerate(corr))
        lines += ["[correlation]  # of the estimates (identify.json has them to the last digit)",
                  "keys = [" + ", ".join(f'"{names[i]}"' for i in kept) + "]",
                  f"matrix = [{rows}]", ""]
    return "\n".join(lines)


def write_identification(out: Path, *, params: ParameterSet, ident: Identification,
                         report: IdentifyReport, uncertainty_out: Path | None = None) -> list[Path]:
    """Write identified.toml, identify.json, fit.png, whiteness.png, frf.png into ``out`` (and
    the uncertainty spec): the paths written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    final = report.series["identified"]
    errors = ident.errors()
    if ident.unidentifiable:  # an undetermined key keeps its start value, never the fit's
        keep = {k: report.data["keys"][k]["start"] for k in ident.unidentifiable}
        final = final.with_overrides(nest_overrides(keep))
    flat = portable_overrides(config_overrides(final), out)  # a law file relative to out
    notes = {k: f"+- {errors[k]:.3g} (start {report.data['keys'][k]['start']:.6g})"
             for k in errors if k in flat}
    head = ("Identified by `flexdesign identify` from "
            + ", ".join(log["name"] for log in report.data["logs"])
            + f" ({ident.samples} samples); estimates with their standard errors.\n"
            + (f"Unidentifiable (kept at the start value): {', '.join(ident.unidentifiable)}\n"
               if ident.unidentifiable else "")
            + (f"The log's gauge offset {ident.values()[GAUGE_OFFSET]:.4g} 1/m is in identify.json "
               "(a property of the log, not of the arm).\n" if GAUGE_OFFSET in errors else "")
            + "  flexdesign check --config identified.toml")
    paths = [write_atomic(out / "identified.toml", config_text(flat, head=head,
                                                                 notes=notes).encode()),
             write_json(out / "identify.json", report.as_dict())]
    logs = report.series["logs"]
    first = logs[0]
    rec = first["record"]
    fig = fit_plot(rec.t, {"theta": rec.theta, "w0pp": rec.gauge},
                   {label: {"theta": first[label][0], "w0pp": first[label][1]}
                    for label in ("start", "identified")},
                   units={"theta": "rad", "w0pp": "1/m"})
    paths.append(save_figure(fig, out / "fit.png"))
    paths.append(save_figure(whiteness_plot({f"{c}, identified": w for c, w in
                                             report.series["whiteness"].items()}),
                             out / "whiteness.png"))
    frf = report.series["frf"]
    for name, est in frf.items():
        models = {label: model_frf(report.series[label], est.f, output=name)
                  for label in ("start", "identified")}
        paths.append(save_figure(frf_plot(est, models=models,
                                          modal=report.series["modes"] if name == "w0pp" else (),
                                          title=f"u -> {name}: data and models"),
                                 out / f"frf_{name}.png"))
    if uncertainty_out is not None:
        paths.append(write_atomic(Path(uncertainty_out),
                                  uncertainty_text(ident, params).encode()))
    return paths
