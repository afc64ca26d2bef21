"""Stability check of a gain set: every operating point, continuous and sampled loop, with margins,
converged in the number of assumed modes.

:func:`check_stability` linearises the loop at every operating point of
:data:`flexdesign.analysis.linearize.POINTS` and requires, for the continuous-time loop and for the
sampled-data loop (ZOH at the configured sampling rate, the sensor model, ``delay_samples`` of
computation delay):

- asymptotic stability (all closed-loop poles strictly inside the stability region);
- |gain margin| >= ``min_gain_margin_db`` (when the phase crosses -180 deg at all);
- phase margin >= ``min_phase_margin_deg`` (when |L| crosses 1 at all).

Besides the margins each loop reports its lag margin (:mod:`flexdesign.analysis.lag`): the largest
first-order lag at the plant input -- a drive's electrical lag beyond the model's own -- with
which these criteria still hold (``lag_margin=False`` skips it).

Convergence in the number of modes
----------------------------------
The margins of a truncated modal model depend on the truncation N. With ``modes=None`` (the default)
the check is repeated for N = N0, N0 + 1, ... (N0 = ``params.link.modes``) up to the cap
``max_modes`` and the verdict is taken at the first N that is *converged*: for every operating point
and loop, every figure of the table (gain margin, phase margin, delay margin, least damping ratio,
and |z|max of the sampled loop) at N + 1 and at N + 2 lies within the tolerance of its value at N
(:data:`DEFAULT_TOLERANCES`: 0.5 dB or 5 % of the gain margin, whichever is larger, 0.5 deg, 5 % of
the delay margin, 0.005 in damping ratio, 0.001 in |z|), the stability verdict is the same, and a
crossover that exists at N exists at N + 1 and N + 2 (and vice versa). Two added modes, not one,
because a mode entering near the Nyquist frequency of the sampled loop can leave one step unchanged
and move the next. When no N up to ``max_modes - 2`` is converged the check fails with its own
message (and reports the figures at ``max_modes``). The lag margins are computed at every N too and
held to 5 % or 0.05 ms, whichever is larger, over the window of the N used
(:attr:`CheckResult.lag_margin_converged`); a figure, not a criterion, they neither fail the check
nor move the N used, so a study that skips them reaches the same verdicts. ``modes=N`` checks that
N only (no convergence study).

It returns a :class:`CheckResult` with one readable reason per failure instead of raising; invalid
input (parameters, options) raises :class:`flexdesign.errors.ParameterError` or a subclass.

How the rows are computed
-------------------------
Each operating point is linearised once, at the cap N (``max_modes``, or N itself for a fixed-N
check when it is larger), and the loops of every N visited are that model truncated to N modes
(:mod:`flexdesign.analysis.truncation`: the first N assumed modes do not depend on N, so this is
exact up to rounding).  Each loop is then analysed from its matrices: the eigenvalues of the
closed loop for the verdict, and the crossovers from two eigenvalue problems of the loop's size
(:mod:`flexdesign.analysis.crossovers`) instead of frequency sweeps; no ``control.StateSpace`` is
built per N.  What the poles are - the eigenvectors, the energy shares, the assignment of the
modes - is computed only when a failure's text or a verdict's ``worst_pole`` is read
(:class:`~flexdesign.analysis.poles.PoleNames`, :class:`Instability`): a study that needs the
verdicts (``tune``, ``robustness``) never pays for it.  Likewise each loop of a row is analysed
when it is first read (:class:`LazyVerdicts`): a window of the convergence study stops at the
first figure that moves, so the rows below the N used are mostly never analysed unless the table
is read (``flexdesign check`` prints it, so it reads them all).  And a point whose loops equal
those of an earlier point to the bit (:meth:`~flexdesign.analysis.truncation.LoopFamily.same_loops`:
the dwell and the peak velocity of the paper's law; not of pd_strain and lqg, whose Coulomb
feed-forward tanh(theta_d_dot/gamma_ff) has another slope at the two) takes that point's analysis
and lag margins instead of computing them again.  A fixed-N check truncates the cap
model too, so its verdicts are those of a converged check with the same cap at that N, bit for
bit.  The reference computation - a linearisation per N and margins from frequency sweeps
(:func:`flexdesign.analysis.margins.analyse_point`), ``_sweep_rows`` - gives the same verdicts and
margins to ~1e-9 dB / deg (``tests/analysis/test_check_eigen.py``); only the name of a pole whose
eigenvector is ill-conditioned (the near-marginal pole of the hub integrator, whose hub share
rounding decides) may differ, as it does between two roundings of the reference itself.

Cost: ``benchmarks/check.py`` times the converged and the fixed-N check against the reference
computation in the same run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

from flexdesign import defaults
from flexdesign.params import ParameterSet
from flexdesign.schema import CHECK_CRITERIA, MAX_MODES, FieldInfo, check

from .crossovers import eigenvalues
from .errors import AnalysisInputError
from .lag import loop_lag_margin
from .linearize import POINTS, LinearModel, linearise
from .margins import LoopAnalysis, Margins, Stability, analyse_point, eigen_margins, stability
from .operating_points import jacobian_problems, point_lines, point_problems
from .poles import PoleNames
from .truncation import loop_family

__all__ = ["DEFAULT_MIN_PHASE_MARGIN_DEG", "DEFAULT_MIN_GAIN_MARGIN_DB", "DEFAULT_MAX_MODES",
           "Tolerances", "DEFAULT_TOLERANCES", "Instability", "LoopVerdict", "LazyVerdicts",
           "ConvergenceRow", "CheckResult",
           "check_stability", "convergence_plot"]

#: Default required phase margin, deg (:data:`flexdesign.defaults.MIN_PHASE_MARGIN_DEG`).
DEFAULT_MIN_PHASE_MARGIN_DEG = defaults.MIN_PHASE_MARGIN_DEG
#: Default required gain margin, dB (:data:`flexdesign.defaults.MIN_GAIN_MARGIN_DB`).
DEFAULT_MIN_GAIN_MARGIN_DB = defaults.MIN_GAIN_MARGIN_DB
#: Default cap of the convergence study in the number of modes
#: (:data:`flexdesign.defaults.MAX_CHECK_MODES`).
DEFAULT_MAX_MODES = defaults.MAX_CHECK_MODES


@dataclass(frozen=True)
class Tolerances:
    """How much a figure may move over two added modes and still count as converged.

    Attributes
    ----------
    gain_margin_db : float
        Absolute, dB.
    gain_margin_rel : float
        Relative to |gain margin| at N; the larger of the two limits applies.  A gain margin far
        above any requirement (a continuous loop's 70 dB, say) moves by a dB or two as modes are
        added without its verdict depending on the truncation; the absolute 0.5 dB alone would
        call such a loop unconverged.
    phase_margin_deg : float
        Absolute, deg.
    delay_margin_rel : float
        Relative to the delay margin at N.
    least_damping : float
        Absolute, damping ratio (half the preset's structural damping 0.01: the least-damped pole of
        the continuous loop is the highest modelled mode, whose damping falls towards the
        structural damping as N grows).
    max_abs_z : float
        Absolute, |z| of the sampled loop (1e-3 is 1 1/s of Re(s) at 1 kHz).
    lag_margin_rel : float
        Relative to the lag margin at N.
    lag_margin_s : float
        Absolute, s; the larger of the two limits applies.  A lag margin is the lag at which a
        margin reaches its limit, so near the limit (a GM of 6.2 dB against 6) it is small and moves
        by tens of percent while the margin itself moves by a tenth of a dB; 0.05 ms is the phase
        tolerance 0.5 deg at a 28 Hz crossover.
    """

    gain_margin_db: float = 0.5
    gain_margin_rel: float = 0.05
    phase_margin_deg: float = 0.5
    delay_margin_rel: float = 0.05
    least_damping: float = 0.005
    max_abs_z: float = 1e-3
    lag_margin_rel: float = 0.05
    lag_margin_s: float = 5e-5

    def describe(self) -> str:
        """One line, e.g. for the summary."""
        return (f"{self.gain_margin_db:g} dB or {100 * self.gain_margin_rel:g} % GM, "
                f"{self.phase_margin_deg:g} deg PM, "
                f"{100 * self.delay_margin_rel:g} % DM, {self.least_damping:g} in damping, "
                f"{self.max_abs_z:g} in |z|, {100 * self.lag_margin_rel:g} % or "
                f"{1e3 * self.lag_margin_s:g} ms LM")


#: Default convergence tolerances (the values of :class:`Tolerances`).
DEFAULT_TOLERANCES = Tolerances()


@dataclass(frozen=True)
class Instability:
    """The stability failure of a loop, whose text names the pole that decides it.

    Naming the pole needs the closed loop's eigenvectors (:class:`~flexdesign.analysis.poles.PoleNames`),
    which the verdict, the margins and the convergence do not, so the text is formed when the
    failure is read (:attr:`LoopVerdict.failures`), not when the loop is checked.

    Attributes
    ----------
    where : str
        Point and loop, as the failure names them.
    marginal : bool
        Marginally stable (else unstable).
    sampled : bool
        A sampled loop (the pole is given by |z|, else by Re(s)).
    """

    where: str
    marginal: bool
    sampled: bool

    def text(self, names) -> str:
        """The failure, with the worst pole named from ``names`` (a
        :class:`~flexdesign.analysis.poles.PoleNames` or a
        :class:`~flexdesign.analysis.margins.LoopAnalysis`)."""
        worst = names.worst_pole
        what = (f"pole |z| = {abs(worst):.6g}" if self.sampled else f"pole Re(s) = {worst.real:.4g} 1/s")
        mode = [mp for mp in names.modes if worst in (mp.eigenvalue, mp.eigenvalue.conjugate())]
        if mode:
            extra = (f"; mode {mode[0].mode} (clamped {mode[0].open_loop_frequency_hz:.1f} Hz) at "
                     f"{mode[0].frequency_hz:.1f} Hz has damping {mode[0].damping:.3g}")
            if mode[0].hub_share > 0.5:
                extra += f", mostly hub motion (hub {100 * mode[0].hub_share:.0f} % of its energy)"
        else:
            extra = f"; {names.worst_pole_description}"
        return f"{self.where}: closed loop {'marginally stable' if self.marginal else 'unstable'} " \
               f"({what}{extra})"


@dataclass(frozen=True)
class LoopVerdict:
    """Check of one loop at one operating point for one number of modes.

    Attributes
    ----------
    point, loop : str
        Operating point and loop label (``continuous`` or ``sampled``).
    modes : int
        Number of assumed modes N.
    stable : bool
        Closed loop asymptotically stable.
    gain_margin_db, phase_margin_deg, delay_margin_s : float or None
        Margins (None: no crossover of that kind).
    least_damping : float or None
        Smallest damping ratio of the oscillatory closed-loop poles (sampled loop: of ln(z) / h).
    max_abs_z : float or None
        Spectral radius of the sampled closed loop (None for the continuous loop).
    reasons : tuple of (str or Instability)
        Why this loop fails (empty when it passes); :attr:`failures` is their text.
    lag_margin_s : float or None
        Largest first-order lag at the plant input with which the loop still passes, s
        (:mod:`flexdesign.analysis.lag`; 0 when it fails, None when not computed or when no lag
        up to 1 s breaks it).
    names : PoleNames or LoopAnalysis
        What the closed-loop poles are (read by :attr:`failures` and :attr:`worst_pole` only).
    """

    point: str
    loop: str
    modes: int
    stable: bool
    gain_margin_db: float | None
    phase_margin_deg: float | None
    delay_margin_s: float | None
    least_damping: float | None
    max_abs_z: float | None
    reasons: tuple[str | Instability, ...]
    lag_margin_s: float | None = None
    names: object = field(default=None, repr=False, compare=False)

    @property
    def failures(self) -> tuple[str, ...]:
        """Reasons this loop fails, as text (empty when it passes)."""
        return tuple(r if isinstance(r, str) else r.text(self.names) for r in self.reasons)

    @property
    def worst_pole(self) -> str:
        """What the pole that decides stability is (a link mode by the open-loop mode it
        continues from, hub motion, or a controller/sensor state)."""
        return self.names.worst_pole_description

    def figures(self) -> dict[str, Any]:
        """The loop's verdict as a JSON-ready row: point, loop, stable and the margins
        (``analysis.json``'s ``check.verdicts``, the notebook's table)."""
        return {"point": self.point, "loop": self.loop, "stable": self.stable,
                "gain_margin_db": self.gain_margin_db, "phase_margin_deg": self.phase_margin_deg,
                "delay_margin_s": self.delay_margin_s, "lag_margin_s": self.lag_margin_s}


class LazyVerdicts(Sequence):
    """The verdicts of one row of the convergence table, each computed when first read.

    The convergence study compares the rows loop by loop and stops a window at the first figure
    that moves, so the rows below the N used are mostly left unread by a study (``tune``,
    ``robustness``), which needs the verdicts at the N used only; the table, the report and the
    summary read them all.  A read sequence behaves as the tuple of its verdicts (equality,
    pickling).

    Parameters
    ----------
    count : int
        Number of verdicts.
    compute : callable
        ``compute(j)`` -> the verdict at position ``j``.
    """

    def __init__(self, count: int, compute: Callable[[int], LoopVerdict]) -> None:
        self._items: list[LoopVerdict | None] = [None] * count
        self._compute: Callable[[int], LoopVerdict] | None = compute

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, j):
        if isinstance(j, slice):
            return tuple(self[i] for i in range(*j.indices(len(self))))
        if not -len(self) <= j < len(self):
            raise IndexError(f"verdict {j} of {len(self)}")
        j %= len(self)
        item = self._items[j]
        if item is None:
            item = self._items[j] = self._compute(j)
            if all(x is not None for x in self._items):
                self._compute = None  # every verdict read: the loop families can go
        return item

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and tuple(self) == tuple(other)

    __hash__ = None

    def __repr__(self) -> str:
        return repr(tuple(self))

    def __reduce__(self):
        return (tuple, (tuple(self),))


@dataclass(frozen=True)
class ConvergenceRow:
    """All loop verdicts for one number of modes.

    Attributes
    ----------
    modes : int
        N.
    highest_mode_hz : float
        Clamped-hub frequency of mode N, Hz.
    verdicts : sequence of LoopVerdict
        Per point and loop (a tuple, or in the check's rows a :class:`LazyVerdicts`).
    """

    modes: int
    highest_mode_hz: float
    verdicts: Sequence[LoopVerdict]

    @property
    def passed(self) -> bool:
        """No loop fails at this N."""
        return not any(v.reasons for v in self.verdicts)


@dataclass(frozen=True)
class CheckResult:
    """Outcome of :func:`check_stability`.

    Attributes
    ----------
    passed : bool
        True when no loop fails at ``modes_used`` and (convergence study) the figures converged.
    verdicts : tuple of LoopVerdict
        Per point and loop, at ``modes_used``.
    min_phase_margin_deg, min_gain_margin_db : float
        Requirements applied.
    delay_samples : int
        Computation delay assumed in the sampled loop.
    modes_used : int
        N of ``verdicts``: the converged N, the cap when not converged, or the N asked for.
    converged : bool or None
        None for a fixed-N check (``modes=N``), else whether the figures converged by the cap.
    convergence : tuple of ConvergenceRow
        The table: one row per N visited (a single row for a fixed-N check).
    tolerances : Tolerances
        Convergence tolerances applied.
    max_modes : int
        Cap of the convergence study.
    lag_margin_converged : bool or None
        Whether every lag margin at N + 1 and N + 2 lies within its tolerance of the value at the
        N used (None: not computed, a fixed-N check, or the other figures not converged).  The lag
        margin is a figure, not a criterion: it neither fails the check nor moves the N used.
    lag_margin_note : str
        Why the lag margin is not converged ('' when it is).
    convergence_failure : str
        Why the figures did not converge by the cap ('' when they did, or for a fixed-N check).
    point_failures : tuple of str
        Why an operating point is not where the law operates (a voltage out of bounds, a state
        that is not finite, a dwell that is not an equilibrium, a Jacobian that is not finite:
        :mod:`flexdesign.analysis.operating_points`); empty when the points are consistent.  A
        point's Jacobian that is not finite leaves nothing to analyse: ``verdicts`` is then empty.
    point_lines : tuple of str
        What the summary says of the points, and what the check cannot see.
    """

    passed: bool
    verdicts: tuple[LoopVerdict, ...]
    min_phase_margin_deg: float
    min_gain_margin_db: float
    delay_samples: int
    modes_used: int = 0
    converged: bool | None = None
    convergence: tuple[ConvergenceRow, ...] = ()
    tolerances: Tolerances = field(default_factory=Tolerances)
    max_modes: int = DEFAULT_MAX_MODES
    lag_margin_converged: bool | None = None
    lag_margin_note: str = ""
    convergence_failure: str = ""
    point_failures: tuple[str, ...] = ()
    point_lines: tuple[str, ...] = ()

    @property
    def failures(self) -> tuple[str, ...]:
        """One readable reason per failure: the operating points' first, then the convergence
        failure, if any, then those of the loops at ``modes_used`` (formed when read: an
        instability names its pole)."""
        head = self.point_failures + ((self.convergence_failure,) if self.convergence_failure
                                      else ())
        return head + tuple(f for v in self.verdicts for f in v.failures)

    @property
    def lag_margin_s(self) -> float | None:
        """The smallest lag margin of the loops at ``modes_used`` (the largest drive lag with
        which the whole check still passes), s; None when not computed."""
        lags = [v.lag_margin_s for v in self.verdicts if v.lag_margin_s is not None]
        return min(lags) if lags else None

    def verdict(self, point: str, loop: str) -> LoopVerdict:
        """The verdict of ``loop`` at ``point`` (at ``modes_used``)."""
        for v in self.verdicts:
            if (v.point, v.loop) == (point, loop):
                return v
        raise KeyError(f"no verdict for {point!r}, {loop!r}")

    def headline(self) -> str:
        """The verdict in one line, ``check: PASS at N = 6 assumed modes (converged; criteria)``,
        and a line per problem when it fails (what ``flexdesign analyze`` prints)."""
        converged = {True: "converged", False: "NOT converged", None: "fixed"}[self.converged]
        lines = [f"check: {'PASS' if self.passed else 'FAIL'} at N = {self.modes_used} assumed "
                 f"modes ({converged}; phase margin >= {self.min_phase_margin_deg:g} deg, gain "
                 f"margin >= {self.min_gain_margin_db:g} dB, {self.delay_samples}-sample delay)"]
        return "\n".join(lines + [f"  - {problem}" for problem in self.failures])

    def summary(self) -> str:
        """Human-readable multi-line summary: the N used, one line per loop, then the verdict."""
        lines = [f"stability check (phase margin >= {self.min_phase_margin_deg:g} deg, "
                 f"gain margin >= {self.min_gain_margin_db:g} dB, sampled loop with "
                 f"{self.delay_samples}-sample computation delay)"]
        if not self.verdicts:
            lines.append("no loop analysed: an operating point has no linearisation")
        elif self.converged is None:
            lines.append(f"N = {self.modes_used} assumed modes (fixed; no convergence study)")
        elif self.converged:
            lines.append(f"N = {self.modes_used} assumed modes: converged (N = {self.modes_used + 1} "
                         f"and {self.modes_used + 2} within {self.tolerances.describe()})")
        else:
            lines.append(f"N = {self.modes_used} assumed modes: NOT converged by the cap "
                         f"N = {self.max_modes} (tolerances {self.tolerances.describe()})")
        for v in self.verdicts:
            lines.append(f"  {v.point:14s} {v.loop:10s} {'stable' if v.stable else 'UNSTABLE':8s} "
                         + _figures(v) + f"  {'ok' if not v.failures else 'FAIL'}")
        lines += self.point_lines
        if self.lag_margin_s is not None:
            lines.append(f"lag margin {1e3 * self.lag_margin_s:.3g} ms: the largest first-order "
                         "lag at the plant input (drive) with which every loop still passes")
            if self.lag_margin_converged is False:
                lines.append(f"  (not converged in N: {self.lag_margin_note})")
        if self.passed:
            lines.append("PASSED")
        else:
            lines.append(f"FAILED ({len(self.failures)} problem(s)):")
            lines += [f"  - {f}" for f in self.failures]
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        """The verdict first, then each loop's margins (the tables of ``report.html``)."""
        from flexdesign.htmlreport import result_html

        return result_html("check", {"check": {
            "passed": self.passed, "failures": list(self.failures), "converged": self.converged,
            "modes_used": self.modes_used, "min_phase_margin_deg": self.min_phase_margin_deg,
            "min_gain_margin_db": self.min_gain_margin_db, "delay_samples": self.delay_samples,
            "verdicts": [v.figures() for v in self.verdicts]}}, title="CheckResult")

    def convergence_table(self) -> str:
        """The convergence table as text: one line per N and loop."""
        lines = [f"{'N':>2} {'f_N Hz':>7}  {'point':14s} {'loop':10s} {'verdict':8s} figures"]
        for row in self.convergence:
            mark = " <- used" if row.modes == self.modes_used else ""
            for k, v in enumerate(row.verdicts):
                lines.append(f"{row.modes:2d} {row.highest_mode_hz:7.1f}  {v.point:14s} {v.loop:10s} "
                             f"{'stable' if v.stable else 'UNSTABLE':8s} {_figures(v)}"
                             + (mark if k == 0 else ""))
        return "\n".join(lines)


def _figures(v: LoopVerdict) -> str:
    dm = None if v.delay_margin_s is None else 1e3 * v.delay_margin_s
    out = (f"GM {_fmt(v.gain_margin_db, 'dB')}  PM {_fmt(v.phase_margin_deg, 'deg')}  "
           f"DM {_fmt(dm, 'ms')}  zeta {'  none' if v.least_damping is None else f'{v.least_damping:7.4f}'}")
    if v.max_abs_z is not None:
        out += f"  |z| {v.max_abs_z:.4f}"
    if v.lag_margin_s is not None:
        out += f"  LM {1e3 * v.lag_margin_s:.3f} ms"
    return out


def _fmt(value: float | None, unit: str) -> str:
    return "  none" if value is None else f"{value:6.2f} {unit}"


def _criterion(name: str, value: object) -> Any:
    """A criterion checked by its rule (:data:`flexdesign.schema.CHECK_CRITERIA`)."""
    return check(name, CHECK_CRITERIA[name], value, error=AnalysisInputError)


#: The rules of ``modes`` (a number of assumed modes) and of a convergence tolerance.
_MODES = FieldInfo("", "number of assumed modes", "count", max_count=MAX_MODES)
_TOLERANCE = FieldInfo("", "convergence tolerance", "nonnegative")


def _verdict(point: str, label: str, modes: int, stab: Stability, m: Margins, names, *,
             dt: float, min_pm: float, min_gm: float, describe: str) -> LoopVerdict:
    """The verdict of one loop from its stability, margins and pole names (``names``: a
    :class:`~flexdesign.analysis.poles.PoleNames`, or the reference's
    :class:`~flexdesign.analysis.margins.LoopAnalysis`)."""
    fails: list[str | Instability] = []
    where = f"{point}, {describe}"
    if not stab.stable:
        fails.append(Instability(where=where, marginal=stab.marginal, sampled=bool(dt)))
    if m.phase_margin_deg is not None and m.phase_margin_deg < min_pm:
        w = m.gain_crossovers_rad_s[list(m.phase_margins_deg).index(min(m.phase_margins_deg))]
        fails.append(f"{where}: phase margin {m.phase_margin_deg:.1f} deg < {min_pm:g} deg "
                     f"(gain crossover {w / (2 * math.pi):.1f} Hz)")
    if m.gain_margin_db is not None and abs(m.gain_margin_db) < min_gm:
        fails.append(f"{where}: gain margin {m.gain_margin_db:.1f} dB, |GM| < {min_gm:g} dB")
    return LoopVerdict(point=point, loop=label, modes=modes, stable=stab.stable,
                       gain_margin_db=m.gain_margin_db, phase_margin_deg=m.phase_margin_deg,
                       delay_margin_s=m.delay_margin_s, least_damping=stab.least_damping,
                       max_abs_z=stab.max_abs_z if dt else None, reasons=tuple(fails),
                       names=names)


def _analysed(point: str, la: LoopAnalysis, label: str, modes: int, min_pm: float,
              min_gm: float, describe: str) -> LoopVerdict:
    """:func:`_verdict` of a :class:`~flexdesign.analysis.margins.LoopAnalysis` (the reference)."""
    return _verdict(point, label, modes, la.stability, la.margins, la, dt=la.dt, min_pm=min_pm,
                    min_gm=min_gm, describe=describe)


def _sampled_loop(params: ParameterSet, delay_samples: int) -> str:
    """How the failures name the sampled loop."""
    return f"sampled loop ({1 / params.sensors.period:g} Hz, ZOH, {delay_samples}-sample delay)"


def _row(params: ParameterSet, modes: int, *, min_pm: float, min_gm: float, delay_samples: int,
         sampled: bool, controller: str, design=None, lag_margin: bool = False) -> ConvergenceRow:
    """The row of N = ``modes`` the reference way: a linearisation at that N per point and the
    margins from frequency sweeps (:func:`flexdesign.analysis.margins.analyse_point`)."""
    verdicts = []
    highest = math.nan

    def lagged(v: LoopVerdict, pa) -> LoopVerdict:
        if not lag_margin:
            return v
        return _with_lag_margin(v, pa.model, pa.loop(v.loop).margins, min_pm=min_pm,
                                min_gm=min_gm, delay_samples=delay_samples)

    for point in POINTS:
        pa = analyse_point(params, point=point, controller=controller, modes=modes,
                           delay_samples=delay_samples, design=design,
                           loops=("continuous", "sampled") if sampled else ("continuous",))
        highest = pa.model.modal_frequencies_hz[-1]
        if pa.model.loop is not None:  # a discrete-time law has no continuous-time loop
            verdicts.append(lagged(_analysed(point, pa.loop("continuous"), "continuous", modes,
                                             min_pm, min_gm, "continuous loop"), pa))
        if sampled:
            verdicts.append(lagged(_analysed(point, pa.loop("sampled"), "sampled", modes, min_pm,
                                             min_gm, _sampled_loop(params, delay_samples)), pa))
    return ConvergenceRow(modes=modes, highest_mode_hz=float(highest), verdicts=tuple(verdicts))


def _with_lag_margin(v: LoopVerdict, model, margins, *, min_pm: float, min_gm: float,
                     delay_samples: int) -> LoopVerdict:
    """``v`` with the lag margin of its loop of ``model`` (0 when the loop fails; the search
    starts from the crossovers of ``margins``, :func:`flexdesign.analysis.lag.loop_lag_margin`)."""
    if v.reasons:
        return replace(v, lag_margin_s=0.0)
    return replace(v, lag_margin_s=loop_lag_margin(
        model, v.loop, delay_samples=delay_samples, min_phase_margin_deg=min_pm,
        min_gain_margin_db=min_gm, passes=True,
        crossovers=tuple(margins.gain_crossovers_rad_s) + tuple(margins.phase_crossovers_rad_s)))


def _sweep_rows(params: ParameterSet, top: int, *, models=None,
                **kw) -> Callable[[int], ConvergenceRow]:
    """Rows by :func:`_row` (the reference; ``top`` and ``models`` are not used)."""
    return lambda modes: _row(params, modes, **kw)


def _eigen_rows(params: ParameterSet, top: int, *, min_pm: float, min_gm: float,
                delay_samples: int, sampled: bool, controller: str, design=None,
                lag_margin: bool = False, models: Mapping[str, LinearModel] | None = None
                ) -> Callable[[int], ConvergenceRow]:
    """Rows from one linearisation per point at ``top`` modes, truncated to each N
    (:mod:`flexdesign.analysis.truncation`), with the margins by eigenvalue problems
    (:func:`flexdesign.analysis.margins.eigen_margins`): what the check runs.  The lag
    margins search the truncated model (:meth:`~flexdesign.analysis.truncation.LoopFamily.linear_model`);
    ``models``: the linearisations at ``top`` by point, made already."""
    models = models or {}
    families = [(point, loop_family(params, point=point, top_modes=top, controller=controller,
                                    delay_samples=delay_samples, sampled=sampled, design=design,
                                    model=models.get(point)))
                for point in POINTS]
    desc = _sampled_loop(params, delay_samples)
    # the loops of a row in the order of its verdicts: per point, continuous then sampled
    order = [(k, label) for k, (_, family) in enumerate(families)
             for label, present in (("continuous", family.model.loop is not None),
                                    ("sampled", family.sampled is not None)) if present]
    # a point whose loops are those of an earlier point, to the bit, is analysed as that one
    source: list[int] = []
    for k, (_, family) in enumerate(families):
        source.append(next((j for j in range(k) if source[j] == j
                            and families[j][1].same_loops(family)), k))
    truncated: dict[tuple[int, int], object] = {}
    analysed: dict[tuple[int, str, int], tuple] = {}
    lags: dict[tuple[int, str, int], float | None] = {}

    def analysis(k: int, label: str, modes: int) -> tuple:
        """(stability, margins, pole names, dt) of a loop of the family ``k`` at ``modes``."""
        if (k, modes) not in truncated:
            truncated[k, modes] = families[k][1].loops(modes)
        loops = truncated[k, modes]
        tl = loops.continuous if label == "continuous" else loops.sampled
        lam = eigenvalues(tl.closed_a)
        return (stability(lam, dt=tl.dt),
                eigen_margins(*tl.loop, dt=tl.dt, poles=tl.poles, closed_poles=lam),
                PoleNames(tl.closed_a, tl.states, dt=tl.dt,
                          modal_frequencies_hz=loops.modal_frequencies_hz, energy=loops.energy),
                tl.dt)

    def verdict(modes: int, j: int) -> LoopVerdict:
        k, label = order[j]
        key = (source[k], label, modes)
        if key not in analysed:
            analysed[key] = analysis(*key)
        stab, m, names, dt = analysed[key]
        v = _verdict(families[k][0], label, modes, stab, m, names, dt=dt, min_pm=min_pm,
                     min_gm=min_gm, describe="continuous loop" if label == "continuous" else desc)
        if lag_margin:
            if key not in lags:
                lags[key] = _with_lag_margin(v, families[key[0]][1].linear_model(modes), m,
                                             min_pm=min_pm, min_gm=min_gm,
                                             delay_samples=delay_samples).lag_margin_s
            v = replace(v, lag_margin_s=lags[key])
        return v

    def row(modes: int) -> ConvergenceRow:
        highest = families[0][1].model.modal_frequencies_hz[modes - 1]
        return ConvergenceRow(modes=modes, highest_mode_hz=float(highest),
                              verdicts=LazyVerdicts(len(order), lambda j: verdict(modes, j)))

    return row


#: How :func:`check_stability` computes its rows: ``_eigen_rows`` (``_sweep_rows`` is the
#: reference computation it is tested against, and the baseline of ``benchmarks/check.py``).
_ROWS = _eigen_rows


_FIGURES = (("gain_margin_db", "gain margin", "dB", 1.0), ("phase_margin_deg", "phase margin", "deg", 1.0),
            ("delay_margin_s", "delay margin", "ms", 1e3), ("least_damping", "least damping", "", 1.0),
            ("max_abs_z", "|z|max", "", 1.0))
#: The lag margin: held to its tolerance over the window of the N used, but a figure, not a
#: criterion: it neither fails the check nor moves the N used (so that a study that skips it,
#: such as tune, reaches the same verdicts).
_LAG_FIGURE = (("lag_margin_s", "lag margin", "ms", 1e3),)


def _moved(a: LoopVerdict, b: LoopVerdict, tol: Tolerances,
           figures: tuple = _FIGURES) -> str | None:
    """Why ``b`` (more modes) is not within tolerance of ``a``; None when it is."""
    where = f"{a.point}, {a.loop} loop"
    if a.stable != b.stable:
        return (f"{where}: {'stable' if a.stable else 'unstable'} at N = {a.modes}, "
                f"{'stable' if b.stable else 'unstable'} at N = {b.modes}")
    limits = {"gain_margin_db": tol.gain_margin_db, "phase_margin_deg": tol.phase_margin_deg,
              "least_damping": tol.least_damping, "max_abs_z": tol.max_abs_z}
    relative = {"delay_margin_s": tol.delay_margin_rel, "lag_margin_s": tol.lag_margin_rel}
    for name, text, unit, scale in figures:
        x, y = getattr(a, name), getattr(b, name)
        u = f" {unit}" if unit else ""
        if x is None and y is None:
            continue
        if x is None or y is None:
            return (f"{where}: {text} {'none' if x is None else f'{scale * x:.4g}{u}'} at "
                    f"N = {a.modes}, {'none' if y is None else f'{scale * y:.4g}{u}'} at "
                    f"N = {b.modes} (a crossover appears or disappears)")
        limit = relative[name] * abs(x) if name in relative else limits[name]
        if name == "lag_margin_s":
            limit = max(limit, tol.lag_margin_s)
        if name == "gain_margin_db":
            limit = max(limit, tol.gain_margin_rel * abs(x))
        if abs(y - x) > limit:
            return (f"{where}: {text} moved from {scale * x:.4g} to {scale * y:.4g}{u} between "
                    f"N = {a.modes} and N = {b.modes} (tolerance {scale * limit:.3g}{u})")
    return None


def _window_problem(rows: list[ConvergenceRow], tol: Tolerances,
                    figures: tuple = _FIGURES) -> str | None:
    base = rows[-3]
    for later in rows[-2:]:
        for a, b in zip(base.verdicts, later.verdicts, strict=True):
            why = _moved(a, b, tol, figures)
            if why:
                return why
    return None


def check_stability(params: ParameterSet, *,
                    min_phase_margin_deg: float = DEFAULT_MIN_PHASE_MARGIN_DEG,
                    min_gain_margin_db: float = DEFAULT_MIN_GAIN_MARGIN_DB,
                    delay_samples: int = defaults.DELAY_SAMPLES, sampled: bool = True,
                    modes: int | None = None,
                    max_modes: int = DEFAULT_MAX_MODES, tolerances: Tolerances = DEFAULT_TOLERANCES,
                    controller: str | None = None,
                    design: Mapping[str, float] | None = None,
                    lag_margin: bool = True) -> CheckResult:
    """Check stability and margins at every operating point, converged in N (module docstring).

    This is the call the batch and tuning engines make; its signature and :class:`CheckResult` are
    kept stable.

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
        None (default): converge in the number of modes from ``params.link.modes`` up to
        ``max_modes``.  An integer: check that number of modes only (what ``--modes N`` does).
    max_modes : int
        Cap of the convergence study (default 8; raised to ``params.link.modes + 2`` if smaller).
    tolerances : Tolerances
        Convergence tolerances (default :data:`DEFAULT_TOLERANCES`).
    controller : str, optional
        A law with the configured keys (default: the configured law, ``params.controller.law``).
        A discrete-time law has no continuous-time loop: only its sampled loop is checked.
    design : mapping, optional
        The law's designed values by key, held fixed instead of its design step's on ``params``:
        a controller designed on another parameter set (a study's nominal one,
        :func:`flexdesign.design.nominal_design`) checked on this plant.  Default: designed on
        ``params``.
    lag_margin : bool
        Compute each loop's lag margin (default True; :mod:`flexdesign.analysis.lag`): a figure,
        converged in N like the others, not a criterion.  False leaves it None (a study that
        needs only the verdicts, such as ``tune``, saves its cost).

    Returns
    -------
    CheckResult
        ``modes_used``, ``converged`` and ``convergence`` (the table) besides the verdicts.
    """
    min_pm = _criterion("min_phase_margin_deg", min_phase_margin_deg)
    min_gm = _criterion("min_gain_margin_db", min_gain_margin_db)
    _criterion("delay_samples", delay_samples)
    if not isinstance(tolerances, Tolerances):
        raise AnalysisInputError(f"tolerances: must be a Tolerances, got {tolerances!r}")
    for f in fields(Tolerances):
        check(f"tolerances.{f.name}", _TOLERANCE, getattr(tolerances, f.name),
              error=AnalysisInputError)
    kw = dict(min_pm=min_pm, min_gm=min_gm, delay_samples=delay_samples, sampled=sampled,
              controller=controller, design=design, lag_margin=bool(lag_margin))
    common = dict(min_phase_margin_deg=min_pm, min_gain_margin_db=min_gm,
                  delay_samples=delay_samples, tolerances=tolerances)
    if modes is not None:
        n = check("modes", _MODES, modes, error=AnalysisInputError)
        cap = max(n, _criterion("max_modes", max_modes))
    else:
        n = None
        cap = max(_criterion("max_modes", max_modes), params.link.modes + 2)
    # the points first: margins of a point where the law does not operate mean nothing
    models = {point: linearise(params, point=point, controller=controller, modes=cap,
                               design=design, closed_loop=False) for point in POINTS}
    points = point_problems(models.values())
    common |= dict(point_failures=points, point_lines=tuple(point_lines(models.values())))
    if any(jacobian_problems(m) for m in models.values()):  # nothing to analyse
        return CheckResult(passed=False, verdicts=(), modes_used=n or params.link.modes,
                           max_modes=cap, **common)
    row_of = _ROWS(params, cap, models=models, **kw)
    if n is not None:
        row = row_of(n)
        return CheckResult(passed=row.passed and not points, verdicts=tuple(row.verdicts),
                           modes_used=n, converged=None, convergence=(row,), max_modes=cap,
                           **common)
    start = params.link.modes
    rows = [row_of(n) for n in range(start, start + 3)]
    problem = _window_problem(rows, tolerances)
    while problem and rows[-1].modes < cap:
        rows.append(row_of(rows[-1].modes + 1))
        problem = _window_problem(rows, tolerances)
    if problem is None:
        used = rows[-3]
        lag = _window_problem(rows, tolerances, _LAG_FIGURE) if lag_margin else None
        return CheckResult(passed=used.passed and not points, verdicts=tuple(used.verdicts),
                           modes_used=used.modes, converged=True, convergence=tuple(rows),
                           max_modes=cap, lag_margin_converged=(lag is None) if lag_margin
                           else None, lag_margin_note=lag or "", **common)
    used = rows[-1]
    why = (f"margins not converged in the number of modes by the cap N = {cap}: {problem}; "
           f"raise max_modes (--max-modes) or fix N (--modes)")
    return CheckResult(passed=False, verdicts=tuple(used.verdicts),
                       modes_used=used.modes, converged=False, convergence=tuple(rows),
                       max_modes=cap, convergence_failure=why, **common)


def convergence_plot(result: CheckResult, *, axes=None):
    """Figures of the check against N, one line per operating point and loop. Returns the axes.

    Panels: gain margin, phase margin, delay margin, least damping ratio (and |z|max of the sampled
    loop on a twin axis); the N used is marked.
    """
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    axes = list(getattr(axes, "flat", axes))
    ns = [r.modes for r in result.convergence]
    keys = [(v.point, v.loop) for v in result.convergence[0].verdicts] if result.convergence else []
    panels = (("gain_margin_db", "gain margin, dB", 1.0), ("phase_margin_deg", "phase margin, deg", 1.0),
              ("delay_margin_s", "delay margin, ms", 1e3), ("least_damping", "least damping ratio", 1.0))
    for ax, (name, label, scale) in zip(axes, panels, strict=False):
        for k, key in enumerate(keys):
            vals = [getattr(r.verdicts[k], name) for r in result.convergence]
            ys = [math.nan if v is None else scale * v for v in vals]
            ax.plot(ns, ys, "o-" if key[1] == "continuous" else "s--", label=f"{key[0]}, {key[1]}")
        ax.axvline(result.modes_used, color="grey", ls=":", lw=1)
        ax.set_ylabel(label)
    axes[3].axhline(0, color="k", lw=0.6)
    sampled = [k for k, key in enumerate(keys) if key[1] == "sampled"]
    if sampled:
        twin = axes[3].twinx()
        for k in sampled:
            twin.plot(ns, [r.verdicts[k].max_abs_z for r in result.convergence], "x:", color="grey")
        twin.set_ylabel("|z|max, sampled loops (x)")
    for ax in axes[2:]:
        ax.set_xlabel("number of assumed modes N")
        ax.set_xticks(ns)
    state = {None: "fixed N", True: "converged", False: "not converged"}[result.converged]
    axes[0].set_title(f"Check figures against N ({state}; N used = {result.modes_used})")
    axes[0].legend(fontsize=7)
    return axes
