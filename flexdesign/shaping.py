"""Input shaping of the reference: ZV, ZVD and EI impulse sequences, and their residual vibration.

A shaper is a sequence of impulses (amplitudes A_i > 0 summing to 1, times t_1 = 0 < t_2 < ...)
convolved with the reference: theta_d,shaped(t) = sum A_i theta_d(t - t_i), and the same for its
derivatives, so the three stay consistent.  For a mode of natural frequency omega and damping ratio
zeta, with omega_d = omega sqrt(1 - zeta^2), K = exp(-zeta pi / sqrt(1 - zeta^2)) and
T = 2 pi / omega_d (Singer & Seering 1990, "Preshaping command inputs to reduce system vibration",
J. Dyn. Sys. Meas. Control 112(1)):

- ZV (zero vibration): A = [1, K] / (1 + K) at t = [0, T/2];
- ZVD (zero vibration and derivative): A = [1, 2K, K^2] / (1 + K)^2 at t = [0, T/2, T];
- EI (extra insensitive; Singhose, Seering & Singer 1994, "Residual vibration reduction using
  vector diagrams to generate shaped inputs", J. Mech. Des. 116(2)): three impulses, the last at
  T, that leave the residual vibration at the tolerance V_tol (5 %) at the design frequency and
  zero at one frequency on either side.  Undamped, A = [(1 + V)/4, (1 - V)/2, (1 + V)/4] at
  [0, T/2, T]; damped, the conditions are solved numerically from that start; the result agrees
  with Singhose's published curve fits for V_tol = 5 % to 1e-3 over 0 <= zeta <= 0.2
  (``tests/flexdesign/test_shaping.py``).

The residual vibration of a shaper on a mode (the amplitude left after the last impulse, relative
to one unit impulse) is

    V(omega, zeta) = exp(-zeta omega t_n) sqrt(C^2 + S^2),
    C = sum A_i exp(zeta omega t_i) cos(omega_d t_i),  S = sum A_i exp(zeta omega t_i) sin(omega_d t_i).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .errors import ParameterError
from .schema import FieldInfo, check

__all__ = ["SHAPERS", "SHAPER", "EI_TOLERANCE", "IMPULSES", "Shaper", "shaper", "residual_vibration",
           "sensitivity"]

#: Shaper kinds (``[trajectory] shaper``).
SHAPERS = ("none", "zv", "zvd", "ei")
#: The rule of a shaper's kind (``trajectory.shaper``, ``--shaper``, ``--laws LAW+SHAPER``).
SHAPER = FieldInfo("", "input shaper of the reference", "choice", choices=SHAPERS)
#: Residual-vibration tolerance of the EI shaper at its design frequency (the customary 5 %).
EI_TOLERANCE = 0.05
#: Impulses of each kind.
IMPULSES = {"none": 1, "zv": 2, "zvd": 3, "ei": 3}


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence.

    Attributes
    ----------
    kind : str
        One of :data:`SHAPERS`.
    frequency_hz, damping : float
        The design mode (NaN for ``"none"``).
    amplitudes, times_s : tuple of float
        The impulses (``"none"``: one unit impulse at 0).
    """

    kind: str
    frequency_hz: float
    damping: float
    amplitudes: tuple[float, ...]
    times_s: tuple[float, ...]

    @property
    def duration_s(self) -> float:
        """Time of the last impulse: how much longer a shaped move lasts."""
        return self.times_s[-1]

    def as_dict(self) -> dict:
        """JSON-ready form (``metrics.json`` ``shaper``)."""
        return {"kind": self.kind,
                "frequency_hz": None if math.isnan(self.frequency_hz) else self.frequency_hz,
                "damping": None if math.isnan(self.damping) else self.damping,
                "amplitudes": list(self.amplitudes), "times_s": list(self.times_s)}


def _vector(a: np.ndarray, t: np.ndarray, omega: float, zeta: float) -> complex:
    """sum A_i exp(zeta omega t_i) exp(j omega_d t_i), scaled by exp(-zeta omega t_n)."""
    wd = omega * math.sqrt(1.0 - zeta**2)
    return complex(np.sum(a * np.exp(zeta * omega * (t - t[-1])) * np.exp(1j * wd * t)))


def residual_vibration(amplitudes, times_s, frequency_hz: float, damping: float) -> float:
    """Residual vibration V of an impulse sequence on a mode (module docstring)."""
    a, t = np.asarray(amplitudes, dtype=float), np.asarray(times_s, dtype=float)
    return abs(_vector(a, t, 2 * math.pi * frequency_hz, damping))


def _ei(omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """The damped EI shaper: the last impulse at T, V = V_tol at omega, V = 0 at one frequency
    on either side (unknowns A_1, A_2, t_2 and the two frequencies)."""
    wd = omega * math.sqrt(1.0 - zeta**2)
    period = 2 * math.pi / wd
    v = EI_TOLERANCE
    a0 = np.array([(1 + v) / 4, (1 - v) / 2, (1 + v) / 4])
    if zeta == 0.0:
        return a0, np.array([0.0, period / 2, period])

    def conditions(z: np.ndarray) -> np.ndarray:
        a1, a2, t2, w_lo, w_hi = z
        a, t = np.array([a1, a2, 1.0 - a1 - a2]), np.array([0.0, t2, period])
        lo, hi = _vector(a, t, w_lo, zeta), _vector(a, t, w_hi, zeta)
        return np.array([lo.real, lo.imag, hi.real, hi.imag, abs(_vector(a, t, omega, zeta)) - v])

    # start: the undamped solution, whose zeros lie near omega (1 -/+ 0.14) for V_tol = 5 %
    start = np.array([a0[0], a0[1], period / 2, 0.86 * omega, 1.14 * omega])
    fit = least_squares(conditions, start, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    a1, a2, t2, w_lo, w_hi = fit.x
    a = np.array([a1, a2, 1.0 - a1 - a2])
    if np.max(np.abs(conditions(fit.x))) > 1e-9 or np.any(a <= 0) or not 0 < t2 < period \
            or not w_lo < omega < w_hi:
        raise ParameterError(f"trajectory.shaper_damping: no EI shaper for damping {zeta:g} "
                             "(the EI conditions have no solution with positive impulses)")
    return a, np.array([0.0, t2, period])


def shaper(kind: str, frequency_hz: float = math.nan, damping: float = math.nan) -> Shaper:
    """The impulse sequence of ``kind`` for a mode (module docstring).

    Raises
    ------
    ParameterError
        An unknown kind, or a frequency that is not > 0 / a damping outside [0, 1).
    """
    check("trajectory.shaper", SHAPER, kind)
    if kind == "none":
        return Shaper("none", math.nan, math.nan, (1.0,), (0.0,))
    if not (isinstance(frequency_hz, int | float) and math.isfinite(frequency_hz)
            and frequency_hz > 0):
        raise ParameterError(f"trajectory.shaper_frequency_hz: must be > 0 for the {kind} "
                             f"shaper, got {frequency_hz!r}")
    if not (isinstance(damping, int | float) and 0.0 <= damping < 1.0):
        raise ParameterError(f"trajectory.shaper_damping: must satisfy 0 <= value < 1 for the "
                             f"{kind} shaper, got {damping!r}")
    omega = 2 * math.pi * frequency_hz
    wd = omega * math.sqrt(1.0 - damping**2)
    period = 2 * math.pi / wd
    k = math.exp(-damping * math.pi / math.sqrt(1.0 - damping**2))
    if kind == "zv":
        a, t = np.array([1.0, k]) / (1 + k), np.array([0.0, period / 2])
    elif kind == "zvd":
        a, t = np.array([1.0, 2 * k, k**2]) / (1 + k) ** 2, np.array([0.0, period / 2, period])
    else:
        a, t = _ei(omega, damping)
    return Shaper(kind, float(frequency_hz), float(damping), tuple(float(x) for x in a),
                  tuple(float(x) for x in t))


def sensitivity(kinds: Sequence[str], damping: float, ratios: Sequence[float], *,
                skip_missing: bool = False) -> dict:
    """Residual vibration of each shaper designed for (1 Hz, ``damping``) on modes at
    ``ratios`` times the design frequency (the same damping): the robustness to a frequency
    error.  ``skip_missing`` leaves out a shaper that does not exist for that damping (EI above
    about 0.3) instead of raising."""
    bad = [k for k in kinds if k not in SHAPERS or k == "none"]
    if bad:
        raise ParameterError(f"kinds: {bad} are not shapers (one of zv, zvd, ei)")
    ratios = np.asarray(ratios, dtype=float)
    out = {}
    for kind in kinds:
        try:
            sh = shaper(kind, 1.0, damping)
        except ParameterError:
            if skip_missing:
                continue
            raise
        out[kind] = np.array([residual_vibration(sh.amplitudes, sh.times_s, r, damping)
                              for r in ratios])
    return {"ratios": ratios, "residual": out, "damping": float(damping)}
