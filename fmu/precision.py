"""Does a law survive single precision?  ``flexdesign export-c --real float`` measures it.

Two measurements of the float library (:mod:`flexdesign.fmu.standalone`) against the toolkit's
double-precision run of the same configuration:

* **open loop**: the float build replays the double run's readings (``trace.csv``); the
  deviation of its voltage (largest and RMS, V) and of each of the law's signals (largest,
  relative to the signal's own range) -- the signal that drifts most names where the rounding
  accumulates (an adaptation integrator, a filter state with a pole near 1);
* **closed loop**: the float controller drives the plant FMU at 1 kHz
  (:func:`flexdesign.fmu.hil.hil_run`), and the run's figures (:data:`flexdesign.metrics.METRICS`:
  tracking, voltage and tip) are compared with the double run's: the law survives when each is within
  :data:`TOLERANCE` (1 %) of its double value.

Where the rounding can accumulate is read off the law's own update: the **slow modes** of
z+ = f(z, ...) (:func:`slow_modes`: eigenvalues of its Jacobian at the first sample within a
time constant of :data:`SLOW_S` of 1, each named by the state it moves most -- an integrator
is a pole at 1, a filter or observer pole near 1 a slow one).  Float carries 24 bits: an
increment smaller than 2^-24 of the accumulated value is lost, so such a state's error grows
over the run; the report gives the growth of the open-loop deviation (its largest value in the
last tenth of the run over that in the first).  The figures in radians are also stated in
encoder counts, the resolution the law reads the angle with.

The linear check's verdict does not depend on the precision (it linearises the law's
expressions, which are the same); what single precision changes is the rounding of every
operation, which these two runs measure.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexdesign.files import write_json

__all__ = ["SLOW_S", "TOLERANCE", "PrecisionReport", "SlowMode", "closed_loop_figures",
           "single_precision", "slow_modes"]

#: Largest relative change of a figure of the run that single precision may cause.
TOLERANCE = 0.01
#: A mode of the law's update with a time constant of at least this is slow [s].
SLOW_S = 1.0
#: Figures of the run compared: their groups in :data:`flexdesign.metrics.METRICS`.
_GROUPS = ("tracking", "voltage", "tip")
#: Below this a figure is compared absolutely (a near-zero figure has no meaningful ratio).
_FLOOR = {"rad": 1e-6, "V": 1e-4, "m": 1e-7, "s": 1e-3, "V^2 s": 1e-4, "1/m": 1e-5}


@dataclass(frozen=True)
class SlowMode:
    """A slow mode of a law's state update (:func:`slow_modes`).

    Attributes
    ----------
    state : str
        The state that participates most in the mode (the largest product of its components in
        the mode's right and left eigenvectors).
    pole : complex
        The eigenvalue of the update's Jacobian (z-plane).
    time_constant_s : float
        -h / ln|pole| (inf for an integrator, |pole| = 1).
    """

    state: str
    pole: complex
    time_constant_s: float

    def describe(self) -> str:
        """``x_e_int (pole 1: an integrator)`` or ``x (pole 0.9995, 2 s)``."""
        if math.isinf(self.time_constant_s):
            return f"{self.state} (pole {abs(self.pole):.8g}: an integrator)"
        return f"{self.state} (pole {abs(self.pole):.6g}, time constant {self.time_constant_s:.3g} s)"


def slow_modes(update: Any, *, readings: np.ndarray, state: np.ndarray, params: np.ndarray,
               names: list[str], period: float) -> list[SlowMode]:
    """The slow modes of a law's sample ``update(m, z, t_k, p) -> (z+, ...)`` (a CasADi function,
    the library's ``fd_update``) at ``readings``, ``state``, t_k = 0 and ``params``: the
    eigenvalues of dz+/dz whose time constant is at least :data:`SLOW_S`, slowest first, one per
    complex pair and per state (repeated poles at 1 share a state's name once)."""
    import casadi as ca

    m = ca.SX.sym("m", update.size1_in(0))
    z = ca.SX.sym("z", update.size1_in(1))
    t = ca.SX.sym("t")
    p = ca.SX.sym("p", update.size1_in(3))
    z_next = update(m, z, t, p)[0]
    jac = ca.Function("update_jacobian", [m, z, t, p], [ca.jacobian(z_next, z)])
    a = np.asarray(jac(readings, state, 0.0, params), dtype=float)
    values, right = np.linalg.eig(a)
    # participation of state k in mode i: right[k, i] * left[i, k], independent of the states'
    # scaling (an integrator feeding a large gain still names the integrator)
    participation = np.abs(right * np.linalg.pinv(right).T)
    limit = math.exp(-period / SLOW_S)
    out: list[SlowMode] = []
    for i in np.argsort(-np.abs(values), kind="stable"):
        lam = complex(values[i])
        if abs(lam) < limit or lam.imag < 0:
            continue
        tau = math.inf if abs(lam) >= 1.0 - 1e-12 else -period / math.log(abs(lam))
        state = names[int(np.argmax(participation[:, i]))]
        if state not in {m.state for m in out}:
            out.append(SlowMode(state, lam, tau))
    return out


@dataclass(frozen=True)
class PrecisionReport:
    """What single precision does to a law (module docstring).

    Attributes
    ----------
    law : str
    u_max_abs_V, u_rms_V : float
        Open loop: the float voltage against the double one.
    signal_drift : dict of str to float
        Open loop: largest deviation of each law signal over its own range in the double run.
    growth : float
        Open loop: largest |u_float - u_double| in the last tenth of the run over that in the
        first (about 1: no accumulation; grows with the run: a slow mode accumulates rounding).
    slow : list of SlowMode
        The slow modes of the law's update (:func:`slow_modes`).
    figures : dict of str to (float, float)
        Closed loop: each figure of the double run and of the float one.
    units : dict of str to str
        The unit of each figure.
    count_rad : float, optional
        One encoder count [rad] (None: the law reads no encoder).
    """

    law: str
    duration_s: float
    u_max_abs_V: float
    u_rms_V: float
    signal_drift: dict[str, float]
    growth: float
    slow: list[SlowMode]
    figures: dict[str, tuple[float, float]]
    units: dict[str, str] = field(default_factory=dict)
    count_rad: float | None = None

    def change(self, name: str) -> float:
        """Relative change of a figure (absolute below its unit's floor)."""
        double, single = self.figures[name]
        scale = max(abs(double), _FLOOR.get(self.units.get(name, ""), 0.0))
        return abs(single - double) / scale if scale > 0 else abs(single - double)

    @property
    def failing(self) -> list[str]:
        """Figures that change by more than :data:`TOLERANCE`."""
        return [n for n in self.figures if self.change(n) > TOLERANCE]

    @property
    def survives(self) -> bool:
        """Every figure within :data:`TOLERANCE` of double."""
        return not self.failing

    def _figure(self, name: str) -> str:
        double, single = self.figures[name]
        text = f"{name} {single:.4g} against {double:.4g} ({100 * self.change(name):.2g} %"
        if self.count_rad and self.units.get(name) == "rad":
            text += f"; {abs(single - double) / self.count_rad:.2g} of an encoder count, the " \
                    f"figure {abs(double) / self.count_rad:.2g} counts"
        return text + ")"

    def summary(self) -> str:
        """A few lines: the deviations, the verdict, and where the rounding accumulates."""
        worst = max(self.signal_drift, key=self.signal_drift.get) if self.signal_drift else None
        lines = [f"single precision, {self.duration_s:g} s: open loop |u_float - u_double| <= "
                 f"{self.u_max_abs_V:.3g} V (rms {self.u_rms_V:.2g} V; last tenth of the run "
                 f"{self.growth:.2g} x the first)"
                 + (f"; largest signal drift: {worst} {100 * self.signal_drift[worst]:.3g} % of "
                    "its range" if worst else "")]
        if self.figures:
            largest = max(self.figures, key=self.change)
            lines.append(f"closed loop with the plant FMU: every figure within "
                         f"{100 * self.change(largest):.2g} % of double (largest: {largest})"
                         if self.survives else
                         f"law {self.law!r} does not survive single precision (figures more "
                         f"than {100 * TOLERANCE:g} % from double): "
                         + ", ".join(self._figure(n) for n in self.failing))
        if not self.survives:
            lines.append("why: " + ("the law's slow modes, where float's 24 bits lose the "
                                    "small increments of each sample: "
                                    + ", ".join(m.describe() for m in self.slow)
                                    if self.slow else "no slow mode in the law's update; the "
                                    "rounding of each sample alone") +
                         f"; the open-loop deviation grows {self.growth:.2g} x over the run")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        """The report as JSON-able data (``precision.json``)."""
        return {"law": self.law, "duration_s": self.duration_s, "tolerance": TOLERANCE,
                "survives": self.survives, "failing": self.failing,
                "encoder_count_rad": self.count_rad,
                "open_loop": {"u_max_abs_V": self.u_max_abs_V, "u_rms_V": self.u_rms_V,
                              "growth_last_over_first_tenth": self.growth,
                              "signal_drift": self.signal_drift},
                "slow_modes": [{"state": m.state, "pole_abs": abs(m.pole),
                                "pole_angle_rad": math.atan2(m.pole.imag, m.pole.real),
                                "time_constant_s": m.time_constant_s
                                if math.isfinite(m.time_constant_s) else None}
                               for m in self.slow],
                "closed_loop": {n: {"double": d, "float": f, "unit": self.units.get(n, ""),
                                    "relative_change": self.change(n)}
                                for n, (d, f) in self.figures.items()}}


def _figures(run: Any, params: Any) -> tuple[dict[str, float], dict[str, str]]:
    from flexdesign.metrics import METRICS, run_context

    ctx = run_context(run, params)
    out, units = {}, {}
    for m in METRICS.values():
        if m.group not in _GROUPS or not m.reported:
            continue
        worst = m.worst(m.compute(run, ctx))
        if worst is not None and math.isfinite(worst):
            out[m.name], units[m.name] = float(worst), m.unit
    return out, units


def closed_loop_figures(params: Any, hil: Any, run: Any) -> tuple[dict[str, float],
                                                                 dict[str, str]]:
    """The figures (tracking, voltage, tip: worst values) of a HIL run
    (:func:`flexdesign.fmu.hil.hil_run`) of ``params``, computed as those of the in-process
    ``run`` it is compared with (its reference; the tracking error as the law sees it, measured
    angle minus reference), and their units."""
    from flexdesign.simulate import SimulationResult

    signals = {"theta": hil["theta"], "u": hil["u"], "w_tip": hil["w_tip"],
               "w0pp": hil["w0pp"], "theta_d": run["theta_d"],
               "e": hil["theta_m"] - run["theta_d"]}
    as_run = SimulationResult(t=hil.t, signals=signals, controller=run.controller,
                              mode="sampled", wall_time_s=hil.wall_time_s, compile_time_s=0.0)
    return _figures(as_run, params)


def _growth(du: np.ndarray) -> float:
    """Largest |du| in the last tenth over that in the first (1 when both are 0)."""
    tenth = max(len(du) // 10, 1)
    first, last = float(np.max(np.abs(du[:tenth]))), float(np.max(np.abs(du[-tenth:])))
    return last / first if first > 0 else (1.0 if last == 0 else math.inf)


def _law_slow_modes(model: Any, params: Any, loop: Any, first: np.ndarray) -> list[SlowMode]:
    """:func:`slow_modes` of the library's update at its first sample (the start state, as
    ``fdc_reset`` and the first ``fdc_step`` make it)."""
    from flexdesign.fmu.standalone import state_starts

    p = np.array([v.value for v in (*model.parameters, *model.constants)], dtype=float)
    z = np.array([v.value for v in model.discrete_states], dtype=float)
    for i, v in state_starts(params, loop).items():
        z[i] = v.value
    z0 = np.asarray(model.functions["fd_start"](first, z, p), dtype=float).ravel()
    return slow_modes(model.functions["fd_update"], readings=first, state=z0, params=p,
                      names=[v.name for v in model.discrete_states], period=model.period)


def single_precision(params: Any, library: Path, *, duration: float) -> PrecisionReport:
    """Measure the float library in ``library`` (an exported folder of ``params``, with its
    trace and reference of ``duration`` seconds) against the double run; writes
    ``precision.json`` into the folder.  (A double library measures the comparison itself:
    every deviation is zero, as the host build is bit for bit.)

    Raises
    ------
    FmuExportError
        No C compiler, or the build failed.
    """
    from flexdesign.fmu.export import export_kind
    from flexdesign.fmu.hil import hil_run
    from flexdesign.fmu.standalone import build_host, library_model, read_outputs, replay
    from flexdesign.simulate import simulate

    library = Path(library)
    model, loop = library_model(params)
    double = simulate(params, duration=duration)
    with tempfile.TemporaryDirectory(prefix="flexdesign_precision_") as tmp:
        build = Path(tmp) / "build"
        shutil.copytree(library, build)
        outputs = replay(build_host(build), build / "trace.csv", build / "outputs.csv")
        reference = read_outputs(build / "reference.csv")
        trace = np.loadtxt(build / "trace.csv", delimiter=",", skiprows=1, ndmin=2)
        so = build_host(build, target="shared")
        plant = export_kind("plant", params, Path(tmp) / "plant.fmu", reference_duration=0.01,
                            with_compatibility_files=False)
        real = "float" if "typedef float fdc_real;" in \
            (build / "fdc_controller.h").read_text(encoding="utf-8") else "double"
        hil = hil_run(params, so, plant, duration=duration, real=real)
    du = outputs[:, 1] - reference[:, 1]
    names = [v.name for v in model.discrete_outputs]
    drift = {}
    for i, name in enumerate(names):
        if name in double.signals:
            span = float(np.ptp(double[name]))
            if span > 0:
                drift[name] = float(np.max(np.abs(outputs[:, 2 + i] - double[name])) / span)
    f_double, units = _figures(double, params)
    f_single, _ = closed_loop_figures(params, hil, double)
    count = next((float(v.value) for v in loop.parameters if v.name == "encoder_resolution"),
                 None)
    report = PrecisionReport(
        law=double.controller, duration_s=float(duration), u_max_abs_V=float(np.max(np.abs(du))),
        u_rms_V=float(np.sqrt(np.mean(du ** 2))), signal_drift=drift, growth=_growth(du),
        slow=_law_slow_modes(model, params, loop, trace[0]),
        figures={n: (f_double[n], f_single[n]) for n in f_double if n in f_single}, units=units,
        count_rad=count if any(v.name == "encoder_count" for v in model.inputs) else None)
    write_json(library / "precision.json", report.as_dict())
    return report
