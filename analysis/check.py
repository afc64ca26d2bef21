"""Stability check of a gain set: every operating point, continuous and sampled loop, with margins.

:func:`check_stability` linearises the loop at every operating point of :data:`analysis.linearize.POINTS`
and requires, for the continuous-time loop and for the sampled-data loop (ZOH at the configured
sampling rate, the sensor model, ``delay_samples`` of computation delay):

- asymptotic stability (all closed-loop poles strictly inside the stability region);
- |gain margin| >= ``min_gain_margin_db`` (when the phase crosses -180 deg at all);
- phase margin >= ``min_phase_margin_deg`` (when |L| crosses 1 at all).

It returns a :class:`CheckResult` with one readable reason per failure instead of raising; invalid
input (parameters, options) raises :class:`flexdesign.errors.ParameterError` or a subclass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexdesign.params import ParameterSet

from .errors import AnalysisInputError
from .linearize import POINTS
from .margins import LoopAnalysis, analyse_point

__all__ = ["DEFAULT_MIN_PHASE_MARGIN_DEG", "DEFAULT_MIN_GAIN_MARGIN_DB", "LoopVerdict", "CheckResult",
           "check_stability"]

#: Default required phase margin, deg (the classic 30 deg of a robust single loop).
DEFAULT_MIN_PHASE_MARGIN_DEG = 30.0
#: Default required gain margin, dB (a factor of 2).
DEFAULT_MIN_GAIN_MARGIN_DB = 6.0


@dataclass(frozen=True)
class LoopVerdict:
    """Check of one loop at one operating point.

    Attributes
    ----------
    point, loop : str
        Operating point and loop label (``continuous`` or ``sampled``).
    stable : bool
        Closed loop asymptotically stable.
    gain_margin_db, phase_margin_deg, delay_margin_s : float or None
        Margins (None: no crossover of that kind).
    failures : tuple of str
        Reasons this loop fails (empty when it passes).
    """

    point: str
    loop: str
    stable: bool
    gain_margin_db: float | None
    phase_margin_deg: float | None
    delay_margin_s: float | None
    failures: tuple[str, ...]


@dataclass(frozen=True)
class CheckResult:
    """Outcome of :func:`check_stability`.

    Attributes
    ----------
    passed : bool
        True when no loop fails.
    failures : tuple of str
        One readable reason per failure.
    verdicts : tuple of LoopVerdict
        Per point and loop.
    min_phase_margin_deg, min_gain_margin_db : float
        Requirements applied.
    delay_samples : int
        Computation delay assumed in the sampled loop.
    """

    passed: bool
    failures: tuple[str, ...]
    verdicts: tuple[LoopVerdict, ...]
    min_phase_margin_deg: float
    min_gain_margin_db: float
    delay_samples: int

    def summary(self) -> str:
        """Human-readable multi-line summary (one line per loop, then the verdict)."""
        lines = [f"stability check (phase margin >= {self.min_phase_margin_deg:g} deg, "
                 f"gain margin >= {self.min_gain_margin_db:g} dB, sampled loop with "
                 f"{self.delay_samples}-sample computation delay)"]
        for v in self.verdicts:
            lines.append(f"  {v.point:14s} {v.loop:10s} {'stable' if v.stable else 'UNSTABLE':8s} "
                         f"GM {_fmt(v.gain_margin_db, 'dB')}  PM {_fmt(v.phase_margin_deg, 'deg')}  "
                         f"DM {_fmt(None if v.delay_margin_s is None else 1e3 * v.delay_margin_s, 'ms')}"
                         f"  {'ok' if not v.failures else 'FAIL'}")
        if self.passed:
            lines.append("PASSED")
        else:
            lines.append(f"FAILED ({len(self.failures)} problem(s)):")
            lines += [f"  - {f}" for f in self.failures]
        return "\n".join(lines)


def _fmt(value: float | None, unit: str) -> str:
    return "  none" if value is None else f"{value:6.2f} {unit}"


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
            or value < 0:
        raise AnalysisInputError(f"{name}: must be a finite number >= 0, got {value!r}")
    return float(value)


def _verdict(point: str, la: LoopAnalysis, label: str, min_pm: float, min_gm: float,
             describe: str) -> LoopVerdict:
    m = la.margins
    fails = []
    where = f"{point}, {describe}"
    if not la.stability.stable:
        worst = max(la.poles, key=lambda p: abs(p) if la.dt else p.real)
        what = (f"pole |z| = {abs(worst):.6g}" if la.dt else f"pole Re(s) = {worst.real:.4g} 1/s")
        mode = [mp for mp in la.modes if mp.damping <= 0]
        extra = (f"; mode {mode[0].mode} at {mode[0].frequency_hz:.1f} Hz has damping "
                 f"{mode[0].damping:.3g}") if mode else ""
        kind = "marginally stable" if la.stability.marginal else "unstable"
        fails.append(f"{where}: closed loop {kind} ({what}{extra})")
    if m.phase_margin_deg is not None and m.phase_margin_deg < min_pm:
        w = m.gain_crossovers_rad_s[list(m.phase_margins_deg).index(min(m.phase_margins_deg))]
        fails.append(f"{where}: phase margin {m.phase_margin_deg:.1f} deg < {min_pm:g} deg "
                     f"(gain crossover {w / (2 * math.pi):.1f} Hz)")
    if m.gain_margin_db is not None and abs(m.gain_margin_db) < min_gm:
        fails.append(f"{where}: gain margin {m.gain_margin_db:.1f} dB, |GM| < {min_gm:g} dB")
    return LoopVerdict(point=point, loop=label, stable=la.stability.stable,
                       gain_margin_db=m.gain_margin_db, phase_margin_deg=m.phase_margin_deg,
                       delay_margin_s=m.delay_margin_s, failures=tuple(fails))


def check_stability(params: ParameterSet, *,
                    min_phase_margin_deg: float = DEFAULT_MIN_PHASE_MARGIN_DEG,
                    min_gain_margin_db: float = DEFAULT_MIN_GAIN_MARGIN_DB,
                    delay_samples: int = 1, sampled: bool = True, modes: int | None = None,
                    controller: str = "adaptive") -> CheckResult:
    """Check stability and margins at every operating point (module docstring).

    Parameters
    ----------
    params : ParameterSet
        Gain set and plant to check.
    min_phase_margin_deg : float
        Required phase margin, deg (default 30).
    min_gain_margin_db : float
        Required |gain margin|, dB (default 6).
    delay_samples : int
        Computation delay of the sampled loop, samples (default 1; the core's simulation has 0).
    sampled : bool
        Also check the sampled-data loop (default True).
    modes : int, optional
        Number of assumed modes (default ``params.link.modes``).
    controller : str
        Controller variant.

    Returns
    -------
    CheckResult
    """
    min_pm = _number("min_phase_margin_deg", min_phase_margin_deg)
    min_gm = _number("min_gain_margin_db", min_gain_margin_db)
    h = params.sensors.period
    verdicts = []
    for point in POINTS:
        pa = analyse_point(params, point=point, controller=controller, modes=modes,
                           delay_samples=delay_samples,
                           loops=("continuous", "sampled") if sampled else ("continuous",))
        verdicts.append(_verdict(point, pa.loop("continuous"), "continuous", min_pm, min_gm,
                                 "continuous loop"))
        if sampled:
            desc = (f"sampled loop ({1 / h:g} Hz, ZOH, {delay_samples}-sample delay)")
            verdicts.append(_verdict(point, pa.loop("sampled"), "sampled", min_pm, min_gm, desc))
    failures = tuple(f for v in verdicts for f in v.failures)
    return CheckResult(passed=not failures, failures=failures, verdicts=tuple(verdicts),
                       min_phase_margin_deg=min_pm, min_gain_margin_db=min_gm,
                       delay_samples=delay_samples)
