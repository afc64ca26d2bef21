"""The controller interface: what a control law declares, and the checks every law passes.

A law is a class deriving from :class:`Law` with

- ``parameters``: a table of :class:`Parameter` (key in the config's ``[controller]`` section,
  unit, default, rule, description, tuning range).  Numbers are symbols of the compiled loop, so
  one loop serves every value; choices and counts (``rule="choice"``, ``"bool"``, ``"count"``)
  fix the structure; ``symbolic=False`` marks a number read only when the loop starts (an initial
  state) or by the design step (a weight of a Riccati design); ``designed=True`` a number the
  law's :meth:`Law.design` step computes from the plant, on the basis its ``basis`` says (below).
  A law whose designed numbers depend on a structural choice (the size of a gain matrix) lists
  them in :meth:`Law.parameter_table`;
- ``states``: a table of :class:`State` (name, unit, initial value or the key of the parameter
  holding it);
- ``signals``: internal signals (:class:`Signal`) for plots, tables and FMU outputs;
- optionally ``reported_estimates``: the plant parameters the law estimates on line, each the
  signal ``<name>_hat``; a run reports their final values (``metrics.json``, the batch table);
- ``time``: ``"continuous"`` (``equations`` returns the state derivative; the digital loop
  integrates it over a sampling period with the forward-Euler rule) or ``"discrete"``
  (``equations`` returns x[k+1]);
- :meth:`Law.equations`: the voltage, the state update and the signals as CasADi expressions of
  the state, the measured signals (:class:`Inputs`) and the parameters;
- optionally :meth:`Law.limited`, the law's anti-windup: its state update when the drive has a
  voltage limit and the command exceeds it (it sees the voltage the drive applies).

Everything downstream -- the compiled loop, the linearisation, the FMU tables, the tuning
variables and the batch columns -- reads these tables; a new law touches one file.

Design basis.  A designed number is computed from *a model of the arm*, and in a study whose runs
draw the plant (``robustness``, ``compare`` under an uncertainty spec, the scenarios of ``tune``)
each drawn plant is a true plant the controller does not know.  ``Parameter.basis`` says what the
number is designed on there: ``"nominal"`` (the default) -- the study's nominal parameter set
(its base configuration with the run's own ``[controller]`` keys), designed once and held fixed on
every drawn plant, as a controller designed from the nominal model is (the ``lqg`` gains, the
Stribeck velocity in the adaptive law's friction regressor); ``"plant"`` -- the run's own plant:
a calibration the controller takes on the arm it runs, such as the strain gauge's moment
calibration (a static load at the tip gives the moment per gauge reading of that arm, whatever its
EI).  A single configuration (``flexdesign run``, ``check``) is its own nominal set: every designed
number is computed on its plant.  :func:`flexdesign.design.nominal_design` computes the nominal
values; ``design=`` of :func:`flexdesign.simulate.simulate`,
:func:`flexdesign.closedloop.parameter_values` and
:func:`flexdesign.analysis.check.check_stability`, and the batch engine's
``BatchOptions(design="nominal")``, take them: the design step then computes only the numbers not
given (a law whose designed numbers are all ``"plant"`` ones is unaffected).

The measured signals a law reads (:data:`INPUTS`) are those of the digital controller: the
quantised hub angle and its velocity estimate, the strain gauge's curvature w''(x_g) and its rate
estimate (the root moment is ``EI w''(0)``: a law calibrates it with a parameter of its own), the
reference theta_d and its two derivatives, time, and the voltage of a signal given with the run
(``u_in``, read by a law with ``voltage_input``: the open-loop law).

:func:`check_law` runs every check of a law's tables and equations once and raises
:class:`LawError` naming the law and what is wrong; the loader applies it to user laws, the tests
to the built-in ones.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import casadi as ca
import numpy as np

from ..errors import ParameterError
from ..schema import RULES, FieldInfo, check_value

if TYPE_CHECKING:  # annotations only: the parameter set and the plant are layers above the laws
    from ..params import ParameterSet
    from ..plant import Plant

__all__ = [
    "BASES",
    "INPUTS",
    "RESERVED",
    "Inputs",
    "Outputs",
    "Parameter",
    "State",
    "Signal",
    "DesignModel",
    "LinearModelService",
    "DesignContext",
    "PointContext",
    "Law",
    "LawError",
    "UnusedParameterWarning",
    "check_law",
    "unused_parameters",
    "check_outputs",
    "column",
    "parameter_symbols",
]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_RULES = tuple(r for r in RULES if r not in ("seed", "names", "path"))  # a law's table: no
# seeds, lists or paths


class LawError(ParameterError):
    """A control law is invalid: a table entry, its dimensions or its equations."""


#: Measured and reference signals every law can read, with units (the fields of :class:`Inputs`).
INPUTS: tuple[tuple[str, str, str], ...] = (
    ("theta", "rad", "measured hub angle (encoder)"),
    ("theta_dot", "rad/s", "hub velocity estimate"),
    ("w0pp", "1/m", "measured curvature at the strain gauge w''(x_g)"),
    ("w0pp_dot", "1/(m.s)", "rate estimate of the gauge curvature"),
    ("theta_d", "rad", "desired hub angle (51)"),
    ("theta_d_dot", "rad/s", "desired hub velocity"),
    ("theta_d_ddot", "rad/s2", "desired hub acceleration"),
    ("t", "s", "time of the sample"),
    ("u_in", "V", "voltage of the run's input signal at the sample (a law with voltage_input: "
     "flexdesign run --voltage; 0 otherwise)"),
)

#: Names of the law's interface a law's parameters, states and signals must not take, checked when
#: the law is loaded: the signals it reads (:data:`INPUTS`), the sampling period ``p["period"]``,
#: the applied voltage its anti-windup sees (``u_limited``), and the names the FMUs add to the
#: loop's (the independent variable, the held voltage, the friction switch's event indicators:
#: :mod:`flexdesign.fmu.model`).  The names of the loop's own tables (plant, drive, sensors,
#: trajectory, shaper, signals) are derived from the tables by
#: :func:`flexdesign.closedloop.loop_names`, and refused when the law enters a loop
#: (:func:`flexdesign.closedloop.loop_law`).
RESERVED: frozenset[str] = frozenset({n for n, _, _ in INPUTS} | {
    "period", "u_limited", "time", "u_applied", "u_hold", "stick_band_upper", "stick_band_lower"})


@dataclass(frozen=True)
class Inputs:
    """What a law reads at a sample (CasADi SX scalars; see :data:`INPUTS`)."""

    theta: ca.SX
    theta_dot: ca.SX
    w0pp: ca.SX
    w0pp_dot: ca.SX
    theta_d: ca.SX
    theta_d_dot: ca.SX
    theta_d_ddot: ca.SX
    t: ca.SX
    u_in: ca.SX | float = 0.0


@dataclass(frozen=True)
class Outputs:
    """What :meth:`Law.equations` returns.

    Attributes
    ----------
    u : casadi.SX
        The control voltage, V (scalar).
    next : casadi.SX
        dx/dt (continuous-time law) or x[k+1] (discrete-time law), one entry per state.
    signals : mapping of str to casadi.SX
        Every signal of the law's ``signals`` table by name (scalars).
    """

    u: ca.SX
    next: ca.SX
    signals: Mapping[str, ca.SX] = field(default_factory=dict)


@dataclass(frozen=True)
class Parameter:
    """One entry of a law's ``[controller]`` table.

    Attributes
    ----------
    key : str
        Key in the config's ``[controller]`` section; ``"Gamma.J_h"`` for a sub-table entry.
    unit : str
        Unit (``"1"`` for a dimensionless number, ``""`` only for choices and switches).
    description : str
        One line, with the equation number where the law implements one.
    default : float, str or bool
        Default value (a number for the numeric rules, one of ``choices`` for a choice).
    rule : str
        Admissible values, as the rules of :mod:`flexdesign.schema`: ``"positive"`` (> 0),
        ``"nonnegative"``, ``"any"`` (finite), ``"ratio"`` (0 <= v < 1), ``"positive_or_inf"``,
        ``"choice"``, ``"bool"`` or ``"count"`` (an integer >= 1).
    choices : tuple of str
        The admissible strings of a choice.
    tune : (float, float) or tuple of str, optional
        What ``flexdesign tune`` searches by default (None: not tuned by default): a number's
        range (low, high), or for a choice the values searched (two or more of ``choices``).
        The built-in spec's design variables are these (docs/tune.md).
    symbolic : bool
        For numbers: a symbol of the compiled loop (default).  False for a number read only when
        the loop starts, e.g. the initial value of a state, or only by :meth:`Law.design`, e.g. a
        weight of an LQR design (it changes the designed values, not the loop).
    designed : bool
        The value comes from :meth:`Law.design` (not a config key; still a symbol that
        ``overrides`` may set).
    basis : str
        For a designed number, what a study designs it on (module docstring, Design basis):
        ``"nominal"`` (default; the nominal model, held fixed on every drawn plant) or
        ``"plant"`` (a calibration taken on the arm the controller runs: each run's own plant).
    """

    key: str
    unit: str
    description: str
    default: float | str | bool = math.nan
    rule: str = "positive"
    choices: tuple[str, ...] = ()
    tune: tuple[float, float] | tuple[str, ...] | None = None
    symbolic: bool = True
    designed: bool = False
    basis: str = "nominal"

    @property
    def symbol(self) -> str:
        """Name of the symbol (and of the FMU parameter): the key with ``.`` replaced by ``_``."""
        return self.key.replace(".", "_")

    @property
    def structural(self) -> bool:
        """True for a choice, a switch or a count: it fixes the expressions."""
        return self.rule in ("choice", "bool", "count")

    @property
    def in_loop(self) -> bool:
        """True for a number that is a symbol of the loop."""
        return self.symbolic and not self.structural

    @property
    def info(self) -> FieldInfo:
        """The rule as a :class:`flexdesign.schema.FieldInfo` (admissible range, messages)."""
        return FieldInfo(self.unit, self.description, self.rule, choices=self.choices)


@dataclass(frozen=True)
class State:
    """One state of a law.

    ``initial`` is a number, or the key of a ``symbolic=False`` parameter that holds it.
    """

    name: str
    unit: str
    description: str
    initial: float | str = 0.0


@dataclass(frozen=True)
class Signal:
    """A named internal signal of a law (an output of the loop, of its tables and FMUs)."""

    name: str
    unit: str
    description: str


@dataclass(frozen=True)
class DesignModel:
    """A linear model of the plant a design step designs on: dx/dt = A x + B u, y = C x.

    Attributes
    ----------
    A : ndarray
        df/dx, n x n.
    B : ndarray
        df/du, n x m: one column per plant input (``inputs``: the voltage ``u``, the disturbance
        torque ``tau_d``).
    C : ndarray
        dy/dx, one row per output asked for (``outputs``), n columns.
    states, inputs, outputs : tuple of str
        Names of the plant's states (its own coordinates: ``x_theta``, ``x_q_1``, ...), inputs and
        the outputs of the rows of ``C``.
    values : mapping of str to float
        The plant parameter values the model was evaluated with (by symbol name).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    values: Mapping[str, float]


class LinearModelService(Protocol):
    """The service :attr:`DesignContext.linear_model`: the context's plant linearised at the
    dwell of the check's small-signal model (hub at rest on theta_d = R, link undeformed, u = 0,
    friction on its sliding branch: the stick band v_stick = 0, so only the viscous slope F_V acts
    on the hub velocity), from the expressions the simulation and the check run."""

    def __call__(self, *, modes: int, outputs: Sequence[str],
                 overrides: Mapping[str, Any] | None = None) -> DesignModel:
        """The model with ``modes`` assumed modes and the rows ``outputs`` (plant outputs:
        ``theta``, ``theta_dot``, ``w0pp``, ``w0pp_dot``, ``w_tip``), of the context's parameter
        set with ``overrides`` (nested like a TOML document, e.g. ``{"drive": {"tau_e": 0.0}}``)."""
        ...


@dataclass(frozen=True)
class DesignContext:
    """What :meth:`Law.design` may use.

    The caller that runs the design step builds it (the loop layer,
    :func:`flexdesign.closedloop.design_context`): a law never builds a model of the plant itself,
    it asks the context for the one it needs (``docs/architecture.md``).

    Attributes
    ----------
    params : flexdesign.params.ParameterSet
        The whole parameter set (plant, link, sensors, trajectory, controller).
    plant : flexdesign.plant.Plant
        The plant structure and its values at the loop's number of modes.
    plant_values : mapping of str to float
        Value of every plant parameter symbol (modal data included).
    period : float
        Sampling period h, s.
    linear_model : LinearModelService
        ``linear_model(modes=..., outputs=..., overrides=...)`` -> :class:`DesignModel`: the
        plant linearised at the dwell (:class:`LinearModelService`), what the ``lqg`` law
        designs on.
    """

    params: ParameterSet
    plant: Plant
    plant_values: Mapping[str, float]
    period: float
    linear_model: LinearModelService


@dataclass(frozen=True)
class PointContext:
    """What :meth:`Law.operating_state` may use: an operating point of the linearisation.

    Attributes
    ----------
    point : str
        ``"dwell"`` or ``"peak_velocity"``.
    theta_d, theta_d_dot, theta_d_ddot : float
        The (frozen) reference.
    voltage : float
        The plant input that holds the point, V.
    plant_values : mapping of str to float
        The plant's parameter values (the friction branch of the point applied).
    estimates : str or mapping
        The caller's choice of frozen estimates (``"true"``, ``"zero"`` or values by label).
    """

    point: str
    theta_d: float
    theta_d_dot: float
    theta_d_ddot: float
    voltage: float
    plant_values: Mapping[str, float]
    estimates: str | Mapping[str, float] = "true"


class Law:
    """Base class of a control law (module docstring).

    Subclasses set the class attributes and implement :meth:`equations`; they may override
    :meth:`state_table` (states that depend on a structural choice), :meth:`parameter_table`
    (designed parameters that do), :meth:`design`, :meth:`design_report`,
    :meth:`operating_state`, :meth:`tune_spec` and ``frozen``.
    """

    #: Short name (a C identifier); the built-in laws are registered under it.
    name: ClassVar[str] = ""
    #: One line saying what the law is.
    description: ClassVar[str] = ""
    #: ``"continuous"`` or ``"discrete"``.
    time: ClassVar[str] = "continuous"
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    states: ClassVar[tuple[State, ...]] = ()
    signals: ClassVar[tuple[Signal, ...]] = ()
    #: States held constant in the linearisation (adaptation), by the label the analysis reports.
    frozen: ClassVar[Mapping[str, str]] = {}
    #: Plant parameters the law estimates on line, as (name, unit): the law's signal
    #: ``<name>_hat`` is the estimate (NaN where a variant does not estimate it).  A run reports
    #: their final values (``final_estimates`` of :func:`flexdesign.metrics.controller_metrics`,
    #: ``<name>_hat_final`` of the batch table).
    reported_estimates: ClassVar[tuple[tuple[str, str], ...]] = ()
    #: The law reads a voltage signal given with the run (:attr:`Inputs.u_in`: the law
    #: ``open_loop``, ``flexdesign run --voltage``): the loop takes it as a per-sample input.
    voltage_input: ClassVar[bool] = False

    # -- what a subclass provides ------------------------------------------------------------
    def equations(self, x: ca.SX, y: Inputs, p: Mapping[str, Any]) -> Outputs:
        """Voltage, state update and signals.

        Parameters
        ----------
        x : casadi.SX
            The state (order of :meth:`state_table`).
        y : Inputs
            Measured and reference signals.
        p : mapping
            Parameter values by key and by symbol: SX symbols for the numbers of the loop,
            Python values for the structural choices; ``p["period"]`` is the sampling period h
            (a number: what a discrete-time law steps by).
        """
        raise NotImplementedError

    def limited(self, x: ca.SX, y: Inputs, p: Mapping[str, Any], out: Outputs,
                applied: ca.SX) -> Outputs:
        """Anti-windup: the law's outputs when the drive can apply only ``applied``.

        Called only for a drive with a voltage limit (``drive.u_max`` finite), with ``out`` what
        :meth:`equations` returned for the same ``x``, ``y``, ``p`` and ``applied`` =
        clip(out.u, -u_max, u_max), the voltage the drive applies (a digital controller that
        knows its drive's limit computes it itself; ``applied != out.u`` means "at the limit").
        Only ``next`` of the result is used: the voltage stays ``out.u`` (the drive limits it)
        and the signals stay those of ``out``.  Default: ``out`` unchanged (no anti-windup).
        """
        return out

    def state_table(self, config: Mapping[str, Any]) -> tuple[State, ...]:
        """The states for a configuration (default: the ``states`` attribute)."""
        return tuple(self.states)

    def parameter_table(self, config: Mapping[str, Any]) -> tuple[Parameter, ...]:
        """The parameters for a configuration (default: the ``parameters`` attribute).

        A law may append ``designed`` parameters whose number depends on its structural choices
        (the entries of a gain matrix whose size is a ``count``); the config keys -- every entry
        that is not designed -- are always those of ``parameters``, in its order.
        """
        return tuple(self.parameters)

    def design(self, context: DesignContext, config: Mapping[str, Any]) -> Mapping[str, float]:
        """Values of the ``designed`` parameters from the plant (default: none).

        ``context`` holds the parameter set the values are designed on: the loop's own, or in a
        study the nominal one for the ``basis="nominal"`` numbers (module docstring, Design
        basis); a loop given some designed values takes the rest from this step.
        """
        return {}

    def tune_spec(self, spec: dict[str, Any]) -> dict[str, Any]:
        """The law's default tuning spec (``flexdesign tune`` without ``--spec``), from the
        built-in one in TOML layout (``analysis/tune_default.toml`` with the law's tunable
        parameters as its variables): the place for a law whose start makes a built-in constraint
        unreachable (default: the spec unchanged)."""
        return spec

    def design_report(self, context: DesignContext,
                      config: Mapping[str, Any]) -> Mapping[str, Any]:
        """What a run's ``metrics.json`` carries about the design (``flexdesign run``), as
        JSON-able values: gain matrices, poles, the design model (default: nothing)."""
        return {}

    def operating_state(self, context: PointContext,
                        config: Mapping[str, Any]) -> Mapping[str, float]:
        """The law's states at an operating point by name (missing: 0).

        The default accepts only ``estimates="true"`` (there is nothing to choose).
        """
        if not (isinstance(context.estimates, str) and context.estimates == "true"):
            raise LawError(f"estimates: law {self.name!r} has no frozen estimates to choose")
        return {}

    # -- derived views -------------------------------------------------------------------------
    @property
    def identity(self) -> tuple:
        """What distinguishes this law's expressions from another's (part of the loop's key)."""
        return (type(self).__module__, type(self).__qualname__, self.name)

    def same_table(self, other: Law) -> bool:
        """True when both laws read the same ``[controller]`` keys (one config serves both)."""
        return [p.key for p in self.parameters] == [p.key for p in other.parameters]


def _fail(law: Any, what: str, source: str = "") -> LawError:
    name = getattr(law, "name", "") or type(law).__name__
    where = f"{source}: " if source else ""
    return LawError(f"{where}law {name!r}: {what}")


def _check_name(law: Any, kind: str, name: Any, source: str) -> None:
    if not isinstance(name, str) or not _NAME.match(name):
        raise _fail(law, f"{kind} name {name!r} is not a valid identifier (a letter, then "
                         "letters, digits and _)", source)
    if name in RESERVED:
        raise _fail(law, f"{kind} name {name!r} clashes with a name of the law interface "
                         "(an input, the period) or of the FMUs", source)


def _check_parameters(law: Any, source: str) -> dict[str, Any]:
    params = getattr(law, "parameters", None)
    if not isinstance(params, tuple | list) or not all(isinstance(p, Parameter) for p in params):
        raise _fail(law, "parameters must be a tuple of flexdesign.controllers.Parameter", source)
    seen: set[str] = set()
    config: dict[str, Any] = {}
    for p in params:
        if not isinstance(p.key, str) or not all(_NAME.match(s) for s in p.key.split(".")):
            raise _fail(law, f"parameter key {p.key!r} is not a valid key (identifiers joined by "
                             "'.')", source)
        _check_name(law, "parameter", p.symbol, source)
        if p.symbol in seen:
            raise _fail(law, f"parameter {p.key!r} is declared twice", source)
        seen.add(p.symbol)
        if p.rule not in _RULES:
            raise _fail(law, f"parameter {p.key!r}: rule {p.rule!r} is not one of "
                             f"{', '.join(_RULES)}", source)
        if not isinstance(p.unit, str) or (not p.unit and not p.structural):
            raise _fail(law, f"parameter {p.key!r} has no unit (give one; '1' for a "
                             "dimensionless number)", source)
        if not isinstance(p.description, str) or not p.description.strip():
            raise _fail(law, f"parameter {p.key!r} has no description", source)
        if p.rule == "choice" and not p.choices:
            raise _fail(law, f"parameter {p.key!r}: a choice needs its choices", source)
        if p.designed and p.structural:
            raise _fail(law, f"parameter {p.key!r}: a designed parameter must be a number",
                        source)
        _check_basis(law, p, source)
        if p.designed:
            config[p.key] = 0.0
            continue
        if isinstance(p.default, float) and not math.isfinite(p.default) \
                and not (p.rule == "positive_or_inf" and p.default == math.inf):
            raise _fail(law, f"parameter {p.key!r}: default {p.default!r} is not finite", source)
        try:
            config[p.key] = check_value("controller", p.key, p.info, p.default)
        except ParameterError as exc:
            raise _fail(law, f"default of {exc}", source) from None
        if p.tune is not None and p.rule == "choice":
            ok = (isinstance(p.tune, tuple) and len(p.tune) >= 2
                  and len(set(p.tune)) == len(p.tune) and all(v in p.choices for v in p.tune))
            if not ok:
                raise _fail(law, f"parameter {p.key!r}: tune of a choice must be two or more "
                                 f"distinct values of its choices, got {p.tune!r}", source)
            if p.default not in p.tune:
                raise _fail(law, f"parameter {p.key!r}: default {p.default!r} is not among its "
                                 f"tune values {p.tune!r}", source)
        elif p.tune is not None:
            ok = (isinstance(p.tune, tuple) and len(p.tune) == 2
                  and all(isinstance(v, int | float) and not isinstance(v, bool)
                          and math.isfinite(v) for v in p.tune) and p.tune[0] < p.tune[1])
            if not ok:
                raise _fail(law, f"parameter {p.key!r}: tune must be (low, high) with finite "
                                 f"low < high, got {p.tune!r}", source)
            if p.structural:
                raise _fail(law, f"parameter {p.key!r}: only numbers and choices can be "
                                 f"tuned (not a {p.rule})", source)
            lo, hi = p.tune
            if not lo <= config[p.key] <= hi:
                raise _fail(law, f"parameter {p.key!r}: default {config[p.key]:g} lies outside "
                                 f"its tune range [{lo:g}, {hi:g}]", source)
    return config


#: What a designed number is designed on in a study (:attr:`Parameter.basis`).
BASES = ("nominal", "plant")


def _check_basis(law: Any, p: Parameter, source: str) -> None:
    if p.basis not in BASES:
        raise _fail(law, f"parameter {p.key!r}: basis {p.basis!r} is not one of "
                         f"{', '.join(BASES)}", source)
    if p.basis != "nominal" and not p.designed:
        raise _fail(law, f"parameter {p.key!r}: a basis is for designed parameters only "
                         "(designed=True)", source)


def check_law(law: Any, *, source: str = "") -> None:
    """Check a law's tables and equations; raise :class:`LawError` naming what is wrong.

    The equations are built once with symbols (and the defaults of the structural choices):
    the voltage must be a scalar, the update must have one entry per state, every declared
    signal must be returned as a scalar, and the expressions may depend only on the law's
    state, inputs and parameters.
    """
    if not isinstance(law, Law):
        raise _fail(law, "is not a flexdesign.controllers.Law (derive the class from it)", source)
    if not isinstance(law.name, str) or not _NAME.match(law.name or ""):
        raise _fail(law, f"name {law.name!r} is not a valid identifier", source)
    if law.time not in ("continuous", "discrete"):
        raise _fail(law, f"time must be 'continuous' or 'discrete', got {law.time!r}", source)
    config = _check_parameters(law, source)
    keys = {p.key for p in law.parameters}
    try:
        states = law.state_table(config)
    except Exception as exc:  # noqa: BLE001 - a user's code: report what it raised
        raise _fail(law, f"state_table raised {type(exc).__name__}: {exc}", source) from None
    if not isinstance(states, tuple | list) or not all(isinstance(s, State) for s in states):
        raise _fail(law, "states must be a tuple of flexdesign.controllers.State", source)
    names: set[str] = {p.symbol for p in law.parameters}
    for s in states:
        _check_name(law, "state", s.name, source)
        if not isinstance(s.unit, str) or not s.unit:
            raise _fail(law, f"state {s.name!r} has no unit ('1' for a dimensionless one)",
                        source)
        if isinstance(s.initial, str):
            if s.initial not in keys:
                raise _fail(law, f"state {s.name!r}: initial value {s.initial!r} is not a "
                                 "parameter key", source)
        elif isinstance(s.initial, bool) or not isinstance(s.initial, int | float) \
                or not math.isfinite(s.initial):
            raise _fail(law, f"state {s.name!r}: initial value {s.initial!r} is not a finite "
                             "number", source)
        if s.name in names:
            raise _fail(law, f"state {s.name!r} clashes with another name of the law", source)
        names.add(s.name)
    if not isinstance(law.signals, tuple | list) or not all(isinstance(s, Signal)
                                                            for s in law.signals):
        raise _fail(law, "signals must be a tuple of flexdesign.controllers.Signal", source)
    for s in law.signals:
        _check_name(law, "signal", s.name, source)
        if s.name in names:
            raise _fail(law, f"signal {s.name!r} clashes with another name of the law", source)
        names.add(s.name)
    for label, state in dict(law.frozen).items():
        if state not in {s.name for s in states}:
            raise _fail(law, f"frozen {label!r}: {state!r} is not a state", source)
    _check_estimates(law, source)
    _check_table(law, config, names, source)
    first, unused = _trace(law, config, len(states), source)
    again, _ = _trace(law, config, len(states), source, again=True)
    if first.serialize() != again.serialize():
        raise _fail(law, "its equations traced twice with fresh symbols give two different "
                         "expressions: the law keeps Python state between traces (a counter, a "
                         "cache, a gain changed in equations); the compiled loop, the check and "
                         "the FMUs each trace it, so they would run different laws. Compute every "
                         "expression from x, y and p alone", source)
    if unused and source:  # a user's law (the built-in baselines share a table on purpose)
        warnings.warn(f"{source}: law {law.name!r}: parameter(s) {', '.join(unused)} not used by "
                      "its equations: they change nothing in the loop (tune does not search "
                      "them; they stay parameters of the FMUs)", UnusedParameterWarning,
                      stacklevel=2)


class UnusedParameterWarning(UserWarning):
    """A law declares numbers of the loop that its equations do not use."""


def unused_parameters(law: Law, config: Mapping[str, Any]) -> tuple[str, ...]:
    """The keys of the law's numbers of the loop (:attr:`Parameter.in_loop`, designed ones too)
    that none of its expressions -- voltage, state update, signals, anti-windup -- depends on,
    for a configuration (a structural choice may switch a term off)."""
    return _trace(law, config, len(law.state_table(config)), "")[1]


def _trace(law: Law, config: Mapping[str, Any], n_states: int, source: str, *,
           again: bool = False) -> ca.Function:
    """The law's equations (and its anti-windup) built once with fresh symbols and checked, as a
    Function of the state, the inputs, the parameters and the applied voltage (for comparing two
    traces), and the keys of the numbers of the loop the expressions do not depend on.
    ``again``: the second trace, whose message names symbols of an earlier one."""
    x = ca.SX.sym("x", n_states)
    y = Inputs(*(ca.SX.sym(n) for n, _, _ in INPUTS))
    p = parameter_symbols(law, config)
    applied = ca.SX.sym("u_limited")
    try:
        out = law.equations(x, y, p)
    except Exception as exc:  # noqa: BLE001 - a user's code: report what it raised
        raise _fail(law, f"equations raised {type(exc).__name__}: {exc}", source) from None
    check_outputs(law, out, x, y, p, source=source)
    results = [column(out.u), column(out.next),
               *(ca.SX(out.signals[s.name]) for s in law.signals)]
    if type(law).limited is not Law.limited:
        try:
            lim = law.limited(x, y, p, out, applied)
        except Exception as exc:  # noqa: BLE001 - a user's code: report what it raised
            raise _fail(law, f"limited raised {type(exc).__name__}: {exc}", source) from None
        if not isinstance(lim, Outputs):
            raise _fail(law, "limited must return flexdesign.controllers.Outputs", source)
        try:
            nxt = column(lim.next)
        except Exception:  # noqa: BLE001 - not convertible to an expression
            raise _fail(law, "limited: next must be a CasADi SX expression", source) from None
        if nxt.numel() != x.numel():
            raise _fail(law, f"limited: next has {nxt.numel()} entries for {x.numel()} states",
                        source)
        check_outputs(law, Outputs(u=out.u, next=nxt, signals=out.signals), x, y, p,
                      source=source, known=(applied,))
        results.append(nxt)
    numbers = {id(v): (k, v) for k, v in reversed(p.items()) if isinstance(v, ca.SX)}
    numbers = dict(reversed(numbers.items()))  # each symbol once, by its first key
    symbols = [x, *(getattr(y, n) for n, _, _ in INPUTS), *(v for _, v in numbers.values()),
               applied]
    trace = ca.Function("trace", symbols, results, {"allow_free": True})
    if trace.has_free():
        names = sorted({v.name() for v in trace.free_sx()})
        raise _fail(law, f"its equations use CasADi symbols {names} that are not those of this "
                         "trace" + (" (symbols kept from an earlier trace, e.g. in self or at "
                                    "module level)" if again else "")
                    + ": build every expression from the x, y and p that equations receives",
                    source)
    every = ca.vertcat(*(ca.vec(r) for r in results))
    return trace, tuple(k for k, v in numbers.values() if not ca.depends_on(every, v))


def _check_estimates(law: Law, source: str) -> None:
    """Each reported estimate is a (name, unit) pair with a signal ``<name>_hat`` of that unit."""
    units = {s.name: s.unit for s in law.signals}
    entries = law.reported_estimates
    if not isinstance(entries, tuple | list):
        raise _fail(law, "reported_estimates must be a tuple of (name, unit) pairs", source)
    for entry in entries:
        ok = isinstance(entry, tuple | list) and len(entry) == 2 and all(
            isinstance(v, str) for v in entry)
        if not ok:
            raise _fail(law, f"reported_estimates: {entry!r} is not a (name, unit) pair", source)
        name, unit = entry
        if units.get(f"{name}_hat") != unit:
            raise _fail(law, f"reported_estimates: {name!r} needs the signal {name}_hat with the "
                             f"unit {unit!r}", source)


def _check_table(law: Law, config: Mapping[str, Any], names: set[str], source: str) -> None:
    """The parameter table of a configuration: the declared parameters, then designed ones."""
    try:
        table = law.parameter_table(config)
    except Exception as exc:  # noqa: BLE001 - a user's code: report what it raised
        raise _fail(law, f"parameter_table raised {type(exc).__name__}: {exc}", source) from None
    if not isinstance(table, tuple | list) or not all(isinstance(p, Parameter) for p in table):
        raise _fail(law, "parameter_table must return a tuple of flexdesign.controllers.Parameter",
                    source)
    declared = tuple(law.parameters)
    if tuple(table[:len(declared)]) != declared:
        raise _fail(law, "parameter_table must start with the declared parameters, unchanged",
                    source)
    seen = set(names)
    for p in table[len(declared):]:
        if not p.designed:
            raise _fail(law, f"parameter_table: {p.key!r} is not declared; only designed "
                             "parameters may be added", source)
        _check_name(law, "parameter", p.symbol, source)
        if p.symbol in seen:
            raise _fail(law, f"parameter {p.key!r} clashes with another name of the law", source)
        seen.add(p.symbol)
        if p.structural or not isinstance(p.unit, str) or not p.unit:
            raise _fail(law, f"parameter {p.key!r}: a designed parameter must be a number with "
                             "a unit", source)
        _check_basis(law, p, source)


def parameter_symbols(law: Law, config: Mapping[str, Any], *,
                      period: float = 1e-3) -> dict[str, Any]:
    """The ``p`` mapping :meth:`Law.equations` receives when built with fresh symbols: SX
    symbols for the loop's numbers (by key and by symbol name), Python values for the rest, and
    the sampling period."""
    p: dict[str, Any] = {"period": float(period)}
    for par in law.parameter_table(config):
        value = ca.SX.sym(par.symbol) if par.in_loop else config.get(par.key, 0.0)
        p[par.key] = p[par.symbol] = value
    return p


def column(value: Any) -> ca.SX:
    """An SX column from an expression, a number or a sequence of them (``[]``: no entries)."""
    if isinstance(value, list | tuple):
        return ca.vertcat(*(ca.SX(v) for v in value)) if value else ca.SX(0, 1)
    return ca.vec(ca.SX(value))


def check_outputs(law: Law, out: Any, x: ca.SX, y: Inputs, p: Mapping[str, Any], *,
                  source: str = "", known: Sequence[ca.SX] = ()) -> None:
    """Dimensions and dependencies of what :meth:`Law.equations` returned (``known``: further
    symbols the expressions may depend on, e.g. the applied voltage of :meth:`Law.limited`)."""
    if not isinstance(out, Outputs):
        raise _fail(law, "equations must return flexdesign.controllers.Outputs(u=..., next=..., "
                         "signals=...)", source)
    try:
        u, nxt = column(out.u), column(out.next)
    except Exception:  # noqa: BLE001 - not convertible to an expression
        raise _fail(law, "u and next must be CasADi SX expressions (or numbers)", source) from None
    if u.numel() != 1:
        raise _fail(law, f"u must be a scalar, got {u.size1()}x{u.size2()}", source)
    if nxt.numel() != x.numel():
        raise _fail(law, f"next has {nxt.numel()} entries for {x.numel()} states", source)
    declared = [s.name for s in law.signals]
    got = dict(out.signals)
    if sorted(got) != sorted(declared):
        missing, extra = sorted(set(declared) - set(got)), sorted(set(got) - set(declared))
        raise _fail(law, "signals returned do not match the table"
                    + (f" (missing {missing})" if missing else "")
                    + (f" (undeclared {extra})" if extra else ""), source)
    for name, value in got.items():
        if ca.SX(value).numel() != 1:
            raise _fail(law, f"signal {name!r} must be a scalar", source)
    allowed = [x, *(getattr(y, n) for n, _, _ in INPUTS), *known]
    allowed += [v for v in p.values() if isinstance(v, ca.SX)]
    free = ca.symvar(ca.vertcat(u, nxt, *(ca.SX(v) for v in got.values())))
    known = set()
    for a in allowed:
        known |= {s.name() for s in ca.symvar(a)}
    stray = sorted({s.name() for s in free} - known)
    if stray:
        raise _fail(law, f"the equations depend on symbols that are not the law's state, "
                         f"inputs or parameters: {stray}", source)
