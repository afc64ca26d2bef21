"""Batch engine: evaluate many parameter sets on the compiled loop, serially, on local cores or Dask.

The engine knows nothing of what a study does with the rows.  It takes a base parameter set and one
mapping of overrides per run (flat keys as in configs, ``{"plant.F_C": 5.2, "link.modes": 4}``),
and returns a table with one row per run, in run order:

- the overrides (one column per key, named by the key);
- the sampled nonlinear simulation's figures (:func:`simulation_columns`; the metrics of
  :data:`flexdesign.metrics.METRICS`), or ``diverged`` with the time and the signal
  of :class:`~flexdesign.errors.SimulationDiverged` and NaN figures;
- the columns of any *evaluators*: picklable callables ``evaluator(params) -> mapping`` that declare
  their columns (``evaluator.columns``: ``(name, kind, unit)`` with kind float/bool/int/str).  This
  is how a study adds what ``flexdesign`` cannot see, e.g. the linear verdicts of ``analysis``
  (``flexdesign.analysis.robustness.LinearVerdicts``).

Design basis (``BatchOptions.design``).  ``"own"`` (default): each run's law is designed on the
run's own parameter set, so a row is what :func:`flexdesign.simulate.simulate` gives for it.
``"nominal"``: what a study whose overrides draw the plant needs -- each run's
``basis="nominal"`` designed values are designed on its nominal parameter set (the base set with
the run's ``controller.*`` overrides only, :func:`flexdesign.design.run_design`, once per process
and controller keys) and held fixed on the run's plant, in the simulation and for the evaluators,
which are then called as ``evaluator(params, design=...)`` (the designed values by key; None for a
law without such values).  The table then has a ``design`` column: ``"nominal"`` for a run with
designed values held fixed, ``"own"`` for one whose law has none (everything else of the row is
as with ``"own"``).

How it runs: runs are split into chunks of consecutive run indices (``BatchOptions.chunk_size``,
by default :func:`flexdesign.study.chunk_size` of the runs and the backend's workers); a chunk is
one task for a backend (:mod:`flexdesign.backends`: :class:`SerialBackend`,
:class:`ProcessBackend`, :class:`DaskBackend`).  :func:`run_staged` runs two stages of runs where
the first runs' rows decide the second's, each second-stage run started as soon as the first run
it belongs to is done.  In a worker, each run's structure
(:func:`flexdesign.closedloop.structure_key`: N, estimator, delay, ...) selects a loop that is
built and compiled once per process and cached; a run then costs its parameter vector and one call of
:meth:`flexdesign.simulate.CompiledLoop.run`, no rebuild and no Python per sample.  RK4 sub-steps:
``BatchOptions.substeps`` pins them for every run; by default each run uses
:func:`flexdesign.closedloop.default_substeps` of its own values (part of its structure key), so a
row is exactly what :func:`flexdesign.simulate.simulate` gives for that parameter set, whatever
else is in the batch.  A row depends only on the base set, its overrides and the options, so the
table is the same whatever the backend and the chunking.

With ``out_dir``, each finished chunk is written as ``out_dir/chunks/part-NNNNNNN.parquet``
(atomically) next to a ``manifest.json`` fingerprinting the batch; ``resume=True`` reuses the parts
of an interrupted run of the same batch (with its chunk size, whatever the backend now) and
computes only the missing chunks.  Per-run timings
(parameter set, simulation, metrics, evaluators) are kept apart from the table
(:attr:`BatchResult.timings`) so that they never make two tables differ.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .backends import DaskBackend, ProcessBackend, SerialBackend, make_backend
from .cache import LruCache, memoize
from .closedloop import (
    law_state_variables,
    loop_signals,
    parameter_values,
    sampled_loop,
    structure_key,
)
from .controllers import law_for
from .defaults import DURATION_S
from .design import DESIGN, run_design
from .errors import CalibrationError, ParameterError, SimulationDiverged
from .files import write_atomic, write_json
from .metrics import table_metrics, table_values
from .params import ParameterSet, key_info
from .schema import DURATION, FieldInfo, check
from .simulate import SimulationResult, compiled_loop
from .study import Progress, chunk_size, fingerprint, read_state
from .uncertainty import nest_overrides

__all__ = [
    "TIMING_COLUMNS",
    "Evaluator",
    "BatchOptions",
    "BatchResult",
    "SerialBackend",
    "ProcessBackend",
    "DaskBackend",
    "make_backend",
    "run_batch",
    "StagedResult",
    "run_staged",
    "run_metrics",
    "simulation_columns",
    "tables_identical",
]

#: The columns of a run's simulation before its metrics: (name, kind, unit, description).
_RUN_STATE_COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("substeps", "int", "1", "RK4 sub-steps per sample used for the run"),
    ("diverged", "bool", "", "the simulation diverged (NaN/inf or beyond simulate.BOUNDS)"),
    ("diverged_time_s", "float", "s", "time of the first bad sample (NaN: did not diverge)"),
    ("diverged_signal", "str", "", "signal found bad first ('' : did not diverge)"),
)


def simulation_columns() -> tuple[tuple[str, str, str, str], ...]:
    """Columns of the simulation part of a row: (name, kind, unit, description).

    How the run went (sub-steps, divergence), then the metrics of the batch table
    (:func:`flexdesign.metrics.table_metrics`: the figures of :data:`flexdesign.metrics.METRICS`
    and the final estimates the built-in laws report), read from the registry at each call.
    """
    return _RUN_STATE_COLUMNS + tuple((m.name, "float", m.unit, m.description)
                                      for m in table_metrics())


#: Per-run timings, s (kept out of the table: :attr:`BatchResult.timings`).
TIMING_COLUMNS = ("time_params_s", "time_simulation_s", "time_metrics_s", "time_evaluators_s")
_ERROR = ("error", "str", "", "why the run could not be evaluated ('' : it could)")
_DESIGN = ("design", "str", "", "BatchOptions.design 'nominal': 'nominal' when the run's designed "
           "values were designed on its nominal parameter set and held fixed, 'own' when its law "
           "has none")
_RUN = ("run", "int", "1", "run index")


class Evaluator(Protocol):
    """A per-run evaluation a study adds to the simulation (must be picklable).

    ``columns`` declares ``(name, kind, unit)`` for each value it returns (kind: float, bool, int,
    str); a value it leaves out is missing (NaN/null) in the table.  With
    ``BatchOptions(design="nominal")`` it is called as ``evaluator(params, design=...)`` (module
    docstring) and must take that keyword.
    """

    columns: tuple[tuple[str, str, str], ...]

    def __call__(self, params: ParameterSet) -> Mapping[str, Any]: ...


@dataclass(frozen=True)
class BatchOptions:
    """What each run does.

    Attributes
    ----------
    duration : float
        Simulated time per run, s.
    controller : str, optional
        A law with the configured keys (default: each run's configured law).
    substeps : int, optional
        RK4 sub-steps for every run (default: each run's own :func:`~flexdesign.closedloop.default_substeps`).
    chunk_size : int, optional
        Runs per task (a part file each when writing to a folder); default
        :func:`flexdesign.study.chunk_size` of the number of runs and the backend's workers.
        It changes how the work is split, never a row.
    simulate : bool
        Run the nonlinear simulation (False: evaluators only).
    design : str
        What each run's law is designed on: ``"own"`` (its own parameter set) or ``"nominal"``
        (its nominal parameter set, held fixed on its plant; module docstring).
    """

    duration: float = field(default=DURATION_S, metadata={"info": DURATION})
    controller: str | None = None
    substeps: int | None = field(default=None, metadata={"info": FieldInfo(
        "1", "RK4 sub-steps per sample", "count")})
    chunk_size: int | None = field(default=None, metadata={"info": FieldInfo(
        "1", "runs per task", "count")})
    simulate: bool = field(default=True, metadata={"info": FieldInfo(
        "", "run the nonlinear simulation", "bool")})
    design: str = field(default="own", metadata={"info": DESIGN})

    def __post_init__(self) -> None:  # each field by its rule (None: the default applies)
        for f in fields(self):
            value = getattr(self, f.name)
            if "info" in f.metadata and value is not None:
                check(f.name, f.metadata["info"], value)  # the value is kept as given


@dataclass(frozen=True)
class BatchResult:
    """Output of :func:`run_batch`.

    Attributes
    ----------
    table : pyarrow.Table
        One row per run, in run order; units in each field's metadata (``b"unit"``).
    timings : pyarrow.Table
        ``run`` and :data:`TIMING_COLUMNS` per run (wall time in the worker).
    chunks_computed, chunks_reused : int
        Chunks evaluated by this call, and taken from the parts of an earlier run (resume).
    wall_time_s : float
        Wall time of the call.
    """

    table: Any
    timings: Any
    chunks_computed: int
    chunks_reused: int
    wall_time_s: float


# -- one run -------------------------------------------------------------------------------------

_KIND_DEFAULT = {"float": math.nan, "bool": None, "int": None, "str": ""}
_LOOPS: LruCache[tuple] = LruCache(
    "batch.prepared_loops", maxsize=16,
    holds="(loop, runner, parameter names, start state) of a run by structure_key and the "
          "reference file")


def _prepared_loop(params: ParameterSet, options: BatchOptions) -> tuple:
    """(loop, runner, parameter names, start state) of a run's structure, built once per process."""
    key = structure_key(params, controller=options.controller, substeps=options.substeps)

    def build() -> tuple:
        loop = sampled_loop(params, controller=options.controller, substeps=key[-1])
        n = max(1, int(round(options.duration / loop.period)))
        runner = compiled_loop(loop, chunk=min(1000, n))
        start = np.array([v.value for v in loop.states])
        return loop, runner, tuple(v.name for v in loop.parameters), start
    # a reference file is a value of the loop's (its samples), not of its structure: one loop each
    return _LOOPS.get((*key, params.trajectory.file), build)


def run_metrics(t: np.ndarray, signals: np.ndarray, params: ParameterSet,
                controller: str | None = None) -> dict[str, float]:
    """The metric columns of one run (signals array as
    :meth:`~flexdesign.simulate.CompiledLoop.run` returns it):
    :func:`flexdesign.metrics.table_values` of the run."""
    law = law_for(params, controller)
    table = loop_signals(law)
    run = SimulationResult(t=t, signals={v.name: signals[:, i] for i, v in enumerate(table)},
                           controller=law.name, mode="sampled", wall_time_s=0.0,
                           compile_time_s=0.0, units={v.name: v.unit for v in table},
                           estimates=law.reported_estimates)
    return table_values(run, params)


def _simulate_run(params: ParameterSet, options: BatchOptions,
                  design: Mapping[str, float] | None = None) -> tuple[dict[str, Any], float]:
    loop, runner, names, start = _prepared_loop(params, options)
    values = parameter_values(params, modes=loop.plant.n_modes, controller=options.controller,
                              design=design)
    p = np.array([values[n] for n in names])
    x = start.copy()
    lo = loop.n_plant
    x[lo:lo + loop.n_controller] = [v.value for v in law_state_variables(params, loop.law)]
    x0 = np.asarray(loop.init(x, p)).ravel()
    row: dict[str, Any] = {"substeps": loop.substeps, "diverged": False,
                           "diverged_time_s": math.nan, "diverged_signal": ""}
    runner.loop = loop  # the runner is shared by the structure's loops: this one's reference
    try:
        t, sig = runner.run(p, options.duration, x0=x0)
    except SimulationDiverged as exc:
        row.update(diverged=True, diverged_time_s=exc.time, diverged_signal=exc.signal)
        return row, 0.0
    start_m = time.perf_counter()
    row.update(run_metrics(t, sig, params, options.controller))
    return row, time.perf_counter() - start_m


@dataclass(frozen=True)
class _Task:
    """One chunk: everything a worker needs (picklable)."""

    base: ParameterSet
    start: int
    overrides: tuple[dict[str, Any], ...]
    options: BatchOptions
    evaluators: tuple[Any, ...]
    schema_spec: tuple[tuple[str, str, str], ...]


def _evaluate(task: _Task, index: int, overrides: Mapping[str, Any]) -> tuple[dict, tuple]:
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run": index, **overrides, "error": ""}
    timing = [0.0, 0.0, 0.0, 0.0]
    try:
        params = task.base.with_overrides(nest_overrides(overrides))
    except (ParameterError, CalibrationError) as exc:
        row["error"] = str(exc)
        return row, (time.perf_counter() - t0, 0.0, 0.0, 0.0)
    t1 = time.perf_counter()
    timing[0] = t1 - t0
    try:
        design, kw = None, {}
        if task.options.design == "nominal":
            design = run_design(task.base, overrides, controller=task.options.controller) or None
            kw = {"design": design}
            row["design"] = "own" if design is None else "nominal"
        if task.options.simulate:
            sim, t_metrics = _simulate_run(params, task.options, design)
            row.update(sim)
            timing[2] = t_metrics
        t2 = time.perf_counter()
        timing[1] = t2 - t1 - timing[2]
        for ev in task.evaluators:
            row.update(ev(params, **kw))
        timing[3] = time.perf_counter() - t2
    except (ParameterError, CalibrationError, ArithmeticError, np.linalg.LinAlgError) as exc:
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row, tuple(timing)


def _arrow_type(kind: str):
    import pyarrow as pa

    return {"float": pa.float64(), "bool": pa.bool_(), "int": pa.int64(), "str": pa.string()}[kind]


def _schema(spec: Sequence[tuple[str, str, str]]):
    import pyarrow as pa

    fields_ = [pa.field(name, _arrow_type(kind), metadata={"unit": unit})
               for name, kind, unit in spec]
    fields_ += [pa.field(name, pa.float64(), metadata={"unit": "s"}) for name in TIMING_COLUMNS]
    return pa.schema(fields_)


_BASES: LruCache[ParameterSet] = LruCache(
    "batch.base_sets", maxsize=4,
    holds="the base parameter set of a worker's tasks, one object per fingerprint: every task "
          "arrives with its own unpickled copy, whose NaN fields (link.length, ...) equal no "
          "other copy's, so the caches keyed by it (designs, calibrations) would miss each task")


def _interned(base: ParameterSet) -> ParameterSet:
    """The process's one object for ``base``'s values (the first one seen): measured, a worker
    calibrated the link and designed the law again for every chunk (0.25 s, six runs' worth)."""
    return _BASES.get((fingerprint({"base": base.as_dict(), "name": base.name}),), lambda: base)


@memoize("batch.thread_pools", maxsize=1,
         holds="the process's BLAS/OpenMP thread pools (a threadpoolctl controller): finding them "
               "scans the loaded libraries, 3 ms a chunk when done per chunk")
def _thread_pools():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def run_chunk(task: _Task):
    """Evaluate one chunk (the unit of work of every backend): a pyarrow Table incl. timings.

    BLAS/OpenMP run single-threaded meanwhile: a run's matrices are small, the parallelism is
    across runs, and idle BLAS threads spinning between calls were measured to halve the
    throughput of a serial batch on two cores.
    """
    import pyarrow as pa

    task = replace(task, base=_interned(task.base))
    rows, timings = [], []
    with _thread_pools().limit(limits=1):
        for j, overrides in enumerate(task.overrides):
            row, timing = _evaluate(task, task.start + j, overrides)
            rows.append(row)
            timings.append(timing)
    columns: dict[str, list] = {}
    for name, kind, _ in task.schema_spec:
        default = _KIND_DEFAULT[kind]
        values = [row.get(name, default) for row in rows]
        if kind == "float":
            values = [math.nan if v is None else float(v) for v in values]
        columns[name] = values
    for i, name in enumerate(TIMING_COLUMNS):
        columns[name] = [t[i] for t in timings]
    return pa.Table.from_pydict(columns, schema=_schema(task.schema_spec))


def tables_identical(a, b) -> bool:
    """True when two batch tables have the same schema (with units) and the same values (NaN equal
    to NaN, which ``pyarrow.Table.equals`` does not grant)."""
    import pyarrow as pa

    if not a.schema.equals(b.schema, check_metadata=True) or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x, y = a.column(name), b.column(name)
        if pa.types.is_floating(x.type):
            if not np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True):
                return False
        elif not x.equals(y):
            return False
    return True


# -- the batch -----------------------------------------------------------------------------------

def _kind_of(key: str, values: Iterable[Any]) -> str:
    kinds = {("bool" if isinstance(v, bool) else "int" if isinstance(v, int)
              else "float" if isinstance(v, float) else "str" if isinstance(v, str) else "?")
             for v in values}
    if kinds <= {"int", "float"} and "float" in kinds:
        return "float"
    if len(kinds) != 1 or "?" in kinds:
        raise ParameterError(f"{key}: the runs give values of different types ({sorted(kinds)})")
    return kinds.pop()


def _key_units(base: ParameterSet, keys: Sequence[str]) -> dict[str, str]:
    out = {}
    for key in keys:
        try:
            out[key] = key_info(base, key).unit
        except ParameterError:
            out[key] = ""
    return out


def _schema_spec(base: ParameterSet, overrides: Sequence[Mapping[str, Any]], options: BatchOptions,
                 evaluators: Sequence[Any]) -> tuple[tuple[str, str, str], ...]:
    keys: list[str] = []
    for o in overrides:
        keys += [k for k in o if k not in keys]
    units = _key_units(base, keys)
    spec = [_RUN[:3]]
    for key in keys:
        spec.append((key, _kind_of(key, [o[key] for o in overrides if key in o]), units[key]))
    if options.design == "nominal":
        spec.append(_DESIGN[:3])
    if options.simulate:
        spec += [c[:3] for c in simulation_columns()]
    for ev in evaluators:
        spec += [tuple(c) for c in ev.columns]
    spec.append(_ERROR[:3])
    names = [s[0] for s in spec]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ParameterError(f"batch columns: {', '.join(dup)} appear twice (an override key "
                             "or evaluator column clashes with another column)")
    return tuple(spec)


def _check_design_evaluators(evaluators: Sequence[Any]) -> None:
    """With fixed designs every evaluator must take ``design=`` (it judges the run's loop)."""
    import inspect

    for ev in evaluators:
        try:
            sig = inspect.signature(ev)
        except (TypeError, ValueError):
            continue
        takes = "design" in sig.parameters or any(
            p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
        if not takes:
            raise ParameterError(f"evaluators: {type(ev).__name__} does not take design=; with "
                                 "BatchOptions(design='nominal') each evaluator receives the "
                                 "run's fixed designed values")


def _fingerprint(base: ParameterSet, overrides: Sequence[Mapping[str, Any]], options: BatchOptions,
                 evaluators: Sequence[Any]) -> str:
    """What a row depends on: the base set, the overrides, the options but the chunk size (which
    only splits the work), the evaluators."""
    opts = {k: v for k, v in asdict(options).items() if k != "chunk_size"
            and not (k == "design" and v == "own")}  # the default: as before it existed
    return fingerprint({"base": base.as_dict(), "name": base.name,
                        "runs": [sorted(o.items()) for o in overrides], "options": opts,
                        "evaluators": [repr(ev) for ev in evaluators]})


def _part_path(folder: Path, start: int) -> Path:
    return folder / f"part-{start:07d}.parquet"


def _table_bytes(table) -> bytes:
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def _read_part(path: Path, schema):
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (OSError, ValueError):
        return None  # unreadable (e.g. written by an older run): compute the chunk again
    return table if table.schema.equals(schema, check_metadata=False) else None


def run_batch(base: ParameterSet, overrides: Sequence[Mapping[str, Any]], *,
              options: BatchOptions | None = None, evaluators: Sequence[Evaluator] = (),
              backend: Any = None, out_dir: str | Path | None = None, resume: bool = False,
              progress: bool | None = None) -> BatchResult:
    """Evaluate one run per overrides mapping (see the module docstring).

    Parameters
    ----------
    base : ParameterSet
        Parameter set every run starts from.
    overrides : sequence of mapping
        Per run, flat keys as in configs (``{"plant.F_C": 5.2, "sensors.noise_seed": 7}``).
    options : BatchOptions, optional
        Duration, controller, sub-steps, chunk size.
    evaluators : sequence of Evaluator
        Extra per-run evaluations (picklable; their columns are added to the table).
    backend : SerialBackend, ProcessBackend or DaskBackend, optional
        Where the chunks run (default serial).  Not closed here: reuse it for several batches.
    out_dir : path, optional
        Folder for the chunk parts (``out_dir/chunks``); needed for ``resume``.
    resume : bool
        Reuse the parts of an interrupted run of the same batch.
    progress : bool, optional
        Progress bar on stderr (default: when stderr is a terminal).

    Raises
    ------
    ParameterError
        Bad options, inconsistent override types, or ``resume`` on a folder written by another
        batch.
    """
    import pyarrow as pa

    start_time = time.perf_counter()
    options = options or BatchOptions()
    backend = backend or SerialBackend()
    overrides = [dict(o) for o in overrides]
    if not overrides:
        raise ParameterError("runs: need at least one run")
    if options.design == "nominal":
        _check_design_evaluators(evaluators)
    spec = _schema_spec(base, overrides, options, evaluators)
    schema = _schema(spec)
    digest = _fingerprint(base, overrides, options, evaluators)
    folder = None if out_dir is None else Path(out_dir) / "chunks"
    if resume and folder is None:
        raise ParameterError("resume: needs the output folder of the interrupted run")
    size = options.chunk_size or chunk_size(len(overrides), getattr(backend, "workers", 1))
    if resume:
        size = _resumed_chunk_size(folder, digest, len(overrides), options.chunk_size)
    starts = list(range(0, len(overrides), size))
    parts: dict[int, Any] = {}
    if folder is not None:
        parts = _prepare_folder(folder, digest, len(overrides), size, starts, schema, resume)
    todo = [s for s in starts if s not in parts]
    tasks, keys = _tasks(base, overrides, options, evaluators, spec, size, todo,
                         f"flexdesign-chunk-{digest[:16]}-{size}")
    with Progress(len(overrides), unit="run", initial=sum(len(parts[s]) for s in parts),
                  enabled=progress) as bar:
        for i, table in backend.map(run_chunk, tasks, keys):
            s = todo[i]
            if folder is not None:
                write_atomic(_part_path(folder, s), _table_bytes(table))
            parts[s] = table
            bar.update(table.num_rows)
    whole = pa.concat_tables([parts[s] for s in starts]).combine_chunks()
    timing_names = ["run", *TIMING_COLUMNS]
    table = whole.drop_columns(list(TIMING_COLUMNS))
    return BatchResult(table=table, timings=whole.select(timing_names), chunks_computed=len(todo),
                       chunks_reused=len(starts) - len(todo),
                       wall_time_s=time.perf_counter() - start_time)


def _tasks(base: ParameterSet, overrides: Sequence[Mapping[str, Any]], options: BatchOptions,
           evaluators: Sequence[Any], spec: tuple, size: int, starts: Sequence[int],
           prefix: str) -> tuple[list[_Task], list[str]]:
    """The chunks starting at ``starts`` (``size`` runs each) and their keys (``prefix-start``:
    a chunk's identity on a Dask cluster)."""
    tasks = [_Task(base, s, tuple(overrides[s:s + size]), options, tuple(evaluators), spec)
             for s in starts]
    return tasks, [f"{prefix}-{s}" for s in starts]


@dataclass(frozen=True)
class StagedResult:
    """Output of :func:`run_staged`.

    Attributes
    ----------
    first : pyarrow.Table
        One row per run of the first stage, in run order (as :attr:`BatchResult.table`).
    then : tuple of (pyarrow.Table or None)
        Per first run, the rows of the runs it called for, in their order (None: none).
    tasks : int
        Tasks the backend ran (chunks of both stages).
    critical_path_runs : int
        Runs one after the other with a worker free for every task: the longest chunk of the
        first stage plus the longest of the second (what bounds the call's wall time however
        many workers there are).
    wall_time_s : float
        Wall time of the call.
    """

    first: Any
    then: tuple[Any, ...]
    tasks: int
    critical_path_runs: int
    wall_time_s: float


def run_staged(base: ParameterSet, first: Sequence[Mapping[str, Any]],
               then: Callable[[int, dict[str, Any]], Sequence[Mapping[str, Any]]], *,
               options: BatchOptions | None = None, evaluators: Sequence[Evaluator] = (),
               backend: Any = None) -> StagedResult:
    """Runs in two stages with no barrier between them: the runs ``first`` and, as soon as the
    row of first run ``i`` is known, the runs ``then(i, row)`` (overrides; empty: none).

    A study whose first runs decide which others are worth making (a tuner's nominal plant
    before its scenarios) thus keeps every worker busy: the second stage of one first run
    starts while other first runs still run, with no wait for the slowest of them.  Each
    stage's runs are split into chunks of :func:`flexdesign.study.chunk_size` of its own runs and
    the backend's workers (``options.chunk_size``: that size), each a task of the backend.
    ``then`` sees one row at a time, so the runs made and every row are the same on every
    backend, whatever order the chunks finish in.

    Raises
    ------
    ParameterError
        As :func:`run_batch` (bad options, override types, an evaluator without ``design=``).
    """
    import pyarrow as pa

    start_time = time.perf_counter()
    options = options or BatchOptions()
    backend = backend or SerialBackend()
    first = [dict(o) for o in first]
    if not first:
        raise ParameterError("runs: need at least one run")
    if options.design == "nominal":
        _check_design_evaluators(evaluators)
    workers = getattr(backend, "workers", 1)
    prefix = f"flexdesign-staged-{_fingerprint(base, first, options, evaluators)[:16]}"
    where: list[tuple[int | None, int]] = []  # per task: (None: first stage, else i; start)
    longest = [0, 0]  # chunk sizes: of the first stage, of the second

    def chunks(overrides: list[dict[str, Any]], owner: int | None, key: str):
        size = options.chunk_size or chunk_size(len(overrides), workers)
        starts = list(range(0, len(overrides), size))
        spec = _schema_spec(base, overrides, options, evaluators)
        where.extend((owner, s) for s in starts)
        stage = int(owner is not None)
        longest[stage] = max(longest[stage], size)
        return _tasks(base, overrides, options, evaluators, spec, size, starts, key)

    def more(position: int, table) -> list[tuple[_Task, str]]:
        owner, start = where[position]
        if owner is not None:
            return []
        out: list[tuple[_Task, str]] = []
        for j, row in enumerate(table.drop_columns(list(TIMING_COLUMNS)).to_pylist()):
            runs = [dict(o) for o in then(start + j, row)]
            if runs:
                tasks, keys = chunks(runs, start + j, f"{prefix}-{start + j}")
                out += zip(tasks, keys, strict=True)
        return out

    tasks, keys = chunks(first, None, f"{prefix}-first")
    parts: dict[tuple[int | None, int], Any] = {}
    for position, table in backend.map(run_chunk, tasks, keys, more):
        parts[where[position]] = table.drop_columns(list(TIMING_COLUMNS))

    def joined(owner: int | None):
        mine = sorted(s for o, s in parts if o == owner)
        return pa.concat_tables([parts[owner, s] for s in mine]).combine_chunks() if mine else None

    return StagedResult(first=joined(None), then=tuple(joined(i) for i in range(len(first))),
                        tasks=len(where), critical_path_runs=sum(longest),
                        wall_time_s=time.perf_counter() - start_time)


_MANIFEST = "manifest.json"


def _resumed_chunk_size(folder: Path, digest: str, runs: int, asked: int | None) -> int:
    """The chunk size of the interrupted batch in ``folder`` (its manifest, checked to be this
    batch's); ``asked`` must be it or None."""
    manifest = read_state(folder / _MANIFEST, digest, what="batch")
    size = manifest.get("chunk_size")
    if manifest.get("runs") != runs or not isinstance(size, int) or size < 1:
        raise ParameterError(f"resume: {folder.parent} was written by another batch (other "
                             "inputs); use a new folder or the same inputs")
    if asked is not None and asked != size:
        raise ParameterError(f"chunk_size: the interrupted batch in {folder.parent} used "
                             f"{size}, got {asked}; leave it out to resume")
    return size


def _prepare_folder(folder: Path, digest: str, runs: int, size: int, starts: list[int],
                    schema, resume: bool) -> dict[int, Any]:
    """Return the reusable parts (resume; the manifest is checked already) or write the
    manifest and clear stale parts."""
    parts: dict[int, Any] = {}
    if resume:
        for s in starts:
            path = _part_path(folder, s)
            if path.exists():
                table = _read_part(path, schema)
                if table is not None:
                    parts[s] = table
        return parts
    folder.mkdir(parents=True, exist_ok=True)
    for stale in folder.glob("part-*.parquet"):
        stale.unlink()
    write_json(folder / _MANIFEST, {"fingerprint": digest, "runs": runs, "chunk_size": size})
    return parts
