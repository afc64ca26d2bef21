"""A second, independent importer: libcosim (Open Simulation Platform), through ``libcosimpy``.

libcosim is a C++ co-simulation library that imports FMI 2.0 Co-Simulation FMUs with FMI Library
(the parser of OMSimulator, PyFMI and the FMU Compliance Checker) and reads SSP 1.0 system
structure files; its fixed-step master steps every FMU over the same interval with the inputs of
the previous communication point (Jacobi).  Running our FMUs through it checks them against an
importer that shares no code with FMPy.  ``libcosimpy`` is an optional dependency (Linux x86_64
wheels on PyPI; installed with the ``test`` extra there).

* :func:`run_fmu` -- one FMU, outputs recorded at every communication point;
* :func:`run_ssp` -- an SSP archive (components, connections and parameter bindings from the SSD);

both return an :class:`ImporterRun` with the importer's log (what libcosim and FMI Library wrote,
captured at the file-descriptor level because it comes from C++).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.metadata
import os
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdesign.fmu.errors import FmuInputError
from flexdesign.fmu.inputs import whole_steps
from flexdesign.schema import did_you_mean

__all__ = ["ImporterRun", "available", "run_fmu", "run_ssp", "version"]

_NS = 1_000_000_000


def available() -> bool:
    """True when ``libcosimpy`` can be imported."""
    try:
        import libcosimpy  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def version() -> str:
    """Installed ``libcosimpy`` version (``""`` when it is missing)."""
    try:
        return importlib.metadata.version("libcosimpy")
    except importlib.metadata.PackageNotFoundError:
        return ""


@dataclass(frozen=True)
class ImporterRun:
    """Result of a libcosim run.

    Attributes
    ----------
    time : ndarray
        Communication points at which the outputs were recorded, s.
    signals : dict of str to ndarray
        Recorded outputs (``name`` for :func:`run_fmu`, ``component.name`` for :func:`run_ssp`).
    completed : bool
        False when the execution stopped early (an FMU returned an error status).
    log : list of str
        Lines libcosim and FMI Library wrote (warnings, errors, FMU log messages).
    wall_time_s : float
        Wall time of the simulation itself, s.
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    completed: bool
    log: list[str] = field(default_factory=list)
    wall_time_s: float = float("nan")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def errors(self) -> list[str]:
        """Log lines at error level."""
        return [line for line in self.log if "[error]" in line]


@contextlib.contextmanager
def _captured_output(lines: list[str]) -> Iterator[None]:
    """Collect what C/C++ code writes to file descriptors 1 and 2 into ``lines`` (libcosim logs
    to standard output through C stdio, flushed here before the descriptors are restored)."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile(mode="w+b") as sink:
        saved = [os.dup(1), os.dup(2)]
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            libc.fflush(None)
            for fd, copy in zip((1, 2), saved, strict=True):
                os.dup2(copy, fd)
                os.close(copy)
            sink.seek(0)
            text = sink.read().decode("utf-8", "replace")
            lines += [line for line in text.splitlines()
                      if "[error]" in line or "[warning]" in line or "FMI status" in line]


def _prepare(duration: float, step: float) -> tuple[int, list[str]]:
    """Check the arguments and libcosimpy, keep libcosim's own output to warnings and errors
    (its default level is debug); return the number of steps and an empty log."""
    if not available():
        raise FmuInputError("libcosimpy is not installed (pip install libcosimpy)")
    n = whole_steps(duration, step)
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    return n, []


def _name(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _run(execution, slaves: Mapping[int, Mapping[str, int]], n: int, step: float,
         log: list[str]) -> ImporterRun:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    observer = CosimObserver.create_time_series(buffer_size=n + 2)
    execution.add_observer(observer=observer)
    names = {label: (slave, ref) for slave, wanted in slaves.items()
             for label, ref in wanted.items()}
    for slave, ref in names.values():
        observer.start_time_series(slave, ref, CosimVariableType.REAL)
    start = time.perf_counter()
    with _captured_output(log):
        completed = bool(execution.simulate_until(target_time=int(round(n * step * _NS))))
    wall = time.perf_counter() - start
    signals: dict[str, np.ndarray] = {}
    t = np.zeros(0)
    for label, (slave, ref) in names.items():
        times, _, values = observer.time_series_real_samples(slave, ref, from_step=0,
                                                             sample_count=n + 2)
        t = np.asarray(times, dtype=float) / _NS
        signals[label] = np.asarray(values, dtype=float)
    return ImporterRun(time=t, signals=signals, completed=completed, log=log, wall_time_s=wall)


def run_fmu(path: Path, *, duration: float, step: float, outputs: Sequence[str],
            start_values: Mapping[str, float] | None = None) -> ImporterRun:
    """Run one FMI 2.0 Co-Simulation FMU in libcosim at a fixed communication step.

    Raises
    ------
    FmuInputError
        Bad duration/step, an unknown variable, or libcosimpy is not installed.
    """
    n, log = _prepare(duration, step)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    with _captured_output(log):
        execution = CosimExecution.from_step_size(step_size=int(round(step * _NS)))
        slave = execution.add_local_slave(local_slave=CosimLocalSlave(
            fmu_path=str(Path(path).resolve()), instance_name="fmu"))
        refs = {_name(v.name): v.reference for v in execution.slave_variables(slave)}
        for name, value in (start_values or {}).items():
            if name not in refs:
                raise FmuInputError(f"start_values: the FMU has no variable {name!r}"
                                    f"{did_you_mean(name, refs)}")
            execution.real_initial_value(slave, refs[name], float(value))
    unknown = sorted(set(outputs) - set(refs))
    if unknown:
        raise FmuInputError(f"outputs: the FMU has no variables {unknown}"
                            f"{did_you_mean(unknown[0], refs)}")
    return _run(execution, {slave: {name: refs[name] for name in outputs}}, n, step, log)


def run_ssp(path: Path, *, duration: float, step: float,
            outputs: Mapping[str, Sequence[str]]) -> ImporterRun:
    """Run an SSP archive in libcosim (its components, connections and parameter bindings).

    Parameters
    ----------
    outputs : mapping
        Component name -> output names to record (as ``component.name``).
    """
    n, log = _prepare(duration, step)
    from libcosimpy.CosimExecution import CosimExecution

    with _captured_output(log):
        execution = CosimExecution.from_ssp_file(ssp_path=str(Path(path).resolve()),
                                                 step_size=int(round(step * _NS)))
    index = {_name(info.name): info.index for info in execution.slave_infos()}
    wanted: dict[int, dict[str, int]] = {}
    for component, names in outputs.items():
        if component not in index:
            raise FmuInputError(f"outputs: the SSP has no component {component!r} "
                                f"(has {sorted(index)}){did_you_mean(component, index)}")
        refs = {_name(v.name): v.reference for v in execution.slave_variables(index[component])}
        unknown = sorted(set(names) - set(refs))
        if unknown:
            raise FmuInputError(f"outputs: component {component} has no variables {unknown}"
                                f"{did_you_mean(unknown[0], refs)}")
        wanted[index[component]] = {f"{component}.{name}": refs[name] for name in names}
    return _run(execution, wanted, n, step, log)
