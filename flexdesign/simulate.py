"""Simulation of the closed loop: sampled-data (digital controller) or continuous time.

- ``mode="sampled"``: the controller runs every sampling period (1 kHz) with zero-order hold, sees
  quantised/noisy/differenced measurements (or exact ones with ``ideal=True``); the plant is
  integrated between samples by RK4 sub-steps.  One sample is a CasADi Function
  (:func:`flexdesign.closedloop.sampled_loop`); ``mapaccum`` turns it into a loop over a chunk of
  samples that is compiled to native code, so no Python runs per sample.  Chunks give progress
  reports and early divergence detection.  What the loop receives at each sample is one column
  of the chunk's input rows: t_k, and where the loop has them its per-sample inputs (a file's
  reference, the voltage signal of an open-loop run: :attr:`SampledLoop.inputs`), sampled in
  numpy once per run.
- ``mode="continuous"``: the continuous-time closed loop (controller evaluated continuously, ideal
  sensors) integrated by CVODES with tight tolerances; the reference for the FMU cross-check.

Integrator settings live here, never in the models.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .cache import LruCache
from .closedloop import SampledLoop, closed_loop_system, sampled_loop
from .compile import compile_function
from .controllers import law_for
from .defaults import DURATION_S
from .errors import ParameterError, SimulationDiverged
from .inputsignals import VoltageSignal
from .params import ParameterSet
from .schema import DURATION, FieldInfo, check
from .system import SymbolicSystem, override_vector

__all__ = ["SimulationResult", "CompiledLoop", "check_bounds", "compiled_loop", "simulate",
           "simulate_system", "BOUNDS"]

#: Sane bounds; a signal beyond its bound (or NaN/inf) stops the run with SimulationDiverged
#: (``s`` is the paper's law's sliding surface; a loop without it skips that bound).
BOUNDS: dict[str, float] = {"theta": 1e3, "theta_dot": 1e4, "u": 1e6, "w0pp": 1e3, "s": 1e5}

_CHUNK = 1000
_MODE = FieldInfo("", "the digital controller or the continuous one", "choice",
                  choices=("sampled", "continuous"))
_COMPILED: LruCache[ca.Function] = LruCache(
    "simulate.chunk_functions", maxsize=16,
    holds="the compiled loop over a chunk of samples by (structure_key, chunk)")


@dataclass(frozen=True)
class SimulationResult:
    """Time series of one simulation run.

    Attributes
    ----------
    t : ndarray
        Sample times, s.
    signals : dict of ndarray
        The loop's signals (:func:`flexdesign.closedloop.loop_signals`) at each time (NaN for
        estimates a controller variant does not have).
    controller, mode : str
        The law's name and the simulation mode.
    wall_time_s : float
        Wall time of the integration itself, s (compilation excluded).
    compile_time_s : float
        Time spent building/compiling the model, s.
    units : dict of str
        Unit of each signal.
    estimates : tuple of (str, str)
        The plant parameters the law estimates on line, (name, unit)
        (:attr:`flexdesign.controllers.Law.reported_estimates`): signal ``<name>_hat`` is each
        estimate.
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]
    controller: str
    mode: str
    wall_time_s: float
    compile_time_s: float
    units: dict[str, str] = field(default_factory=dict)
    estimates: tuple[tuple[str, str], ...] = ()

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def _repr_html_(self) -> str:
        """What ran, then a row per signal: its unit, range and final value."""
        from .htmlview import Verdict, repr_html, section, table

        head = Verdict(None, f"{self.controller}, {self.mode}: {len(self.t)} samples, "
                       f"t = {self.t[0]:g} .. {self.t[-1]:g} s, integrated in {self.wall_time_s:.3g} s")
        rows = [{"signal": k, "unit": self.units.get(k, ""), "min": float(np.nanmin(v)),
                 "max": float(np.nanmax(v)), "final": float(v[-1])}
                for k, v in self.signals.items() if np.isfinite(v).any()]
        return repr_html("SimulationResult", [section("", id="run", verdicts=[head],
                                                      tables=[table(rows)])])


def check_bounds(t: np.ndarray, values: Mapping[str, np.ndarray]) -> None:
    """Raise SimulationDiverged at the first non-finite or out-of-bound sample."""
    first: tuple[int, str] | None = None
    for name, bound in BOUNDS.items():
        if name not in values:
            continue
        v = values[name]
        bad = ~np.isfinite(v) | (np.abs(v) > bound)
        if bad.any():
            i = int(np.argmax(bad))
            if first is None or i < first[0]:
                first = (i, name)
    if first is not None:
        i, name = first
        v = values[name][i]
        rule = "is not finite" if not np.isfinite(v) else f"|{name}| > {BOUNDS[name]:g}"
        raise SimulationDiverged(f"simulation diverged at t = {t[i]:.4f} s: {name} = {v:.4g} "
                                 f"({rule})", time=float(t[i]), signal=name)


def _chunk_function(loop: SampledLoop, chunk: int) -> ca.Function:
    """Compiled loop over ``chunk`` samples: ``(Xp, t_k) -> (Xp_last, signals)``.

    The parameter vector rides along in the accumulated state (Xp = [X; p]) instead of being a
    mapped input: broadcasting p to every sample would cost more than the model itself.  Only the
    last state is returned.  ``t_k`` holds a column per sample: t_k, then the loop's per-sample
    inputs (:attr:`SampledLoop.inputs`; none: a row of times).
    """
    def build() -> ca.Function:
        x = ca.SX.sym("X", loop.step.size1_in(0))
        p = ca.SX.sym("p", loop.step.size1_in(2))
        m = len(loop.inputs)
        t_k = ca.SX.sym("t_k", 1 + m)
        x_next, sig = loop.step(x, t_k[0], p, t_k[1:]) if m else loop.step(x, t_k, p)
        carry = ca.Function("carry", [ca.vertcat(x, p), t_k], [ca.vertcat(x_next, p), sig])
        acc = carry.mapaccum(f"acc{chunk}", chunk)
        xp0 = ca.MX.sym("Xp", acc.size1_in(0))
        t_row = ca.MX.sym("t_k", 1 + m, chunk)
        xs, sigs = acc(xp0, t_row)
        wrapped = ca.Function(f"chunk{chunk}", [xp0, t_row], [xs[:, -1], sigs])
        return compile_function(wrapped, what=f"the simulation loop of {loop.law.name}, "
                                              f"N = {len(loop.plant.shapes.lam)}")
    return _COMPILED.get((loop.key, chunk), build)


class CompiledLoop:
    """A sampled loop compiled to native code, run for any parameter vector of its structure.

    No Python runs per sample: chunks of ``chunk`` samples are evaluated zero-copy on numpy
    buffers (``casadi.Function.buffer``); between chunks the signals are checked against
    :data:`BOUNDS`.  Building one costs a compilation once per structure (cached on disk, see
    :mod:`flexdesign.compile`); :meth:`run` then costs only the loop itself, which is what studies
    that run the model thousands of times need.

    Parameters
    ----------
    loop : SampledLoop
        The loop (:func:`flexdesign.closedloop.sampled_loop`).
    chunk : int
        Samples per compiled call.
    """

    def __init__(self, loop: SampledLoop, *, chunk: int = _CHUNK) -> None:
        self.loop = loop
        self.chunk = int(chunk)
        fun = _chunk_function(loop, self.chunk)
        n_x, n_p = len(loop.states), len(loop.parameters)
        self._xp = np.zeros(n_x + n_p)
        # C order (chunk, 1 + m) == CasADi's (1 + m, chunk): one sample's inputs side by side
        self._t = np.zeros((self.chunk, 1 + len(loop.inputs)))
        self._xp_next = np.zeros(n_x + n_p)
        self._sig = np.zeros((self.chunk, len(loop.signals)))  # C order == CasADi's (n_sig, chunk)
        self._buf, self._trigger = fun.buffer()
        self._buf.set_arg(0, memoryview(self._xp))
        self._buf.set_arg(1, memoryview(self._t))
        self._buf.set_res(0, memoryview(self._xp_next))
        self._buf.set_res(1, memoryview(self._sig))
        self._names = [v.name for v in loop.signals]

    def samples(self, duration: float) -> int:
        """Number of samples of a run of ``duration`` seconds (at least one)."""
        n = int(round(duration / self.loop.period))
        if n < 1:
            raise ParameterError(f"duration: must be at least one sampling period "
                                 f"({self.loop.period:g} s), got {duration:g}")
        return n

    def run(self, p: np.ndarray, duration: float, *, x0: np.ndarray | None = None,
            progress: Callable[[float], None] | None = None,
            voltage: VoltageSignal | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Simulate ``duration`` seconds with parameter vector ``p``.

        Parameters
        ----------
        p : ndarray
            Parameter vector (order of ``loop.parameters``), e.g.
            ``loop.parameter_vector(params)``.
        duration : float
            Simulated time, s.
        x0 : ndarray, optional
            State at t = 0 (default: ``loop.init`` applied to the table start values and ``p``).
        progress : callable, optional
            Called with the completed fraction after each chunk.
        voltage : VoltageSignal, optional
            The voltage signal a law with ``voltage_input`` reads (the open loop).

        Returns
        -------
        t : ndarray (n,)
            Sample times.
        signals : ndarray (n, len(loop.signals))
            The loop's signals at each sample.

        Raises
        ------
        SimulationDiverged
            NaN/inf or a signal beyond :data:`BOUNDS`; names the time and the signal.
        ParameterError
            A law that reads a voltage signal without ``voltage``.
        """
        loop = self.loop
        n = self.samples(duration)
        p = np.asarray(p, dtype=float)
        if x0 is None:
            x0 = np.asarray(loop.init(np.array([v.value for v in loop.states]), p)).ravel()
        n_chunks = -(-n // self.chunk)
        t_all = np.arange(n_chunks * self.chunk) * loop.period
        rows = loop.input_rows(t_all, voltage=voltage) if loop.inputs else None
        out = np.empty((n_chunks * self.chunk, len(loop.signals)))
        self._xp[:len(x0)] = x0
        self._xp[len(x0):] = p
        for j in range(n_chunks):
            sl = slice(j * self.chunk, (j + 1) * self.chunk)
            self._t[:, 0] = t_all[sl]
            if rows is not None:
                self._t[:, 1:] = rows[sl]
            self._trigger()
            out[sl] = self._sig
            # the last chunk may run past the duration: what happens there is not this run's (a
            # run must not depend on the chunk of the compiled loop, i.e. on what ran before)
            keep = min(self.chunk, n - j * self.chunk)
            check_bounds(t_all[sl][:keep], dict(zip(self._names, self._sig[:keep].T, strict=True)))
            if keep == self.chunk and not np.all(np.isfinite(self._xp_next)):
                bad = loop.states[int(np.argmax(~np.isfinite(self._xp_next)))].name
                raise SimulationDiverged(f"simulation diverged before t = {t_all[sl][-1]:.4f} s: "
                                         f"state {bad} is not finite",
                                         time=float(t_all[sl][-1]), signal=bad)
            self._xp[:] = self._xp_next
            if progress is not None:
                progress(min(1.0, (j + 1) * self.chunk / n))
        return t_all[:n], out[:n]


_RUNNERS: LruCache[CompiledLoop] = LruCache(
    "simulate.runners", maxsize=16,
    holds="CompiledLoop (compiled chunk function and its numpy buffers) by (structure_key, chunk)")


def compiled_loop(loop: SampledLoop, *, chunk: int = _CHUNK) -> CompiledLoop:
    """The :class:`CompiledLoop` of a loop's structure (one per structure and process, reused)."""
    runner = _RUNNERS.get((loop.key, chunk), lambda: CompiledLoop(loop, chunk=chunk))
    runner.loop = loop  # same structure, this parameter set's tables
    return runner


def simulate(params: ParameterSet, *, controller: str | None = None, duration: float = DURATION_S,
             mode: str = "sampled", ideal: bool | None = None, modes: int | None = None,
             substeps: int | None = None, overrides: Mapping[str, float] | None = None,
             progress: Callable[[float], None] | None = None,
             design: Mapping[str, float] | None = None,
             voltage: VoltageSignal | None = None) -> SimulationResult:
    """Simulate the closed loop with one control law on the configured reference (the paper's
    trajectory, or a file's with ``[trajectory] kind = "file"``), or the open loop driven by a
    voltage signal (law ``open_loop``).

    Parameters
    ----------
    params : ParameterSet
        Parameter set.
    controller : str, optional
        A law with the same keys as the configured one (``"unfiltered"`` for a config of the
        paper's law, say); default the configured law (``params.controller.law``).
    duration : float
        Simulated time, s.
    mode : {"sampled", "continuous"}
        Digital loop at the sampling rate, or continuous-time loop with ideal sensors.
    ideal : bool, optional
        Exact measurements in the sampled loop (default ``params.sensors.ideal``).
    modes : int, optional
        Number of assumed modes (default ``params.link.modes``).
    substeps : int, optional
        RK4 sub-steps per sample (sampled mode; default chosen from the fastest plant rate).
    overrides : mapping, optional
        Values of symbolic parameters by name (e.g. ``{"k_m": 0.5}``), without rebuilding.
    progress : callable, optional
        Called with the completed fraction (0..1) after each chunk.
    design : mapping, optional
        The law's designed values by key, held fixed instead of the design step's on ``params``
        (e.g. the nominal design of a study, :func:`flexdesign.design.nominal_design`, run on a
        drawn plant); the design step computes only those not given.
    voltage : VoltageSignal, optional
        The voltage signal of a law that reads one (``open_loop``:
        :func:`flexdesign.inputsignals.read_voltage`), in both modes.

    Raises
    ------
    SimulationDiverged
        NaN/inf or a signal beyond :data:`BOUNDS`; names the time and the signal.
    """
    check("duration", DURATION, duration)
    if mode == "continuous":
        return _simulate_continuous(params, controller=controller, duration=float(duration),
                                    modes=modes, overrides=overrides, design=design,
                                    voltage=voltage)
    check("mode", _MODE, mode)
    t0 = time.perf_counter()
    loop = sampled_loop(params, controller=controller, modes=modes, ideal=ideal,
                        substeps=substeps, design=design)
    p = override_vector(loop.parameters, overrides)
    n = int(round(duration / loop.period))
    runner = compiled_loop(loop, chunk=min(_CHUNK, max(n, 1)))
    compile_time = time.perf_counter() - t0
    start = time.perf_counter()
    t, out = runner.run(p, duration, progress=progress, voltage=voltage)
    wall = time.perf_counter() - start
    signals = {v.name: out[:, i].copy() for i, v in enumerate(loop.signals)}
    return SimulationResult(t=t.copy(), signals=signals, controller=loop.law.name,
                            mode="sampled", wall_time_s=wall, compile_time_s=compile_time,
                            units={v.name: v.unit for v in loop.signals},
                            estimates=loop.law.reported_estimates)


def simulate_system(system: SymbolicSystem, *, duration: float, dt_out: float,
                    p: np.ndarray | None = None, x0: np.ndarray | None = None,
                    u: np.ndarray | None = None, rtol: float = 1e-9,
                    atol: float = 1e-11) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate a :class:`SymbolicSystem` with CVODES (constant inputs).

    Returns
    -------
    t : ndarray (n,)
        Output times 0, dt_out, ..., duration.
    x : ndarray (n, nx)
        States.
    y : ndarray (n, ny)
        Outputs.
    """
    n = int(round(duration / dt_out))
    grid = np.arange(n + 1) * dt_out
    p = system.p0 if p is None else np.asarray(p, dtype=float)
    x0 = system.x0 if x0 is None else np.asarray(x0, dtype=float)
    u = system.u0 if u is None else np.asarray(u, dtype=float)
    dae = {"x": system.x, "p": ca.vertcat(system.u, system.p), "t": system.t, "ode": system.ode}
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 1_000_000,
            "max_step_size": dt_out}
    integ = ca.integrator("integ", "cvodes", dae, 0.0, grid[1:], opts)
    sol = integ(x0=x0, p=np.concatenate([u, p]))
    xs = np.hstack([x0[:, None], np.asarray(sol["xf"])])
    out = system.function().map(n + 1)
    _, ys = out(grid[None, :], xs, np.tile(u[:, None], (1, n + 1)) if u.size else
                np.zeros((0, n + 1)), p)
    return grid, xs.T, np.asarray(ys).T


def _simulate_continuous(params: ParameterSet, *, controller: str | None, duration: float,
                         modes: int | None, overrides: Mapping[str, float] | None,
                         design: Mapping[str, float] | None = None,
                         voltage: VoltageSignal | None = None) -> SimulationResult:
    t0 = time.perf_counter()
    system = closed_loop_system(params, controller=controller, modes=modes, design=design,
                                voltage=voltage)
    p = override_vector(system.parameters, overrides)
    compile_time = time.perf_counter() - t0
    start = time.perf_counter()
    try:
        t, _, y = simulate_system(system, duration=duration, dt_out=params.sensors.period, p=p)
    except RuntimeError as exc:
        raise SimulationDiverged(f"continuous simulation failed: {exc}", time=float("nan"),
                                 signal="state") from None
    wall = time.perf_counter() - start
    names = [v.name for v in system.outputs]
    signals = {name: y[:, i] for i, name in enumerate(names)}
    check_bounds(t, signals)
    law = law_for(params, controller)
    return SimulationResult(t=t, signals=signals, controller=law.name,
                            mode="continuous", wall_time_s=wall, compile_time_s=compile_time,
                            units={v.name: v.unit for v in system.outputs},
                            estimates=law.reported_estimates)
