"""Crossover frequencies of a SISO loop by eigenvalue problems, without a frequency sweep.

:func:`crossovers` finds every gain crossover (|L| = 1) and every phase crossover (L real and
negative) of a loop L = C (sI - A)^-1 B + D in a frequency range from two eigenvalue problems of
the size of A, then checks each on the exact response.  The margins follow from them with the
conventions of :mod:`flexdesign.analysis.margins` (:func:`~flexdesign.analysis.margins.eigen_margins`);
:func:`~flexdesign.analysis.margins.loop_margins` finds the same crossovers on a frequency grid and
is the reference this method is tested against.

Method
------
A sampled loop L(z) is first mapped onto a continuous one by the Cayley transform
z = (1 + s) / (1 - s): the unit circle z = exp(j omega h) becomes the imaginary axis s = j nu with
nu = tan(omega h / 2), and exactly

    L = C_c (sI - A_c)^-1 B_c + D_c,   A_c = (I + A)^-1 (A - I) = I - 2 (I + A)^-1,
    B_c = sqrt(2) (I + A)^-1 B,  C_c = sqrt(2) C (I + A)^-1,  D_c = D - C (I + A)^-1 B

(it needs I + A invertible: no pole at z = -1).  A continuous loop is used as it is (nu = omega).

Even and odd parts.  Since (sI - A)^-1 = (sI + A) (s^2 I - A^2)^-1, any G = C (sI - A)^-1 B + D
splits, with p = s^2, into

    G(s) = [C A (pI - A^2)^-1 B + D] + s [C (pI - A^2)^-1 B],

two real rational functions of p with n states each; on the axis s = j nu, p = -nu^2, the first
is Re G and the second Im G / nu.  Hence:

- Phase crossovers: Im L(j nu) = 0 at nu > 0 exactly where p Q(p) = C A^2 (pI - A^2)^-1 B + C B
  vanishes (Q the odd part of L): for C B != 0 the eigenvalues of A^2 - B C A^2 / (C B), else the
  finite generalised eigenvalues of the pencil [[A^2, B], [C, 0]] - p [[I, 0], [0, 0]].  Those
  with Re L < 0 are the phase crossovers.
- Gain crossovers: with F = (L - 1) / (L + 1), Re F(j nu) = (|L|^2 - 1) / |1 + L|^2, so |L| = 1
  exactly where the even part of F vanishes.  F = 1 - 2 (1 + L)^-1 has the n-state realisation
  (A_F, B / (1 + D), 2 C / (1 + D), (D - 1) / (D + 1)) with A_F = A - B C / (1 + D), the
  closed-loop matrix, so the crossovers are the eigenvalues p = -nu^2 of
  A_F^2 - 2 B C A_F / (D^2 - 1).  (The textbook route, the imaginary eigenvalues of the 2n x 2n
  Hamiltonian matrix of the H-infinity level-set test at level 1, finds the same points from a
  problem twice the size: about three times the time at these sizes, measured.)

Eigenvalues within a relative distance :data:`AXIS_TOL` of the negative real p axis are the
candidates.  L is evaluated at each from the poles and the closed-loop poles when the caller has
them (1 + L = (1 + D) det(sI - A_F) / det(sI - A), O(n) per point), else by a direct solve of
(sI - A) x = B.  A candidate whose residual (|log |L|| for a gain crossover, |Im L| / |L| for a
phase crossover) exceeds :data:`RESIDUAL_TOL` is refined by Newton's method on direct solves.
Whenever the method cannot vouch for its result - a pole at z = -1, |D_c| = 1, a candidate that
does not converge onto a crossover (a near-tangency, or a decoupled undamped mode) -
:func:`crossovers` returns None and the caller uses the frequency-grid method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

__all__ = ["AXIS_TOL", "RESIDUAL_TOL", "Crossovers", "crossovers", "eigenvalues"]

#: Relative distance of an eigenvalue from the negative real p axis within which it is a crossover
#: candidate (the residual test on the exact response decides).
AXIS_TOL = 1e-5
#: Largest residual of an accepted crossover: |log |L|| (gain) or |Im L| / |L| (phase).  A
#: frequency error delta omega / omega gives a residual of the order of it, so the margins at the
#: points accepted are within ~1e-9 (relative) of those at the exact crossovers.
RESIDUAL_TOL = 1e-9
_NEWTON_ITERATIONS = 12
#: Relative slack around the frequency range within which a candidate is refined.
_RANGE_SLACK = 1e-3
#: |C B| below this fraction of sum_i |B_i C_i| (what C B would be without cancellation, the same in
#: every diagonal scaling of the states, balancing's included): C B counts as zero and the odd part
#: is solved as a generalised eigenproblem.  (Measured against |B| |C| instead, the test depended
#: on the balancing: a nearly decoupled state scaled by 1e-25 made |B| |C| ~ 1e25 with C B = 0.1,
#: and the pencil then missed a phase crossover; tests/analysis/test_crossovers.py.)
_RELATIVE_DEGREE_TOL = 1e-4


@dataclass(frozen=True)
class Crossovers:
    """Crossovers of a SISO loop in a frequency range (each kind sorted by frequency).

    Attributes
    ----------
    gain_rad_s, gain_response : ndarray
        Gain crossover frequencies (|L| = 1), rad/s, and L there.
    phase_rad_s, phase_response : ndarray
        Phase crossover frequencies (L real and negative), rad/s, and L there.
    frequency_range_rad_s : tuple of float
        Range searched (open interval).
    """

    gain_rad_s: np.ndarray
    gain_response: np.ndarray
    phase_rad_s: np.ndarray
    phase_response: np.ndarray
    frequency_range_rad_s: tuple[float, float]


def _cayley(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float):
    """(A_c, B_c, C_c, D_c) of a sampled loop, or None when I + A is (nearly) singular."""
    n = a.shape[0]
    eye = np.eye(n)
    _, _, minv, info = lapack.dgesv(a + eye, eye)  # what numpy.linalg.inv does
    if info or not float(np.abs(minv).max()) < 1e10:  # a pole within ~1e-10 of z = -1 (or NaN)
        return None
    mb = minv @ b
    ac = eye - 2.0 * minv
    return ac, math.sqrt(2.0) * mb, math.sqrt(2.0) * (c @ minv), d - float(c @ mb)


def eigenvalues(m: np.ndarray) -> np.ndarray:
    """Eigenvalues of a real square matrix by LAPACK ``dgeev`` (balanced), called directly: for the
    20-odd states of a loop numpy's wrapper costs about as much as the decomposition.  The same
    call as ``numpy.linalg.eigvals`` and ``numpy.linalg.eig`` make, so the same values to the bit
    (those of M^T, which a C-ordered array would pass without a copy, differ by rounding: enough
    to move a defective cluster of integrators at 0 across the stability tolerance)."""
    m = np.asarray(m, dtype=float)
    if not m.size:
        return np.zeros(0, dtype=complex)
    wr, wi, _, _, info = lapack.dgeev(m, compute_vl=0, compute_vr=0)
    if info:
        raise np.linalg.LinAlgError(f"dgeev: info {info}")
    return wr + 1j * wi


def _negative_real(mu: np.ndarray) -> np.ndarray:
    """sqrt(-mu) of the eigenvalues mu on the negative real axis (within :data:`AXIS_TOL`)."""
    sel = (mu.real < 0) & (np.abs(mu.imag) <= AXIS_TOL * np.abs(mu))
    return np.sqrt(-mu.real[sel])


def _gain_candidates(a, b, c, d) -> np.ndarray | None:
    """nu > 0 where |L(j nu)| may be 1: zeros of the even part of (L - 1) / (L + 1)."""
    if abs(d * d - 1.0) < 1e-8:
        return None
    af = a - np.outer(b / (1.0 + d), c)
    return _negative_real(eigenvalues(af @ af - np.outer(b * (2.0 / (d * d - 1.0)), c @ af)))


def _phase_candidates(a, b, c) -> np.ndarray:
    """nu > 0 where Im L(j nu) may be 0: zeros of p Q(p) at p = -nu^2."""
    n = a.shape[0]
    a2 = a @ a
    cb = float(c @ b)
    if cb != 0.0 and abs(cb) >= _RELATIVE_DEGREE_TOL * float(np.abs(b * c).sum()):
        return _negative_real(eigenvalues(a2 - np.outer(b / cb, c @ a2)))
    pencil = np.zeros((n + 1, n + 1))
    pencil[:n, :n], pencil[:n, n], pencil[n, :n] = a2, b, c
    e = np.zeros((n + 1, n + 1))
    e[:n, :n] = np.eye(n)
    alpha, beta = scipy.linalg.eig(pencil, e, right=False, homogeneous_eigvals=True,
                                   check_finite=False)
    scale = max(1.0, float(np.abs(a2).sum(axis=0).max()))
    finite = np.abs(alpha) < 1e8 * scale * np.abs(beta)
    return _negative_real(alpha[finite] / beta[finite])


def _solve(a: np.ndarray, rhs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """x[k] = (s[k] I - A)^-1 rhs[k] (rhs (k, n) or (n,))."""
    n = a.shape[0]
    mat = np.empty((s.size, n, n), dtype=complex)
    mat[:] = -a
    diag = np.arange(n)
    mat[:, diag, diag] += s[:, None]
    if rhs.ndim == 1:
        return np.linalg.solve(mat, rhs[:, None])[:, :, 0]
    return np.linalg.solve(mat, rhs[:, :, None])[:, :, 0]


def _variable(omega: np.ndarray, dt: float) -> np.ndarray:
    return np.exp(1j * omega * dt) if dt else 1j * omega


def _residual(val: np.ndarray, phase: np.ndarray) -> np.ndarray:
    mag = np.abs(val)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.abs(np.log(mag))
        out[phase] = np.abs(val.imag[phase]) / mag[phase]
    return out


def _newton(a, b, c, d, omega, phase, dt):
    """Newton on log|L| = 0 (gain) or tan(angle L) = 0 (phase); (omega, L) or None."""
    w = np.array(omega, dtype=float)
    for _ in range(_NEWTON_ITERATIONS):
        s = _variable(w, dt)
        x = _solve(a, b, s)
        val = x @ c + d
        der = -(_solve(a, x, s) @ c) * (1j * dt * s if dt else 1j)
        if np.all(_residual(val, phase) <= RESIDUAL_TOL):
            return w, val
        dlog = der / val
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(phase, -np.tan(np.angle(val)) / dlog.imag,
                            -np.log(np.abs(val)) / dlog.real)
        if not np.all(np.isfinite(step)):
            return None
        w = w + np.clip(step, -0.1 * w, 0.1 * w)
    return None


def _pole_zero_response(s: np.ndarray, poles: np.ndarray, closed_poles: np.ndarray,
                        d: float) -> np.ndarray:
    """L(s) = (1 + D) prod(s - closed poles) / prod(s - poles) - 1 (the determinant of
    sI - A + B C / (1 + D) over that of sI - A): O(n) per point.  Symmetric functions of the
    eigenvalues are well conditioned, so a defective cluster (the loop's integrators) costs no
    accuracy away from it; the residual test catches the rest."""
    ratios = (s[:, None] - closed_poles[None, :]) / (s[:, None] - poles[None, :])
    return (1.0 + d) * ratios.prod(axis=1) - 1.0


def crossovers(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float = 0.0, *, dt: float = 0.0,
               w_min: float = 1e-2, w_max: float = 1e5, poles: np.ndarray | None = None,
               closed_poles: np.ndarray | None = None) -> Crossovers | None:
    """Gain and phase crossovers of the SISO loop L = C (sI - A)^-1 B + D by eigenvalues (module
    docstring), or None when the method cannot vouch for its result.

    Parameters
    ----------
    a, b, c, d : array_like
        State-space matrices of L (``b`` a column or vector, ``c`` a row or vector, ``d`` a scalar).
    dt : float
        Sampling period of a discrete loop (z = exp(j omega dt)); 0 for a continuous one.
    w_min, w_max : float
        Frequency range searched, rad/s; a sampled loop's is cut at its Nyquist frequency as in
        :func:`flexdesign.analysis.margins.margin_grid`.
    poles, closed_poles : ndarray, optional
        Eigenvalues of A and of A - B C / (1 + D), when known (``poles`` is computed when only
        ``closed_poles`` is given): L at the candidates then follows from them
        (``_pole_zero_response``) instead of linear solves.

    Returns
    -------
    Crossovers or None
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float).reshape(-1)
    c = np.asarray(c, dtype=float).reshape(-1)
    d = float(np.asarray(d, dtype=float).ravel()[0]) if np.size(d) else 0.0
    if dt:
        w_max = min(w_max, math.pi / dt * (1 - 1e-6))
    if a.shape[0] == 0:
        return None
    ab, _, _, scale, info = lapack.dgebal(a, scale=1, permute=0)
    if info:
        return None
    bb, cb = b / scale, c * scale
    cont = _cayley(ab, bb, cb, d) if dt else (ab, bb, cb, d)
    if cont is None:
        return None
    gain = _gain_candidates(*cont)
    if gain is None:
        return None
    nu = np.concatenate([gain, _phase_candidates(*cont[:3])])
    w = 2.0 * np.arctan(nu) / dt if dt else nu
    # a crossover in the range has its candidate within ~1e-7 of it; those farther outside are
    # none (below w_min they include the ill-conditioned cluster of the loop's integrators at 0)
    near = np.flatnonzero((w > (1 - _RANGE_SLACK) * w_min) & (w < (1 + _RANGE_SLACK) * w_max))
    w, phase = w[near], near >= gain.size
    if not w.size:
        return Crossovers(w, w.astype(complex), w, w.astype(complex), (float(w_min), float(w_max)))
    if closed_poles is None:
        val = _solve(ab, bb, _variable(w, dt)) @ cb + d
    else:
        val = _pole_zero_response(_variable(w, dt),
                                  eigenvalues(ab) if poles is None else np.asarray(poles, complex),
                                  np.asarray(closed_poles, dtype=complex), d)
    # phase candidates on the positive real axis are no crossovers; the rest must converge
    keep = ~phase | (val.real < 0)
    if not keep.all():
        w, phase, val = w[keep], phase[keep], val[keep]
    off = _residual(val, phase) > RESIDUAL_TOL
    if off.any():
        refined = _newton(ab, bb, cb, d, w[off], phase[off], dt)
        if refined is None:
            return None
        w[off], val[off] = refined
        if np.any(phase & (val.real >= 0)):
            return None
    inside = (w > w_min) & (w < w_max)
    ig, ip = _unique(w, inside & ~phase), _unique(w, inside & phase)
    return Crossovers(w[ig], val[ig], w[ip], val[ip], (float(w_min), float(w_max)))


def _unique(w: np.ndarray, sel: np.ndarray) -> list[int]:
    """Indices of ``w[sel]`` by increasing frequency, points within 1e-9 (relative) of the previous
    one left out (a crossover found twice)."""
    ws = w.tolist()
    out: list[int] = []
    last = -math.inf
    for i in sorted((i for i, x in enumerate(sel.tolist()) if x), key=ws.__getitem__):
        if ws[i] - last > 1e-9 * ws[i]:
            out.append(i)
            last = ws[i]
    return out
