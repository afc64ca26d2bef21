"""One sample of the digital loop: the order of its blocks, written once.

At each sample t_k of the 1 kHz loop:

1. the sensors read the true plant signals (``measure``: a function of the plant state);
2. the sensor block turns them into what the controller sees (encoder quantisation, strain
   noise, velocity estimates) and advances its own state;
3. the law computes its voltage and the rate of its state, which becomes the next state by
   :func:`law_update` (forward Euler over the period for a continuous-time law, the update as it
   stands for a discrete-time one);
4. the :func:`delay_line` of the computation delay passes on the voltage computed ``delay``
   samples ago;
5. the plant is advanced over the period with the applied voltage held (zero-order hold).

:func:`controller_sample` composes steps 2-4 and :func:`loop_sample` steps 1-5.  Both are
generic in the values they pass between the blocks: they only call the blocks, add, scale, slice
rows and concatenate (``cat``).  :func:`flexdesign.closedloop.sampled_loop` calls them on CasADi
symbols with the nonlinear blocks (its ``update`` piece and its ``step``), and
:func:`flexdesign.analysis.linearize.discretise` on the rows of the linear model's matrices with
the linearised blocks (the plant's zero-order hold, the sensors' and the law's Jacobians), so the
order of the blocks, the update rule of the law and the delay line exist in one place: a change
in how the loop is sampled is made here and reaches the simulation, the FMUs' pieces and the
linear check alike.

The values are column vectors (CasADi) or matrices whose rows are signals (numpy): ``v[i:j]``
takes rows ``i`` to ``j``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["ControllerSample", "law_update", "delay_line", "controller_sample", "loop_sample"]


def law_update(state: Any, rate: Any, *, period: float, discrete: bool) -> Any:
    """The law's state at the next sample.

    Parameters
    ----------
    state : value
        The law's state at t_k.
    rate : value
        What the law's equations give for it (:attr:`flexdesign.controllers.Outputs.next`): its
        derivative for a continuous-time law, its next value for a discrete-time one.
    period : float
        Sampling period h, s.
    discrete : bool
        The law is discrete-time.

    Returns
    -------
    value
        ``rate`` for a discrete-time law, else the forward-Euler step ``state + h rate``.
    """
    return rate if discrete else state + period * rate


def delay_line(computed: Any, line: Any, *, delay: int,
               cat: Callable[[Sequence[Any]], Any]) -> tuple[Any, Any]:
    """The computation delay as a shift register of ``delay`` samples.

    Parameters
    ----------
    computed : value
        The voltage the law computed at t_k (one row).
    line : value
        The register: row j holds the voltage computed j + 1 samples ago (``delay`` rows).
    delay : int
        Computation delay, samples (>= 0).
    cat : callable
        Concatenation of rows (``casadi.vertcat`` as ``lambda v: ca.vertcat(*v)``,
        ``numpy.vstack``).

    Returns
    -------
    applied, line_next : value
        The voltage applied over the coming period (computed ``delay`` samples ago: ``computed``
        itself without delay) and the register at t_k+1 (``line`` unchanged without delay).
    """
    if not delay:
        return computed, line
    # a one-row register holds the computed voltage alone (no empty slice: a CasADi 1-by-1
    # sliced [:0] is 1-by-0, which vertcat would not drop)
    return line[delay - 1:delay], cat([computed, line[:delay - 1]]) if delay > 1 else computed


@dataclass(frozen=True)
class ControllerSample:
    """What :func:`controller_sample` returns: the controller's side of one sample.

    Attributes
    ----------
    law_next, sensors_next, line_next : value
        The law's, the sensor block's and the delay line's states at t_k+1.
    applied : value
        The voltage held over the coming period.
    law_outputs : object
        What the law block returned besides its voltage and rate (its signals; None if nothing).
    """

    law_next: Any
    sensors_next: Any
    line_next: Any
    applied: Any
    law_outputs: Any


def controller_sample(y: Any, law_state: Any, sensor_state: Any, line: Any, *,
                      sensors: Callable[[Any, Any], tuple[Any, Any]],
                      law: Callable[[Any, Any], tuple[Any, Any, Any]], period: float,
                      discrete: bool, delay: int,
                      cat: Callable[[Sequence[Any]], Any]) -> ControllerSample:
    """The digital controller at one sample: sensors, law, its update, delay line (steps 2-4).

    Parameters
    ----------
    y : value
        True signals at t_k (:data:`flexdesign.closedloop.MEASURED`).
    law_state, sensor_state, line : value
        The law's, the sensor block's and the delay line's states at t_k.
    sensors : callable
        ``sensors(y, sensor_state) -> (measured, sensor_state_next)``; ``measured`` is passed to
        ``law`` as it is (a vector, or a mapping of named signals).
    law : callable
        ``law(measured, law_state) -> (voltage, rate, outputs)``: the law's equations
        (:func:`law_update` turns ``rate`` into the next state).
    period : float
        Sampling period h, s.
    discrete : bool
        The law is discrete-time.
    delay : int
        Computation delay, samples.
    cat : callable
        Concatenation of rows (:func:`delay_line`).
    """
    measured, sensors_next = sensors(y, sensor_state)
    voltage, rate, outputs = law(measured, law_state)
    law_next = law_update(law_state, rate, period=period, discrete=discrete)
    applied, line_next = delay_line(voltage, line, delay=delay, cat=cat)
    return ControllerSample(law_next=law_next, sensors_next=sensors_next, line_next=line_next,
                            applied=applied, law_outputs=outputs)


def loop_sample(plant_state: Any, controller_state: Any, *, measure: Callable[[Any], Any],
                controller: Callable[[Any, Any], tuple[Any, Any, Any]],
                hold: Callable[[Any, Any], Any],
                plant_input: Any = None) -> tuple[Any, Any, Any, Any]:
    """One sample of the loop: measure, controller, plant over the period (steps 1-5).

    Parameters
    ----------
    plant_state, controller_state : value
        The plant's state and the controller's (law, sensors, delay line: opaque here) at t_k.
    measure : callable
        ``measure(plant_state) -> y``: the true signals the sensors read.
    controller : callable
        ``controller(y, controller_state) -> (controller_state_next, applied, outputs)``
        (:func:`controller_sample` behind it).
    hold : callable
        ``hold(plant_state, voltage) -> plant_state_next``: the plant over one period with the
        voltage held.
    plant_input : value, optional
        The voltage the plant receives instead of ``applied``: the loop broken at the plant input
        (the linear check's L); default the loop closed.

    Returns
    -------
    plant_next, controller_next, applied, outputs : value
        The states at t_k+1, the voltage the controller applies and its outputs at t_k.
    """
    controller_next, applied, outputs = controller(measure(plant_state), controller_state)
    plant_next = hold(plant_state, applied if plant_input is None else plant_input)
    return plant_next, controller_next, applied, outputs
