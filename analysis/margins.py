"""Closed-loop poles, modal damping and stability margins of the linearised loops.

- :func:`closed_loop_poles` / :func:`stability` - poles (continuous or sampled) and the verdict.
- :func:`mode_poles`, :func:`describe_pole`, :class:`PoleNames` - what the poles are
  (:mod:`flexdesign.analysis.poles`, re-exported here).
- :func:`loop_margins` - gain, phase and delay margins and peak sensitivity of a SISO loop L (negative
  unit feedback), from its frequency response on a dense grid handed to
  ``control.stability_margins`` (a transfer-function conversion of a 20-state loop with resonances
  is numerically poor, so the "poly" method is avoided).
- :func:`analyse_point` - everything above for one operating point: continuous loop with and without
  strain feedback, sampled loop (ZOH, one sample of computation delay) and the delay-free sampled loop
  that the core's simulation implements.
- :func:`eigen_margins` - the same margins with the crossovers from eigenvalue problems
  (:mod:`flexdesign.analysis.crossovers`) instead of a frequency grid: what the stability check
  runs (:mod:`flexdesign.analysis.check`).
- :func:`root_locus_km` - closed-loop poles as k_m varies (k_m enters s, theta_r_ddot and u as k_m and
  1 / k_m, so this is a parametric locus, not the locus of a loop gain).

Conventions of the margins (several crossovers are the rule for a loop with resonances):

- gain margin: over all phase crossovers (angle L = -180 deg), the one whose |20 log10 GM| is smallest,
  reported signed: > 0 dB the gain may rise by that much, < 0 dB it may fall by that much;
- phase margin: over all gain crossovers (|L| = 1), the smallest distance of angle L from -180 deg,
  in degrees (always >= 0 when the closed loop is stable);
- delay margin: over all gain crossovers, the smallest extra pure delay that rotates L onto -1:
  ((angle L + 180 deg) mod 360 deg) / omega_c, in seconds;
- peak sensitivity: max |1 / (1 + L)| over the grid.

Margins describe distance to instability only when the closed loop is stable; for an unstable loop
they are still computed (they are finite numbers) but ``stable`` is False and a check must fail.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg

from flexdesign.params import ParameterSet

from .crossovers import crossovers
from .errors import AnalysisInputError
from .linearize import LinearModel, ModalEnergy, discretise, linearise
from .poles import ModePole, PoleNames, _continuous_equivalent, describe_pole, mode_poles, pole_shares

__all__ = [
    "LOOPS",
    "STABILITY_TOL",
    "Margins",
    "ModePole",
    "Stability",
    "LoopAnalysis",
    "PoleNames",
    "PointAnalysis",
    "closed_loop_poles",
    "stability",
    "pole_shares",
    "mode_poles",
    "describe_pole",
    "loop_margins",
    "margins_at_crossovers",
    "GRID_POINTS_PER_DECADE",
    "FrequencyResponse",
    "frequency_grid",
    "margin_grid",
    "frequency_response",
    "analyse_loop",
    "eigen_margins",
    "analyse_point",
    "RootLocus",
    "root_locus_km",
    "root_locus_plot",
    "pole_map_plot",
    "loop_bode_plot",
]

#: Relative tolerance of the stability verdict: a pole with Re(s) within
#: ``STABILITY_TOL * max(1, spectral radius)`` of the axis (or |z| within it of 1) is "marginal".
#: About 50 times the rounding of an eigenvalue, eps ||A||: a drive lag tau_e puts a pole at
#: -1 / tau_e (1e5 1/s at 10 us), which must not make the paper's integrator at -Lambda = -1e-7 1/s
#: marginal (it did with 1e-12 for tau_e <= 10 us).
STABILITY_TOL = 1e-14
#: Loops analysed by :func:`analyse_point`.
LOOPS = ("continuous", "continuous_no_strain", "sampled", "sampled_no_delay")
_CONTROLLER_STATES = ("x_e_I", "x_s_hat")


@dataclass(frozen=True)
class Margins:
    """Stability margins of a SISO loop (see the module docstring for the conventions).

    Attributes
    ----------
    gain_margin_db : float or None
        Signed gain margin, dB; None when the phase never crosses -180 deg on the grid.
    phase_margin_deg : float or None
        Phase margin, deg; None when |L| never crosses 1 on the grid.
    delay_margin_s : float or None
        Delay margin, s; None without gain crossover.
    peak_sensitivity : float
        max |S| = max |1 / (1 + L)| on the grid.
    phase_crossovers_rad_s, gain_crossovers_rad_s : tuple of float
        All crossover frequencies found, rad/s.
    gain_margins_db, phase_margins_deg : tuple of float
        Margin at each crossover (same order).
    frequency_range_rad_s : tuple of float
        Grid range used (the Nyquist frequency bounds a sampled loop).
    """

    gain_margin_db: float | None
    phase_margin_deg: float | None
    delay_margin_s: float | None
    peak_sensitivity: float
    phase_crossovers_rad_s: tuple[float, ...]
    gain_crossovers_rad_s: tuple[float, ...]
    gain_margins_db: tuple[float, ...]
    phase_margins_deg: tuple[float, ...]
    frequency_range_rad_s: tuple[float, float]


@dataclass(frozen=True)
class Stability:
    """Stability verdict from the closed-loop poles.

    Attributes
    ----------
    stable : bool
        All poles strictly inside the stability region (beyond the tolerance).
    marginal : bool
        Some pole on the boundary within the tolerance (e.g. an integrator with Lambda = 0).
    max_real_part : float
        Largest Re(s) of the (continuous-equivalent) poles, 1/s.
    max_abs_z : float or None
        Largest |z| for a sampled loop, else None.
    least_damped : complex or None
        The oscillatory pole (Im > 0) with the smallest damping ratio (continuous-equivalent).
    least_damping : float or None
        Its damping ratio.
    """

    stable: bool
    marginal: bool
    max_real_part: float
    max_abs_z: float | None
    least_damped: complex | None
    least_damping: float | None


@dataclass(frozen=True)
class LoopAnalysis:
    """Poles, stability, modal damping and margins of one loop (continuous or sampled).

    Attributes
    ----------
    label : str
        ``"continuous"``, ``"continuous_no_strain"``, ``"sampled"``, ``"sampled_no_delay"``.
    dt : float
        0 for continuous time, else the sampling period, s.
    delay_samples : int
        Computation delay of a sampled loop, samples.
    poles : tuple of complex
        Closed-loop poles (s-plane for continuous loops, z-plane for sampled ones).
    stability : Stability
        Verdict.
    modes : tuple of ModePole
        Closed-loop pole of each flexible mode.
    margins : Margins
        Margins of the loop broken at the plant input.
    worst_pole : complex or None
        The pole that decides stability: largest |z| (sampled) or largest Re(s) (continuous).
    worst_pole_description : str
        What that pole is (:func:`describe_pole`: a link mode by the open-loop mode it continues
        from, hub motion, or a controller/sensor state).
    """

    label: str
    dt: float
    delay_samples: int
    poles: tuple[complex, ...]
    stability: Stability
    modes: tuple[ModePole, ...]
    margins: Margins
    worst_pole: complex | None = None
    worst_pole_description: str = ""


@dataclass(frozen=True)
class PointAnalysis:
    """Analysis of one operating point.

    Attributes
    ----------
    model : LinearModel
        Continuous linearisation (with strain feedback).
    loops : tuple of LoopAnalysis
        ``continuous``, ``continuous_no_strain``, ``sampled`` (delay ``delay_samples``) and
        ``sampled_no_delay``.
    """

    model: LinearModel
    loops: tuple[LoopAnalysis, ...]

    def loop(self, label: str) -> LoopAnalysis:
        """The loop analysis called ``label``."""
        for item in self.loops:
            if item.label == label:
                return item
        raise KeyError(f"no loop {label!r} (have {', '.join(x.label for x in self.loops)})")


def closed_loop_poles(sys: ct.StateSpace) -> np.ndarray:
    """Eigenvalues of the closed-loop state matrix (s- or z-plane by the system's timebase)."""
    return np.linalg.eigvals(np.asarray(sys.A))


def stability(poles: Sequence[complex], *, dt: float = 0.0) -> Stability:
    """Stability verdict for closed-loop poles (``dt`` > 0: z-plane poles of a sampled loop)."""
    p = np.asarray(poles, dtype=complex)
    if p.size == 0:
        return Stability(True, False, -math.inf, None, None, None)
    s = _continuous_equivalent(p, dt)
    if dt:
        mag = np.abs(p)
        max_abs = float(mag.max())
        tol = STABILITY_TOL * max(1.0, max_abs)
        stable = bool((mag < 1.0 - tol).all())
        marginal = bool(not stable and (mag <= 1.0 + tol).all())
    else:
        tol = STABILITY_TOL * max(1.0, float(np.abs(p).max()))
        stable = bool((p.real < -tol).all())
        marginal = bool(not stable and (p.real <= tol).all())
        max_abs = None
    finite = s[np.isfinite(s)]
    osc = s[s.imag > 1e-9 * max(1.0, float(np.abs(finite).max(initial=1.0)))]
    if osc.size:
        zeta = -osc.real / np.abs(osc)
        i = int(np.argmin(zeta))
        least, least_z = complex(osc[i]), float(zeta[i])
    else:
        least, least_z = None, None
    max_re = float(finite.real.max()) if finite.size else -math.inf
    return Stability(stable, marginal, max_re, max_abs, least, least_z)


def frequency_grid(sys: ct.StateSpace, *, points: int = 20000, w_min: float = 1e-2,
                   w_max: float = 1e5) -> np.ndarray:
    """Log-spaced grid (rad/s): [w_min, w_max], below the Nyquist frequency if sampled."""
    if sys.isdtime():
        w_max = min(w_max, math.pi / float(sys.dt) * (1 - 1e-6))
    return np.logspace(math.log10(w_min), math.log10(w_max), points)


_CHUNK = 256  # frequencies per back-substitution (see FrequencyResponse.__call__)


class FrequencyResponse:
    """Evaluator of the response C (sI - A)^-1 B + D of a SISO state-space system.

    A is balanced (a diagonal similarity, ``scipy.linalg.matrix_balance``) and reduced once to the
    complex Schur form T = Z^H A Z (unitary, backward stable).  Each frequency then costs one
    triangular back-substitution of (sI - T) x = Z^H B, vectorised over the frequencies: as accurate
    as solving (sI - A) x = B at every point, O(n^2) per point, and it needs no eigenvector matrix
    (the eigenvectors of these loops are nearly parallel: integrators in a Jordan chain, the
    samples held at z = 0).

    Parameters
    ----------
    sys : control.StateSpace
        SISO system, continuous (s = j omega) or discrete (z = exp(j omega dt)).
    """

    def __init__(self, sys: ct.StateSpace) -> None:
        a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
        if b.shape[1] != 1 or c.shape[0] != 1:
            raise AnalysisInputError("frequency response: needs a SISO system")
        self.dt = float(sys.dt) if sys.isdtime() else 0.0
        self.d = complex(d[0, 0])
        self.n = a.shape[0]
        if self.n == 0:
            self._t = self._b = self._c = self._diag = np.zeros(0, dtype=complex)
            return
        ab, (scale, _) = scipy.linalg.matrix_balance(a, permute=False, separate=True)
        t, z = scipy.linalg.schur(ab, output="complex")
        self._t = t
        self._diag = np.diag(t).copy()
        self._b = z.conj().T @ (b[:, 0] / scale)
        self._c = (c[0] * scale) @ z
        self.balanced = (ab, b[:, 0] / scale, c[0] * scale)

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of A (s- or z-plane)."""
        return self._diag.copy()

    def variable(self, omega: np.ndarray) -> np.ndarray:
        """s = j omega, or z = exp(j omega dt) for a discrete system."""
        omega = np.asarray(omega, dtype=float)
        return np.exp(1j * omega * self.dt) if self.dt else 1j * omega

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        """Complex response at the frequencies ``omega`` (rad/s), same shape."""
        omega = np.asarray(omega, dtype=float)
        s = self.variable(omega).ravel()
        if self.n == 0:
            return np.full(omega.shape, self.d)
        out = np.empty(s.size, dtype=complex)
        t, b, diag = self._t, self._b, self._diag
        # in chunks small enough that OpenBLAS runs the products on one thread (its threads cost
        # milliseconds per call when the other cores are busy)
        for k in range(0, s.size, _CHUNK):
            sk = s[k:k + _CHUNK]
            x = np.empty((self.n, sk.size), dtype=complex)
            for i in range(self.n - 1, -1, -1):
                x[i] = (b[i] + t[i, i + 1:] @ x[i + 1:]) / (sk - diag[i])
            out[k:k + _CHUNK] = self._c @ x
        return (out + self.d).reshape(omega.shape)


def frequency_response(sys: ct.StateSpace, omega: np.ndarray) -> np.ndarray:
    """Complex frequency response of a SISO state-space system at ``omega`` (rad/s).

    See :class:`FrequencyResponse` (balanced complex Schur form, one triangular solve per point).
    """
    return FrequencyResponse(sys)(np.asarray(omega, dtype=float))


def _zeros(resp: FrequencyResponse) -> np.ndarray:
    """Finite invariant zeros (s- or z-plane) from the pencil [[A, B], [C, D]] - z [[I, 0], [0, 0]]."""
    if resp.n == 0:
        return np.zeros(0, dtype=complex)
    a, b, c = resp.balanced
    n = resp.n
    m = np.zeros((n + 1, n + 1))
    m[:n, :n], m[:n, n], m[n, :n], m[n, n] = a, b, c, resp.d.real
    e = np.zeros((n + 1, n + 1))
    e[:n, :n] = np.eye(n)
    alpha, beta = scipy.linalg.eig(m, e, right=False, homogeneous_eigvals=True)
    scale = max(1.0, float(np.abs(resp.poles).max(initial=0.0)))
    finite = np.abs(alpha) < 1e8 * scale * np.abs(beta)
    return alpha[finite] / beta[finite]


#: Base points per decade of the margin grid (:func:`margin_grid`).
GRID_POINTS_PER_DECADE = 170
#: Local offsets around a lightly damped feature, in units of its distance |Re s| from the axis.
_LOCAL = np.unique(np.concatenate([np.linspace(-3.0, 3.0, 61), np.linspace(-12.0, 12.0, 49),
                                   np.linspace(-40.0, 40.0, 21)]))


def margin_grid(loop: ct.StateSpace, *, w_min: float = 1e-2, w_max: float = 1e5,
                points_per_decade: int = GRID_POINTS_PER_DECADE,
                response: FrequencyResponse | None = None) -> np.ndarray:
    """Frequency grid (rad/s) for the margins of a loop: log-spaced base plus dense local points.

    The base grid has ``points_per_decade`` points per decade in [w_min, w_max] (below the Nyquist
    frequency of a sampled loop).  Around every lightly damped (damping < 0.3) pole and zero of L and
    pole of the closed loop 1 / (1 + L) - continuous-equivalent ln(z) / dt for a sampled loop - it
    adds points at Im(p) + k |Re(p)| for k in [-3, 3] step 0.1, [-12, 12] step 0.5 and [-40, 40]
    step 4: the response near such a pole varies on the scale |Re(p)|, so a crossover pair at a
    resonance is resolved however light the damping.
    """
    sys = loop if isinstance(loop, ct.StateSpace) else ct.ss(loop)
    resp = FrequencyResponse(sys) if response is None else response
    if resp.dt:
        w_max = min(w_max, math.pi / resp.dt * (1 - 1e-6))
    decades = math.log10(w_max) - math.log10(w_min)
    base = np.logspace(math.log10(w_min), math.log10(w_max), max(int(points_per_decade * decades), 2))
    a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    features = [resp.poles, _zeros(resp)]
    if a.shape[0] and abs(1.0 + d[0, 0]) > 1e-12:  # closed loop u = -y: A - B (1 + D)^-1 C
        features.append(np.linalg.eigvals(a - b @ c / (1.0 + d[0, 0])))
    s = _continuous_equivalent(np.concatenate(features), resp.dt)
    s = s[np.isfinite(s) & (np.abs(s.imag) > 0)]
    wn = np.abs(s)
    sel = (-s.real < 0.3 * wn)
    width = np.maximum(np.abs(s.real[sel]), 1e-6 * wn[sel])
    local = (np.abs(s.imag[sel])[:, None] + width[:, None] * _LOCAL[None, :]).ravel()
    local = local[(local > w_min) & (local < w_max)]
    return np.unique(np.concatenate([base, local]))


def _refine(fun, lo: np.ndarray, hi: np.ndarray, flo: np.ndarray, fhi: np.ndarray, *,
            rtol: float = 1e-13, ftol: float = 1e-14, iterations: int = 200) -> np.ndarray:
    """Roots of ``fun`` in the brackets [lo, hi] (sign change), all brackets at once.

    ``fun(x, selected)`` returns the residuals at ``x`` of the brackets where ``selected`` is True.
    Illinois (modified regula falsi): the bracket always holds the root and the convergence is
    superlinear; every fourth step is a bisection if the bracket has not at least halved since the
    previous check, so the iteration count is bounded as for bisection.  A bracket stops when its
    width is below ``rtol`` times its end or its residual below ``ftol``.
    """
    lo, hi, flo, fhi = (np.array(v, dtype=float) for v in (lo, hi, flo, fhi))
    root = np.where(np.abs(flo) <= np.abs(fhi), lo, hi)
    side = np.zeros(lo.shape, dtype=int)
    active = np.ones(lo.shape, dtype=bool)
    checked = hi - lo
    for it in range(iterations):
        active &= (hi - lo > rtol * np.abs(hi))
        if not active.any():
            break
        width = hi - lo
        bisect = (it % 4 == 3) & (width > 0.5 * checked)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = hi - fhi * width / (fhi - flo)
        x = np.where(bisect | ~np.isfinite(x) | (x <= lo) | (x >= hi), 0.5 * (lo + hi), x)
        if it % 4 == 3:
            checked = width
        fx = np.zeros(lo.shape)
        fx[active] = fun(x[active], active)
        root = np.where(active, x, root)
        done = active & (np.abs(fx) <= ftol)
        active &= ~done
        keep_hi = active & (np.sign(fx) == np.sign(flo))   # root in [x, hi]
        keep_lo = active & ~keep_hi                          # root in [lo, x]
        # Illinois: halve the value at the end that is kept a second time in a row
        fhi = np.where(keep_hi & (side == 1) & ~bisect, 0.5 * fhi, fhi)
        flo = np.where(keep_lo & (side == -1) & ~bisect, 0.5 * flo, flo)
        lo, flo = np.where(keep_hi, x, lo), np.where(keep_hi, fx, flo)
        hi, fhi = np.where(keep_lo, x, hi), np.where(keep_lo, fx, fhi)
        side = np.where(keep_hi, 1, np.where(keep_lo, -1, side))
    return root


def loop_margins(loop: ct.StateSpace, *, omega: np.ndarray | None = None) -> Margins:
    """Gain, phase and delay margins and peak sensitivity of a SISO loop (negative feedback).

    The crossovers are located on a grid (default :func:`margin_grid`) and refined to full precision
    on the exact response (:class:`FrequencyResponse`); the margins at each crossover follow
    ``control.stability_margins`` (gain margin 1 / |L| where L crosses the negative real axis, phase
    margin (angle L mod 360) - 180 where |L| = 1), then the conventions of the module docstring
    select one of each.

    Parameters
    ----------
    loop : control.StateSpace
        Loop transfer function L (continuous or discrete, SISO).
    omega : ndarray, optional
        Frequency grid, rad/s (default :func:`margin_grid`).
    """
    if not loop.issiso():
        raise AnalysisInputError("loop: margins need a SISO loop transfer function")
    sys = loop if isinstance(loop, ct.StateSpace) else ct.ss(loop)
    exact = FrequencyResponse(sys)
    w = margin_grid(sys, response=exact) if omega is None else np.asarray(omega, dtype=float)
    resp = exact(w)
    with np.errstate(divide="ignore"):
        logmag = np.log(np.abs(resp))
    ig = np.where(np.diff(np.sign(logmag)) != 0)[0]
    ip = np.where((np.diff(np.sign(resp.imag)) != 0) & ((resp.real[:-1] < 0) | (resp.real[1:] < 0)))[0]

    # refine all crossovers at once: log|L| = 0 (gain) and Im L / |L| = 0 (phase)
    kind = np.concatenate([np.zeros(ig.size, dtype=bool), np.ones(ip.size, dtype=bool)])
    idx = np.concatenate([ig, ip])
    with np.errstate(divide="ignore", invalid="ignore"):
        ph = resp.imag / np.abs(resp)

    def residual(x, sel):
        r = exact(x)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(kind[sel], r.imag / np.abs(r), np.log(np.abs(r)))

    roots = _refine(residual, w[idx], w[idx + 1], np.where(kind, ph[idx], logmag[idx]),
                    np.where(kind, ph[idx + 1], logmag[idx + 1])) if idx.size else np.zeros(0)
    wgc = roots[~kind]
    wpc = roots[kind]
    wpc = wpc[exact(wpc).real < 0]
    sens = 1.0 / np.abs(1.0 + resp)
    return margins_at_crossovers(wgc, exact(wgc), wpc, exact(wpc),
                                 peak_sensitivity=float(sens.max()),
                                 frequency_range_rad_s=(float(w[0]), float(w[-1])))


def margins_at_crossovers(wgc: np.ndarray, lgc: np.ndarray, wpc: np.ndarray, lpc: np.ndarray, *,
                          peak_sensitivity: float,
                          frequency_range_rad_s: tuple[float, float]) -> Margins:
    """The :class:`Margins` of a loop from its crossovers (the conventions of the module docstring).

    Parameters
    ----------
    wgc, lgc : ndarray
        Gain crossover frequencies (rad/s) and the loop's response L there (|L| = 1).
    wpc, lpc : ndarray
        Phase crossover frequencies (rad/s) and L there (L real and negative).
    peak_sensitivity : float
        max |1 / (1 + L)| (NaN when not computed).
    frequency_range_rad_s : tuple of float
        Range searched.
    """
    wgc, wpc = np.asarray(wgc, dtype=float), np.asarray(wpc, dtype=float)
    gm_db = -20 * np.log10(np.abs(lpc))
    x = np.degrees(np.angle(lgc)) - 180.0
    pm = x - 360.0 * np.round(x / 360.0)  # math.remainder(x, 360), exactly (|x| <= 360)
    gm_sel = float(gm_db[np.argmin(np.abs(gm_db))]) if gm_db.size else None
    pm_sel = float(np.abs(pm).min()) if pm.size else None
    lag = np.remainder(pm, 360.0)  # extra phase lag that brings the crossover onto -1
    dms = np.radians(lag) / wgc if wgc.size else np.array([])
    dm_sel = float(dms.min()) if dms.size else None
    return Margins(gain_margin_db=gm_sel, phase_margin_deg=pm_sel, delay_margin_s=dm_sel,
                   peak_sensitivity=float(peak_sensitivity),
                   phase_crossovers_rad_s=tuple(wpc.tolist()),
                   gain_crossovers_rad_s=tuple(wgc.tolist()),
                   gain_margins_db=tuple(gm_db.tolist()),
                   phase_margins_deg=tuple(np.abs(pm).tolist()),
                   frequency_range_rad_s=frequency_range_rad_s)


def analyse_loop(closed_loop: ct.StateSpace, loop: ct.StateSpace, *, label: str,
                 modal_frequencies_hz: Sequence[float], delay_samples: int = 0,
                 margins: bool = True, energy: ModalEnergy | None = None) -> LoopAnalysis:
    """Poles, stability, mode poles (:func:`mode_poles`) and (optionally) margins of one loop.

    ``energy`` (:attr:`flexdesign.analysis.linearize.LinearModel.energy`) weighs the plant coordinates in the
    energy shares that name the poles.
    """
    dt = float(closed_loop.dt) if closed_loop.isdtime() else 0.0
    poles = closed_loop_poles(closed_loop)
    m = loop_margins(loop) if margins else Margins(None, None, None, math.nan, (), (), (), (), (0, 0))
    worst = complex(max(poles, key=lambda p: abs(p) if dt else p.real)) if poles.size else None
    kw = dict(modal_frequencies_hz=modal_frequencies_hz, energy=energy)
    modes = mode_poles(closed_loop, **kw)
    return LoopAnalysis(label=label, dt=dt, delay_samples=delay_samples,
                        poles=tuple(complex(p) for p in poles), stability=stability(poles, dt=dt),
                        modes=modes, margins=m, worst_pole=worst,
                        worst_pole_description="" if worst is None else
                        describe_pole(closed_loop, worst, modes=modes, **kw))


def eigen_margins(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float = 0.0, *,
                  dt: float = 0.0, poles: np.ndarray | None = None,
                  closed_poles: np.ndarray | None = None) -> Margins:
    """:func:`loop_margins` of the loop (A, B, C, D) with the crossovers found by eigenvalue
    problems (:func:`flexdesign.analysis.crossovers.crossovers`) instead of a frequency grid.

    Same conventions and frequency range as :func:`loop_margins`; ``peak_sensitivity`` is NaN (it
    needs a sweep).  When the eigenvalue method cannot vouch for its crossovers it falls back to
    :func:`loop_margins` (whose peak sensitivity it then reports).

    Parameters
    ----------
    a, b, c, d : array_like
        State-space matrices of the SISO loop L.
    dt : float
        Sampling period (0: continuous time).
    poles, closed_poles : ndarray, optional
        Eigenvalues of A and of A - B C / (1 + D) when known (they save linear solves,
        :func:`~flexdesign.analysis.crossovers.crossovers`).
    """
    found = crossovers(a, b, c, d, dt=dt, poles=poles, closed_poles=closed_poles)
    if found is None:
        return loop_margins(ct.ss(a, b, c, d, dt))
    return margins_at_crossovers(found.gain_rad_s, found.gain_response, found.phase_rad_s,
                                 found.phase_response, peak_sensitivity=math.nan,
                                 frequency_range_rad_s=found.frequency_range_rad_s)


def analyse_point(params: ParameterSet, *, point: str = "dwell", controller: str | None = None,
                  modes: int | None = None, delay_samples: int = 1, ideal_sensors: bool = False,
                  overrides: dict[str, float] | None = None,
                  loops: Sequence[str] = LOOPS,
                  design: Mapping[str, float] | None = None) -> PointAnalysis:
    """Analyse one operating point: continuous loop (with and without strain feedback) and sampled loop.

    A discrete-time law has no continuous-time loops: only its sampled loops are analysed.

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    point : {"dwell", "peak_velocity"}
        Operating point (:mod:`flexdesign.analysis.linearize`).
    controller : str, optional
        A law with the configured keys (default: the configured law).
    modes : int, optional
        Number of assumed modes.
    delay_samples : int
        Computation delay of the ``sampled`` loop (the ``sampled_no_delay`` loop has 0).
    ideal_sensors : bool
        Sampled loops with exact measurements instead of the sensor model.
    overrides : mapping, optional
        Parameter values by name (:func:`flexdesign.analysis.linearize.linearise`).
    loops : sequence of str
        Which of :data:`LOOPS` to analyse (default all).
    design : mapping, optional
        Designed values held fixed (:func:`flexdesign.analysis.linearize.linearise`).
    """
    unknown = [x for x in loops if x not in LOOPS]
    if unknown:
        raise AnalysisInputError(f"loops: unknown loop(s) {unknown} (one of {', '.join(LOOPS)})")
    model = linearise(params, point=point, controller=controller, modes=modes, overrides=overrides,
                      design=design)
    kw = dict(modal_frequencies_hz=model.modal_frequencies_hz,
              energy=model.energy)
    out = []
    if model.loop is None:  # a discrete-time law
        loops = [x for x in loops if not x.startswith("continuous")]
    if "continuous" in loops:
        out.append(analyse_loop(model.closed_loop, model.loop, label="continuous", **kw))
    if "continuous_no_strain" in loops:
        bare = linearise(params, point=point, controller=controller, modes=modes, overrides=overrides,
                         strain_feedback=False, design=design)
        out.append(analyse_loop(bare.closed_loop, bare.loop, label="continuous_no_strain", **kw))
    for label, d in (("sampled", delay_samples), ("sampled_no_delay", 0)):
        if label in loops:
            sm = discretise(model, delay_samples=d, ideal=ideal_sensors)
            out.append(analyse_loop(sm.closed_loop, sm.loop, label=label, delay_samples=d, **kw))
    return PointAnalysis(model=model, loops=tuple(out))


@dataclass(frozen=True)
class RootLocus:
    """Closed-loop poles along a parameter sweep.

    Attributes
    ----------
    parameter : str
        Swept parameter name.
    values : ndarray (n,)
        Parameter values.
    poles : ndarray (n, n_states) complex
        Closed-loop poles at each value (continuous time).
    nominal : float
        Nominal value of the parameter.
    """

    parameter: str
    values: np.ndarray
    poles: np.ndarray
    nominal: float


def root_locus_km(params: ParameterSet, *, point: str = "dwell", values: Sequence[float] | None = None,
                  controller: str = "adaptive", modes: int | None = None) -> RootLocus:
    """Continuous closed-loop poles as the strain gain k_m varies (default 0.05 .. 20 x nominal,
    nominal included)."""
    nominal = params.controller.k_m
    vals = np.unique(np.append(np.geomspace(0.05 * nominal, 20 * nominal, 60), nominal)) \
        if values is None else np.asarray(values, dtype=float)
    poles = [closed_loop_poles(linearise(params, point=point, controller=controller, modes=modes,
                                         overrides={"k_m": float(v)}).closed_loop) for v in vals]
    return RootLocus(parameter="k_m", values=vals, poles=np.array(poles), nominal=float(nominal))


def root_locus_plot(locus: RootLocus, *, ax=None, max_frequency_rad_s: float | None = None):
    """Draw a :class:`RootLocus` (poles coloured by the parameter, nominal marked). Returns the axes."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5))
    vals = np.repeat(locus.values[:, None], locus.poles.shape[1], axis=1)
    p = locus.poles
    sel = np.ones_like(p.real, dtype=bool) if max_frequency_rad_s is None else \
        np.abs(p) <= max_frequency_rad_s
    sc = ax.scatter(p.real[sel], p.imag[sel], c=vals[sel], s=6, cmap="viridis",
                    norm=LogNorm(locus.values.min(), locus.values.max()))
    i = int(np.argmin(np.abs(locus.values - locus.nominal)))
    nom = p[i][np.abs(p[i]) <= (max_frequency_rad_s or np.inf)]
    ax.plot(nom.real, nom.imag, "rx", label=f"{locus.parameter} = {locus.values[i]:.3g} (nominal)")
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("Re(s), 1/s")
    ax.set_ylabel("Im(s), rad/s")
    ax.set_title(f"Closed-loop poles against {locus.parameter}")
    ax.figure.colorbar(sc, ax=ax, label=locus.parameter)
    ax.legend(loc="best", fontsize=8)
    return ax


def pole_map_plot(analyses: Sequence[PointAnalysis], *, ax=None, labels: Sequence[str] = ("continuous",
                  "continuous_no_strain")):
    """Pole map (s-plane) of the continuous loops of each operating point. Returns the axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5))
    markers = {"continuous": "x", "continuous_no_strain": "o", "sampled": "+",
               "sampled_no_delay": "s"}
    for pa in analyses:
        for label in labels:
            la = pa.loop(label)
            p = _continuous_equivalent(np.array(la.poles), la.dt)
            p = p[np.isfinite(p)]
            ax.plot(p.real, p.imag, markers.get(label, "."), mfc="none",
                    label=f"{pa.model.point.name}: {label}")
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("Re(s), 1/s")
    ax.set_ylabel("Im(s), rad/s")
    ax.set_title("Closed-loop poles (sampled loops as ln(z)/h)")
    ax.legend(loc="best", fontsize=8)
    return ax


def loop_bode_plot(loops: Sequence[tuple[str, ct.StateSpace]], *, modal_frequencies_hz: Sequence[float],
                   axes=None):
    """Bode plot of loop transfer functions with the modal frequencies marked. Returns the axes."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name, sys in loops:
        w = frequency_grid(sys, points=4000)
        r = frequency_response(sys, w)
        f = w / (2 * math.pi)
        axes[0].semilogx(f, 20 * np.log10(np.abs(r)), label=name)
        axes[1].semilogx(f, np.degrees(np.unwrap(np.angle(r))), label=name)
    for ax in axes:
        for fi in modal_frequencies_hz:
            ax.axvline(fi, color="grey", ls=":", lw=0.8)
    axes[0].axhline(0, color="k", lw=0.6)
    axes[0].set_ylabel("|L|, dB")
    axes[1].set_ylabel("angle L, deg")
    axes[1].set_xlabel("frequency, Hz (dotted: clamped modal frequencies)")
    axes[0].set_title("Loop broken at the plant input, L = -K P")
    axes[0].legend(loc="best", fontsize=8)
    return axes
