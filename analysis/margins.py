"""Closed-loop poles, modal damping and stability margins of the linearised loops.

- :func:`closed_loop_poles` / :func:`stability` - poles (continuous or sampled) and the verdict.
- :func:`mode_poles` - the closed-loop pole of each flexible mode, found by the participation of the
  modal coordinates ``x_q_i``, ``x_q_i_dot`` in its eigenvector, with natural frequency and damping.
- :func:`loop_margins` - gain, phase and delay margins and peak sensitivity of a SISO loop L (negative
  unit feedback), from its frequency response on a dense grid handed to
  ``control.stability_margins`` (a transfer-function conversion of a 20-state loop with resonances
  is numerically poor, so the "poly" method is avoided).
- :func:`analyse_point` - everything above for one operating point: continuous loop with and without
  strain feedback, sampled loop (ZOH, one sample of computation delay) and the delay-free sampled loop
  that the core's simulation implements.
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
from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import brentq, linear_sum_assignment

from flexdesign.params import ParameterSet

from .errors import AnalysisInputError
from .linearize import LinearModel, discretise, linearise

__all__ = [
    "LOOPS",
    "STABILITY_TOL",
    "Margins",
    "ModePole",
    "Stability",
    "LoopAnalysis",
    "PointAnalysis",
    "closed_loop_poles",
    "stability",
    "mode_poles",
    "loop_margins",
    "frequency_grid",
    "frequency_response",
    "analyse_loop",
    "analyse_point",
    "RootLocus",
    "root_locus_km",
    "root_locus_plot",
    "pole_map_plot",
    "loop_bode_plot",
]

#: Relative tolerance of the stability verdict: a pole with Re(s) within
#: ``STABILITY_TOL * max(1, spectral radius)`` of the axis (or |z| within it of 1) is "marginal".
STABILITY_TOL = 1e-12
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
class ModePole:
    """Closed-loop pole of one flexible mode.

    Attributes
    ----------
    mode : int
        Mode number i (1-based).
    pole : complex
        Continuous-time pole (for a sampled loop: ln(z) / h).
    frequency_hz : float
        Natural frequency |pole| / (2 pi), Hz.
    damping : float
        Damping ratio -Re(pole) / |pole|.
    open_loop_frequency_hz : float
        Clamped-hub natural frequency of the mode, Hz.
    participation : float
        Share of the mode's coordinates in the eigenvector (0..1).
    """

    mode: int
    pole: complex
    frequency_hz: float
    damping: float
    open_loop_frequency_hz: float
    participation: float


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
    """

    label: str
    dt: float
    delay_samples: int
    poles: tuple[complex, ...]
    stability: Stability
    modes: tuple[ModePole, ...]
    margins: Margins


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


def _continuous_equivalent(poles: np.ndarray, dt: float) -> np.ndarray:
    if not dt:
        return np.asarray(poles, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(np.asarray(poles, dtype=complex)) / dt


def stability(poles: Sequence[complex], *, dt: float = 0.0) -> Stability:
    """Stability verdict for closed-loop poles (``dt`` > 0: z-plane poles of a sampled loop)."""
    p = np.asarray(poles, dtype=complex)
    if p.size == 0:
        return Stability(True, False, -math.inf, None, None, None)
    s = _continuous_equivalent(p, dt)
    if dt:
        mag = np.abs(p)
        tol = STABILITY_TOL * max(1.0, float(mag.max()))
        stable = bool(np.all(mag < 1.0 - tol))
        marginal = bool(not stable and np.all(mag <= 1.0 + tol))
        max_abs = float(mag.max())
    else:
        tol = STABILITY_TOL * max(1.0, float(np.abs(p).max()))
        stable = bool(np.all(p.real < -tol))
        marginal = bool(not stable and np.all(p.real <= tol))
        max_abs = None
    osc = s[s.imag > 1e-9 * max(1.0, float(np.abs(s[np.isfinite(s)]).max(initial=1.0)))]
    if osc.size:
        zeta = -osc.real / np.abs(osc)
        i = int(np.argmin(zeta))
        least, least_z = complex(osc[i]), float(zeta[i])
    else:
        least, least_z = None, None
    finite = s[np.isfinite(s)]
    max_re = float(finite.real.max()) if finite.size else -math.inf
    return Stability(stable, marginal, max_re, max_abs, least, least_z)


def mode_poles(sys: ct.StateSpace, *, modal_frequencies_hz: Sequence[float],
               reference: Sequence[ModePole] | None = None) -> tuple[ModePole, ...]:
    """Closed-loop pole of each flexible mode, by eigenvector participation.

    For each eigenvalue with Im >= 0 the participation of mode i is
    (|v[q_i]| |lambda| + |v[q_i_dot]|) divided by the same sum over the hub and all modal
    coordinates plus the size of the controller components (sensor states, which copy plant
    outputs, are left out); each mode is
    assigned the eigenvalue with the largest participation (one-to-one, Hungarian assignment).
    Sampled loops are handled through ln(z) / h, with candidates restricted to Re(z) > 0.  An
    overdamped mode is reported with its real pole (damping 1).

    With ``reference`` (the mode poles of the continuous loop) each mode is instead assigned the
    pole nearest to its reference pole (relative distance, one-to-one); this is how the modes of a
    sampled loop are tracked, where sensor and hold states blur the participation measure.
    """
    labels = list(sys.state_labels)
    n = len(modal_frequencies_hz)
    dt = float(sys.dt) if sys.isdtime() else 0.0
    lam, vec = np.linalg.eig(np.asarray(sys.A))
    s = _continuous_equivalent(lam, dt)
    keep = np.where(np.isfinite(s) & (s.imag >= 0))[0]
    try:
        iq = [labels.index(f"x_q_{i + 1}") for i in range(n)]
        iqd = [labels.index(f"x_q_{i + 1}_dot") for i in range(n)]
        ith, ithd = labels.index("x_theta"), labels.index("x_theta_dot")
    except ValueError as exc:
        raise AnalysisInputError(f"mode_poles: the system has no modal state ({exc})") from None
    if dt:  # oscillations below half the Nyquist frequency only (no z <= 0 artefacts)
        keep = keep[np.asarray(lam[keep]).real > 0]
    w = np.abs(s[keep])
    v = np.abs(vec[:, keep])
    part = v[iq, :] * w[None, :] + v[iqd, :]
    plant = part.sum(axis=0) + v[ith, :] * w + v[ithd, :]
    other = [k for k, name in enumerate(labels) if name in _CONTROLLER_STATES
             or name.startswith("x_u_delay")]
    rest = v[other, :].sum(axis=0) if other else 0.0
    share = part / np.where(plant + rest > 0, plant + rest, 1.0)
    if reference is not None:
        ref = np.array([r.pole for r in reference])
        cost = np.abs(s[keep][None, :] - ref[:, None]) / np.maximum(np.abs(ref[:, None]), 1e-9)
        rows, cols = linear_sum_assignment(cost)
    else:
        rows, cols = linear_sum_assignment(-share)
    out = []
    for i, j in sorted(zip(rows, cols, strict=True)):
        pole = complex(s[keep[j]])
        mag = abs(pole)
        out.append(ModePole(mode=int(i) + 1, pole=pole, frequency_hz=mag / (2 * math.pi),
                            damping=float(-pole.real / mag) if mag > 0 else 1.0,
                            open_loop_frequency_hz=float(modal_frequencies_hz[i]),
                            participation=float(share[i, j])))
    return tuple(out)


def frequency_grid(sys: ct.StateSpace, *, points: int = 20000, w_min: float = 1e-2,
                   w_max: float = 1e5) -> np.ndarray:
    """Log-spaced grid (rad/s) for margins: [w_min, w_max], below the Nyquist frequency if sampled."""
    if sys.isdtime():
        w_max = min(w_max, math.pi / float(sys.dt) * (1 - 1e-6))
    return np.logspace(math.log10(w_min), math.log10(w_max), points)


def frequency_response(sys: ct.StateSpace, omega: np.ndarray) -> np.ndarray:
    """Complex frequency response of a SISO state-space system at ``omega`` (rad/s).

    Uses the modal (eigenvector) form C V (s - lambda)^-1 V^-1 B + D, vectorised over the grid, and
    falls back to ``control``'s own evaluation when the eigenvector matrix is ill-conditioned.
    """
    s = np.exp(1j * omega * float(sys.dt)) if sys.isdtime() else 1j * omega
    a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    if a.shape[0] == 0:
        return np.full(omega.shape, complex(d[0, 0]))
    lam, v = np.linalg.eig(a)
    if np.linalg.cond(v) > 1e10:
        return np.asarray(sys.frequency_response(omega).complex).ravel()
    left = (c @ v).ravel()
    right = np.linalg.solve(v, b).ravel()
    return (left * right / (s[:, None] - lam[None, :])).sum(axis=1) + d[0, 0]


def loop_margins(loop: ct.StateSpace, *, omega: np.ndarray | None = None) -> Margins:
    """Gain, phase and delay margins and peak sensitivity of a SISO loop (negative feedback).

    The crossovers are located on a dense grid and refined with Brent's method on the exact
    response; the margins at each crossover follow ``control.stability_margins`` (gain margin
    1 / |L| where L crosses the negative real axis, phase margin (angle L mod 360) - 180 where
    |L| = 1), then the conventions of the module docstring select one of each.

    Parameters
    ----------
    loop : control.StateSpace
        Loop transfer function L (continuous or discrete, SISO).
    omega : ndarray, optional
        Frequency grid, rad/s (default :func:`frequency_grid`).
    """
    if not loop.issiso():
        raise AnalysisInputError("loop: margins need a SISO loop transfer function")
    sys = ct.ss(loop)
    w = frequency_grid(sys) if omega is None else np.asarray(omega, dtype=float)
    resp = frequency_response(sys, w)

    def exact(x: float) -> complex:
        return complex(frequency_response(sys, np.array([x]))[0])

    with np.errstate(divide="ignore"):
        logmag = np.log(np.abs(resp))
    wgc = [brentq(lambda x: math.log(abs(exact(x))), w[i], w[i + 1])
           for i in np.where(np.diff(np.sign(logmag)) != 0)[0]]
    wpc = []
    for i in np.where(np.diff(np.sign(resp.imag)) != 0)[0]:
        if resp.real[i] < 0 or resp.real[i + 1] < 0:
            x = brentq(lambda x: exact(x).imag, w[i], w[i + 1])
            if exact(x).real < 0:
                wpc.append(x)
    gm_db = np.array([-20 * math.log10(abs(exact(x))) for x in wpc])
    pm = np.array([math.remainder(math.degrees(np.angle(exact(x))) - 180.0, 360.0) for x in wgc])
    gm_sel = float(gm_db[np.argmin(np.abs(gm_db))]) if gm_db.size else None
    pm_sel = float(np.abs(pm).min()) if pm.size else None
    lag = np.remainder(pm, 360.0)  # extra phase lag that brings the crossover onto -1
    dms = np.radians(lag) / np.array(wgc) if wgc else np.array([])
    dm_sel = float(dms.min()) if dms.size else None
    sens = 1.0 / np.abs(1.0 + resp)
    return Margins(gain_margin_db=gm_sel, phase_margin_deg=pm_sel, delay_margin_s=dm_sel,
                   peak_sensitivity=float(sens.max()),
                   phase_crossovers_rad_s=tuple(float(x) for x in wpc),
                   gain_crossovers_rad_s=tuple(float(x) for x in wgc),
                   gain_margins_db=tuple(float(x) for x in gm_db),
                   phase_margins_deg=tuple(float(abs(x)) for x in pm),
                   frequency_range_rad_s=(float(w[0]), float(w[-1])))


def analyse_loop(closed_loop: ct.StateSpace, loop: ct.StateSpace, *, label: str,
                 modal_frequencies_hz: Sequence[float], delay_samples: int = 0,
                 margins: bool = True, reference: Sequence[ModePole] | None = None) -> LoopAnalysis:
    """Poles, stability, mode poles and (optionally) margins of one loop (``reference``: see
    :func:`mode_poles`)."""
    dt = float(closed_loop.dt) if closed_loop.isdtime() else 0.0
    poles = closed_loop_poles(closed_loop)
    m = loop_margins(loop) if margins else Margins(None, None, None, math.nan, (), (), (), (), (0, 0))
    return LoopAnalysis(label=label, dt=dt, delay_samples=delay_samples,
                        poles=tuple(complex(p) for p in poles), stability=stability(poles, dt=dt),
                        modes=mode_poles(closed_loop, modal_frequencies_hz=modal_frequencies_hz,
                                         reference=reference),
                        margins=m)


def analyse_point(params: ParameterSet, *, point: str = "dwell", controller: str = "adaptive",
                  modes: int | None = None, delay_samples: int = 1, ideal_sensors: bool = False,
                  overrides: dict[str, float] | None = None,
                  loops: Sequence[str] = LOOPS) -> PointAnalysis:
    """Analyse one operating point: continuous loop (with and without strain feedback) and sampled loop.

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    point : {"dwell", "peak_velocity"}
        Operating point (:mod:`analysis.linearize`).
    controller : str
        Controller variant.
    modes : int, optional
        Number of assumed modes.
    delay_samples : int
        Computation delay of the ``sampled`` loop (the ``sampled_no_delay`` loop has 0).
    ideal_sensors : bool
        Sampled loops with exact measurements instead of the sensor model.
    overrides : mapping, optional
        Parameter values by name (:func:`analysis.linearize.linearise`).
    loops : sequence of str
        Which of :data:`LOOPS` to analyse (default all).
    """
    unknown = [x for x in loops if x not in LOOPS]
    if unknown:
        raise AnalysisInputError(f"loops: unknown loop(s) {unknown} (one of {', '.join(LOOPS)})")
    model = linearise(params, point=point, controller=controller, modes=modes, overrides=overrides)
    f = model.modal_frequencies_hz
    cont = analyse_loop(model.closed_loop, model.loop, label="continuous", modal_frequencies_hz=f)
    out = [cont] if "continuous" in loops else []
    if "continuous_no_strain" in loops:
        bare = linearise(params, point=point, controller=controller, modes=modes, overrides=overrides,
                         strain_feedback=False)
        out.append(analyse_loop(bare.closed_loop, bare.loop, label="continuous_no_strain",
                                modal_frequencies_hz=f))
    for label, d in (("sampled", delay_samples), ("sampled_no_delay", 0)):
        if label in loops:
            sm = discretise(model, delay_samples=d, ideal=ideal_sensors)
            out.append(analyse_loop(sm.closed_loop, sm.loop, label=label, modal_frequencies_hz=f,
                                    delay_samples=d, reference=cont.modes))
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
