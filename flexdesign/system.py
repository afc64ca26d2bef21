"""Symbolic continuous-time systems: the one representation shared by simulation, analysis and FMU.

A :class:`SymbolicSystem` holds CasADi ``SX`` expressions

    dx/dt = ode(t, x, u, p),    y = output(t, x, u, p)

together with tables that name every scalar in ``x``, ``u``, ``p`` and ``y`` (unit, description,
start or nominal value, bounds).  The plant, the controller and the closed loop are built once as
such systems (:mod:`flexdesign.closedloop`); :mod:`analysis` linearises them with CasADi Jacobians
and :mod:`fmu` exports them with ``casadi.DaeBuilder``.  Nothing downstream re-types an equation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .errors import ParameterError
from .schema import did_you_mean

__all__ = ["Variable", "SymbolicSystem", "override_vector"]


@dataclass(frozen=True)
class Variable:
    """One scalar of a symbolic system.

    Attributes
    ----------
    name : str
        Identifier, unique within its system (valid C/FMI name: letters, digits, ``_``).
    unit : str
        Unit string, e.g. ``"rad"``, ``"V"``, ``"V.s2/rad"``; ``""`` for dimensionless.
    description : str
        One-line human-readable description.
    value : float
        Start value (states, inputs) or nominal value (parameters); NaN for outputs.
    min, max : float or None
        Physically admissible range (inclusive), ``None`` when unbounded.
    min_exclusive : bool
        True when ``min`` itself is not admissible (e.g. a strictly positive inertia).
    derived : bool
        True for a parameter that flexdesign computes from other keys of the parameter set (the
        modal data of the link, the encoder resolution): it is a symbol so that one compiled model
        serves every parameter set, but it is never set on its own (change the keys it comes from).
    """

    name: str
    unit: str
    description: str
    value: float = float("nan")
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False
    derived: bool = False

    def admits(self, value: float) -> bool:
        """Return True when ``value`` is finite and inside the admissible range."""
        if not np.isfinite(value):
            return False
        if self.min is not None:
            if value < self.min or (self.min_exclusive and value == self.min):
                return False
        return self.max is None or value <= self.max


def override_vector(table: Sequence[Variable], overrides: Mapping[str, float] | None, *,
                    label: str = "overrides") -> np.ndarray:
    """Values of ``table`` (start/nominal) with entries replaced by name, each checked.

    Raises
    ------
    ParameterError
        An unknown name, a derived parameter, a non-number, or a value outside the variable's
        admissible range; the message names ``label.name`` and the rule.
    """
    out = np.array([v.value for v in table], dtype=float)
    names = [v.name for v in table]
    for key, value in (overrides or {}).items():
        if key not in names:
            raise ParameterError(f"{label}: unknown name {key!r}{did_you_mean(key, names)}")
        var = table[names.index(key)]
        if var.derived:
            raise ParameterError(f"{label}.{key}: is derived from other keys of the parameter set "
                                 f"({var.description}); change those instead")
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not var.admits(float(value)):
            raise ParameterError(f"{label}.{key}: {value!r} is outside the admissible range of "
                                 f"{var.description}")
        out[names.index(key)] = float(value)
    return out


@dataclass(frozen=True)
class SymbolicSystem:
    """A continuous-time system as CasADi expressions with named scalars.

    Attributes
    ----------
    name : str
        Short identifier (``"closed_loop"``, ``"plant"``, ``"controller"``).
    description : str
        One-line description.
    t, x, u, p : casadi.SX
        Time (scalar) and column vectors of state, input and parameter symbols.
    ode : casadi.SX
        ``dx/dt`` (x[k+1] when ``period`` > 0), same length as ``x``.
    output : casadi.SX
        Output expressions, same length as ``outputs``.
    states, inputs, parameters, outputs : tuple of Variable
        Tables naming each scalar, in the order of ``x``, ``u``, ``p`` and ``output``.
    period : float
        0 for a continuous-time system; the sampling period of a discrete-time one, whose
        ``ode`` is then the update x[k+1] (a discrete-time control law on its own).
    """

    name: str
    description: str
    t: ca.SX
    x: ca.SX
    u: ca.SX
    p: ca.SX
    ode: ca.SX
    output: ca.SX
    states: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    period: float = 0.0
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for label, sym, table in (
            ("x", self.x, self.states),
            ("u", self.u, self.inputs),
            ("p", self.p, self.parameters),
            ("output", self.output, self.outputs),
        ):
            if sym.numel() != len(table):
                raise ValueError(f"{self.name}: {label} has {sym.numel()} entries, table {len(table)}")
        if self.ode.numel() != self.x.numel():
            raise ValueError(f"{self.name}: ode has {self.ode.numel()} entries, x {self.x.numel()}")
        names = [v.name for v in (*self.states, *self.inputs, *self.parameters, *self.outputs)]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"{self.name}: duplicate variable names {dup}")

    # -- convenient views -------------------------------------------------------------------------
    def function(self) -> ca.Function:
        """``casadi.Function(name, [t, x, u, p], [ode, output])`` (cached)."""
        if "f" not in self._cache:
            self._cache["f"] = ca.Function(
                self.name, [self.t, self.x, self.u, self.p], [self.ode, self.output],
                ["t", "x", "u", "p"], ["ode", "output"],
            )
        return self._cache["f"]

    @property
    def x0(self) -> np.ndarray:
        """Start values of the states."""
        return np.array([v.value for v in self.states], dtype=float)

    @property
    def u0(self) -> np.ndarray:
        """Nominal (start) values of the inputs."""
        return np.array([v.value for v in self.inputs], dtype=float)

    @property
    def p0(self) -> np.ndarray:
        """Nominal values of the parameters (from the parameter set the system was built from)."""
        return np.array([v.value for v in self.parameters], dtype=float)

    def index(self, name: str) -> tuple[str, int]:
        """Return ``(kind, position)`` of a named scalar; kind is x, u, p or y."""
        for kind, table in (("x", self.states), ("u", self.inputs), ("p", self.parameters),
                            ("y", self.outputs)):
            for i, v in enumerate(table):
                if v.name == name:
                    return kind, i
        raise KeyError(f"{self.name}: no variable named {name!r}")

    def parameter_vector(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """Nominal parameter vector with entries replaced by name (see :func:`override_vector`)."""
        return override_vector(self.parameters, overrides, label="parameters")

    def input_vector(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """Start input vector with entries replaced by name (see :func:`override_vector`)."""
        return override_vector(self.inputs, overrides, label="inputs")
