"""Signals from files that drive a run: a reference theta_d(t) for a closed-loop run
(``[trajectory] kind = "file"``) and a voltage u(t) for an open-loop one (law ``open_loop``,
``flexdesign run --voltage``).

Both are read with :func:`flexdesign.timeseries.read_table` (CSV with a header row, or Parquet;
its checks: ``docs/inputs.md``) and evaluated two ways from one definition: at the samples of the
digital loop in numpy (the rows the compiled loop receives next to t_k, no Python per sample), and
as CasADi expressions of time for the continuous loop.

**Reference** (:class:`FileReference`; columns ``t`` [s], ``theta_d`` [rad], optionally
``theta_d_dot`` [rad/s] and ``theta_d_ddot`` [rad/s2]).  Between the file's samples the reference
is one piecewise polynomial, and its rate and acceleration are that polynomial's derivatives:

- ``theta_d`` only: the cubic spline through the samples with not-a-knot ends
  (``scipy.interpolate.CubicSpline``);
- ``theta_d`` and ``theta_d_dot``: the cubic Hermite polynomial matching both at every sample;
- all three: the quintic Hermite polynomial matching all three (what
  ``scipy.interpolate.BPoly.from_derivatives`` builds; its coefficients are written here in
  closed form, vectorised, because that function loops in Python: 2 s for a 30 s file at 1 kHz),
  so the samples are reproduced exactly.

``theta_d_ddot`` without ``theta_d_dot`` is refused.  Before the file's first time and after its
last the reference holds the first / last value with rate and acceleration 0: a run longer than
the file is allowed and rests at the file's last angle.

**Voltage** (:class:`VoltageSignal`; columns ``t`` [s], ``u`` [V]): a zero-order hold of the
samples, u(t) = u_i for t_i <= t < t_i+1, held at the first value before t_0 and at the last after
t_n (a time within a millionth of the file's shortest interval of a sample counts as that
sample's, so a loop sampling at the file's own times reads each sample once).  The digital loop
reads u(t_k) at each sample and holds it over the period; a file sampled at the loop's rate is
applied sample for sample.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline, PPoly

from .cache import LruCache
from .errors import ParameterError
from .params import TrajectoryParams
from .timeseries import read_table

__all__ = ["REFERENCE_COLUMNS", "VOLTAGE_COLUMNS", "FileReference", "VoltageSignal",
           "reference_from_samples", "read_reference", "file_reference", "read_voltage",
           "row_at_sample"]

#: Columns of a reference file: (name, unit); the first two are required.
REFERENCE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("t", "s"), ("theta_d", "rad"), ("theta_d_dot", "rad/s"), ("theta_d_ddot", "rad/s2"))
#: Columns of a voltage file: (name, unit).
VOLTAGE_COLUMNS: tuple[tuple[str, str], ...] = (("t", "s"), ("u", "V"))
_SNAP = 1e-6  # a time within this fraction of the shortest interval of a sample is that sample's


def _index_expression(t: ca.SX, grid: np.ndarray, snap: float) -> ca.SX:
    """The index i of the interval [t_i, t_i+1) that holds ``t`` (clamped to the grid), as a
    CasADi expression: the floor of a linear interpolant of i over the grid."""
    n = grid.size
    lookup = ca.interpolant("index", "linear", [grid], np.arange(n, dtype=float))
    tc = ca.fmin(ca.fmax(t, grid[0]), grid[-1])
    return ca.fmin(ca.fmax(ca.floor(lookup(tc) + snap), 0), n - 1)


def _gather(index: ca.SX, table: np.ndarray, name: str) -> ca.SX:
    """Row ``index`` (an integer-valued expression) of ``table`` (rows: samples) as a column:
    a linear interpolant over the row numbers, exact at the integers."""
    rows = np.arange(table.shape[0], dtype=float)
    if table.shape[0] == 1:
        return ca.SX(ca.DM(np.asarray(table[0], dtype=float)))
    f = ca.interpolant(name, "linear", [rows], np.asarray(table, dtype=float).ravel(order="C"))
    return f(index)


def row_at_sample(t_k: ca.SX, rows: np.ndarray, period: float) -> ca.SX:
    """Row k of ``rows`` (one row per sample) at the sample time t_k = k ``period``, as a CasADi
    expression: k = round(t_k / period), clamped to the table (a time past its last row reads
    the last row).  The rows are constants of the expression (a linear interpolant over the row
    numbers, exact at the integers): what an FMU carries as a table in its generated C.

    Raises
    ------
    ParameterError
        ``rows`` is not a non-empty 2-D table of finite numbers, or ``period`` is not > 0.
    """
    rows = np.asarray(rows, dtype=float)
    if rows.ndim != 2 or rows.shape[0] < 1 or not np.all(np.isfinite(rows)):
        raise ParameterError(f"rows: a non-empty 2-D table of finite numbers, got shape "
                             f"{rows.shape}")
    if not period > 0:
        raise ParameterError(f"period: must be > 0, got {period!r}")
    k = ca.fmin(ca.fmax(ca.floor(t_k / period + 0.5), 0), rows.shape[0] - 1)
    return _gather(k, rows, "reference_samples")


@dataclass(frozen=True)
class FileReference:
    """A reference theta_d(t) between samples: one piecewise polynomial (module docstring).

    Attributes
    ----------
    poly : scipy.interpolate.PPoly
        theta_d between the first and the last time, rad.
    rule : str
        How the derivatives were obtained (``"cubic spline"``, ``"cubic Hermite"``,
        ``"quintic Hermite"``).
    source : str
        Where the samples came from (the file).
    """

    poly: PPoly
    rule: str
    source: str = ""
    _d1: PPoly = field(init=False, repr=False, compare=False)
    _d2: PPoly = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_d1", self.poly.derivative(1))
        object.__setattr__(self, "_d2", self.poly.derivative(2))

    @property
    def t_start(self) -> float:
        """The file's first time, s."""
        return float(self.poly.x[0])

    @property
    def t_end(self) -> float:
        """The file's last time, s."""
        return float(self.poly.x[-1])

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta_d [rad], its rate [rad/s] and acceleration [rad/s2] at times ``t`` [s] (the
        first / last value held outside the file's times, rates 0 there)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tc = np.clip(t, self.t_start, self.t_end)
        inside = (t >= self.t_start) & (t <= self.t_end)
        return (self.poly(tc), np.where(inside, self._d1(tc), 0.0),
                np.where(inside, self._d2(tc), 0.0))

    def expressions(self, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """theta_d, its rate and acceleration at ``t`` as CasADi expressions: the same
        polynomial pieces as ``__call__`` (coefficients looked up by interval)."""
        x, c = self.poly.x, self.poly.c  # c[k, i]: coefficient of (t - x_i)^(deg - k)
        deg = c.shape[0] - 1
        i = ca.fmin(_index_expression(t, x, 0.0), x.size - 2)
        coef = _gather(i, c.T, "reference_coefficients")
        start = _gather(i, x[:-1, None], "reference_breaks")
        tc = ca.fmin(ca.fmax(t, x[0]), x[-1])
        s = tc - start
        value = d1 = d2 = 0
        for k in range(deg + 1):
            p = deg - k
            value = value + coef[k] * s**p
            if p >= 1:
                d1 = d1 + p * coef[k] * s**(p - 1)
            if p >= 2:
                d2 = d2 + p * (p - 1) * coef[k] * s**(p - 2)
        inside = ca.logic_and(t >= x[0], t <= x[-1])
        return value, ca.if_else(inside, d1, 0), ca.if_else(inside, d2, 0)


def reference_from_samples(t: Sequence[float], theta_d: Sequence[float],
                           theta_d_dot: Sequence[float] | None = None,
                           theta_d_ddot: Sequence[float] | None = None, *,
                           source: str = "") -> FileReference:
    """The reference through samples by the rule of the module docstring.

    Raises
    ------
    ParameterError
        ``theta_d_ddot`` without ``theta_d_dot``.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(theta_d, dtype=float)
    if theta_d_ddot is not None and theta_d_dot is None:
        raise ParameterError(f"{source or 'reference'}: column 'theta_d_ddot' needs "
                             "'theta_d_dot' as well (or give theta_d alone: the derivatives of "
                             "its cubic spline)")
    if theta_d_dot is None:
        return FileReference(CubicSpline(t, y, bc_type="not-a-knot"), "cubic spline", source)
    yd = np.asarray(theta_d_dot, dtype=float)
    if theta_d_ddot is None:
        return FileReference(CubicHermiteSpline(t, y, yd), "cubic Hermite", source)
    return FileReference(_quintic_hermite(t, y, yd, np.asarray(theta_d_ddot, dtype=float)),
                         "quintic Hermite", source)


def _quintic_hermite(t: np.ndarray, y: np.ndarray, yd: np.ndarray, ydd: np.ndarray) -> PPoly:
    """The piecewise quintic matching value, rate and acceleration at every sample: on
    [t_i, t_i+1], s = t - t_i, h = t_i+1 - t_i, p(s) = y_i + y'_i s + y''_i s^2 / 2
    + a_3 s^3 + a_4 s^4 + a_5 s^5 with a_3..a_5 solving p, p', p'' = y, y', y'' at s = h."""
    h = np.diff(t)
    y0, y1, d0, d1, e0, e1 = y[:-1], y[1:], yd[:-1], yd[1:], ydd[:-1], ydd[1:]
    r0 = y1 - y0 - d0 * h - e0 * h**2 / 2   # what the cubic part must add at s = h
    r1 = (d1 - d0 - e0 * h) * h
    r2 = (e1 - e0) * h**2
    a3 = (20 * r0 - 8 * r1 + r2) / (2 * h**3)
    a4 = (-30 * r0 + 14 * r1 - 2 * r2) / (2 * h**4)
    a5 = (12 * r0 - 6 * r1 + r2) / (2 * h**5)
    return PPoly(np.vstack([a5, a4, a3, e0 / 2, d0, y0]), t)


def read_reference(path: str | Path, *, what: str = "trajectory.file",
                   period: float | None = None) -> FileReference:
    """The reference of a file (:data:`REFERENCE_COLUMNS`; checked by
    :func:`flexdesign.timeseries.read_table`, ``period`` its shortest span)."""
    names = [n for n, _ in REFERENCE_COLUMNS]
    table = read_table(path, columns=names[:2], optional=names[2:], what=what,
                       units=dict(REFERENCE_COLUMNS), period=period)
    return reference_from_samples(table["t"], table["theta_d"], table.get("theta_d_dot"),
                                  table.get("theta_d_ddot"), source=f"{what}: {path}")


_REFERENCES: LruCache[FileReference] = LruCache(
    "inputsignals.references", maxsize=16,
    holds="FileReference of a reference file by (path, mtime, size, period)")


def file_reference(traj: TrajectoryParams, *, period: float | None = None) -> FileReference:
    """The reference of ``traj.file`` (``kind = "file"``), read once per file version.

    Raises
    ------
    ParameterError
        ``traj.kind`` is not ``"file"``, or the file is bad (:func:`read_reference`).
    """
    if traj.kind != "file":
        raise ParameterError(f"trajectory.kind: the reference is read from a file with kind = "
                             f"'file', got {traj.kind!r}")
    try:
        st = os.stat(traj.file)
        version = (st.st_mtime_ns, st.st_size)
    except OSError:
        version = None  # read_reference names the problem
    if version is None:
        return read_reference(traj.file, period=period)
    return _REFERENCES.get((traj.file, *version, period),
                           lambda: read_reference(traj.file, period=period))


@dataclass(frozen=True)
class VoltageSignal:
    """A voltage u(t): the zero-order hold of samples (module docstring).

    Attributes
    ----------
    t, u : ndarray
        Sample times [s] (strictly increasing) and voltages [V].
    source : str
        Where the samples came from.
    """

    t: np.ndarray
    u: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        u = np.asarray(self.u, dtype=float)
        if t.ndim != 1 or t.shape != u.shape or t.size < 1:
            raise ParameterError(f"{self.source or 'voltage'}: t and u must be 1-D arrays of the "
                                 f"same length >= 1, got shapes {t.shape} and {u.shape}")
        if t.size > 1 and not np.all(np.diff(t) > 0):
            raise ParameterError(f"{self.source or 'voltage'}: t must increase strictly")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "u", u)

    @property
    def _snap(self) -> float:
        return _SNAP * float(np.min(np.diff(self.t))) if self.t.size > 1 else 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """u [V] at times ``t`` [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        i = np.searchsorted(self.t, t + self._snap, side="right") - 1
        return self.u[np.clip(i, 0, self.t.size - 1)]

    def expression(self, t: ca.SX) -> ca.SX:
        """u at ``t`` as a CasADi expression (the same hold as ``__call__``)."""
        if self.t.size == 1:
            return ca.SX(float(self.u[0]))
        i = _index_expression(t, self.t, _SNAP)
        return _gather(i, self.u[:, None], "voltage")


def read_voltage(path: str | Path, *, what: str = "--voltage",
                 period: float | None = None) -> VoltageSignal:
    """The voltage of a file (:data:`VOLTAGE_COLUMNS`; checked by
    :func:`flexdesign.timeseries.read_table`, ``period`` its shortest span)."""
    table = read_table(path, columns=[n for n, _ in VOLTAGE_COLUMNS], what=what,
                       units=dict(VOLTAGE_COLUMNS), period=period)
    return VoltageSignal(table["t"], table["u"], source=f"{what}: {path}")
