"""Robustness drivers for exported FMUs: many instance cycles, several instances side by side.

Both drivers talk to the FMU through FMPy's low-level FMI API: a Co-Simulation FMU (FMI 2.0 or
3.0) is stepped with a fixed communication step, an FMI 3.0 Model Exchange FMU is integrated
with fixed-step forward Euler, which is what a simple importer does:

* :func:`instance_cycles` -- repeat *load library, instantiate, initialise, simulate, terminate,
  free* and record the resident set size of the process after every cycle;
* :func:`run_instances` -- run several instances of one FMU in lockstep in one process (to show that
  they do not share state).
"""

from __future__ import annotations

import gc
import os
import resource
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdesign.fmu.archive import safe_extract
from flexdesign.fmu.errors import FmuInputError, FmuSimulationError
from flexdesign.fmu.inputs import check_input
from flexdesign.fmu.instance import CoSimulationInstance, ModelExchangeInstance
from flexdesign.schema import rule_error

__all__ = ["CycleReport", "instance_cycles", "resident_kib", "run_instances"]


def resident_kib() -> float:
    """Current resident set size of this process [KiB] (``/proc/self/statm``; peak elsewhere)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as handle:
            pages = int(handle.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1024.0
    except (OSError, ValueError, IndexError):
        return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


@dataclass(frozen=True)
class CycleReport:
    """Resident memory after each instantiate/simulate/free cycle.

    Attributes
    ----------
    rss_kib : ndarray
        RSS [KiB] after cycle 1, 2, ...
    warmup : int
        Cycles excluded from :attr:`growth_kib` (allocator and library caches settle first).
    """

    rss_kib: np.ndarray
    warmup: int

    @property
    def cycles(self) -> int:
        """Number of cycles run."""
        return int(self.rss_kib.size)

    @property
    def growth_kib(self) -> float:
        """RSS after the last cycle minus RSS after the warm-up cycles [KiB]."""
        return float(self.rss_kib[-1] - self.rss_kib[self.warmup - 1])


def _open(unzipdir: Path, label: str, start_values: Mapping[str, float] | None,
          log: list[str]) -> CoSimulationInstance | ModelExchangeInstance:
    """An initialised instance: Co-Simulation when the FMU has it, else Model Exchange."""
    from fmpy import read_model_description

    if read_model_description(str(unzipdir)).coSimulation is not None:
        return CoSimulationInstance(unzipdir, label, start_values, log)
    return ModelExchangeInstance(unzipdir, label, start_values, log)


def _simulate(inst: list, *, duration: float, step: float,
              outputs: Sequence[str]) -> list[dict[str, np.ndarray]]:
    import ctypes

    n = int(round(duration / step))
    vrs = [i.references(outputs) for i in inst]
    bufs = [(ctypes.c_double * len(outputs))() for _ in inst]
    records = [np.empty((n + 1, len(outputs))) for _ in inst]
    states = [i.states() if isinstance(i, ModelExchangeInstance) else None for i in inst]
    for k in range(n + 1):
        for j, i in enumerate(inst):
            if states[j] is not None:
                i.set_time_and_states(k * step, states[j])
            i.get(vrs[j], bufs[j])
            records[j][k] = bufs[j][:]
            if k < n:
                if states[j] is None:
                    i.do_step(k * step, step)
                else:
                    states[j] = states[j] + step * i.derivatives()
    return [{name: rec[:, c] for c, name in enumerate(outputs)} for rec in records]


def run_instances(fmu_path: Path, start_values: Sequence[Mapping[str, float]], *,
                  duration: float, step: float) -> list[dict[str, np.ndarray]]:
    """Run one instance per entry of ``start_values`` side by side (lockstep).

    Parameters
    ----------
    fmu_path : Path
        FMU file.
    start_values : sequence of mapping
        Start values of each instance.
    duration, step : float
        Simulated time and communication (Co-Simulation) or Euler (Model Exchange) step [s].

    Returns
    -------
    list of dict
        Outputs (by name) of each instance on the grid ``0, step, ..., duration``.
    """
    if not start_values:
        raise rule_error("start_values", "must give the start values of at least one instance",
                         list(start_values), error=FmuInputError)
    step, duration = check_input("step", step), check_input("duration", duration)
    if duration < step:
        raise rule_error("duration", f"must be >= step {step:g}", duration, error=FmuInputError)
    from fmpy.fmi1 import FMICallException

    log: list[str] = []
    with tempfile.TemporaryDirectory(prefix="flexdesign_fmu_inst_") as tmp:
        unzipdir = safe_extract(Path(fmu_path), Path(tmp))
        inst: list[ModelExchangeInstance] = []
        try:
            for j, values in enumerate(start_values):
                inst.append(_open(unzipdir, f"instance{j}", values, log))
            return _simulate(inst, duration=duration, step=step, outputs=inst[0].outputs)
        except FMICallException as exc:
            raise FmuSimulationError(f"instances failed: {exc}", messages=log) from exc
        finally:
            for i in reversed(inst):
                i.free()


def instance_cycles(fmu_path: Path, *, cycles: int = 200, duration: float = 0.2,
                    step: float = 1e-3, warmup: int = 20) -> CycleReport:
    """Repeat load/instantiate/simulate/free and record the process RSS after each cycle.

    Parameters
    ----------
    fmu_path : Path
        FMU file (extracted once).
    cycles : int
        Number of cycles.
    duration, step : float
        Simulated time and step of each cycle [s].
    warmup : int
        Cycles excluded from the growth figure.

    Returns
    -------
    CycleReport
    """
    check_input("warmup", warmup)
    check_input("step", step)
    check_input("duration", duration)
    if check_input("cycles", cycles) <= warmup:
        raise rule_error("cycles", f"must exceed warmup {warmup}", cycles, error=FmuInputError)
    from fmpy.fmi1 import FMICallException

    rss = np.empty(cycles)
    log: list[str] = []
    with tempfile.TemporaryDirectory(prefix="flexdesign_fmu_cycles_") as tmp:
        unzipdir = safe_extract(Path(fmu_path), Path(tmp))
        for c in range(cycles):
            inst = _open(unzipdir, f"cycle{c}", None, log)
            try:
                _simulate([inst], duration=duration, step=step, outputs=inst.outputs)
            except FMICallException as exc:
                raise FmuSimulationError(f"cycle {c} failed: {exc}", messages=log) from exc
            finally:
                inst.free()
            log.clear()
            # Collect Python garbage first (FMPy's wrapper objects form reference cycles), so
            # that the figure measures what the FMU and its library leave behind.
            gc.collect()
            rss[c] = resident_kib()
    return CycleReport(rss_kib=rss, warmup=warmup)
