"""Picklable evaluators for the batch tests (imported by name in worker processes)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class SeedLog:
    """Appends each run's noise seed to ``log`` (one line per evaluation) and returns it; kills its
    own process at the first evaluation of ``kill_seed`` (when ``marker`` does not exist yet) or
    raises KeyboardInterrupt there (``interrupt=True``)."""

    log: str
    marker: str = ""
    kill_seed: int = -1
    interrupt: bool = False
    columns: tuple = (("seed_logged", "int", "1"),)

    def __call__(self, params):
        seed = params.sensors.noise_seed
        with open(self.log, "a") as fh:
            fh.write(f"{seed}\n")
        if seed == self.kill_seed and self.marker and not Path(self.marker).exists():
            Path(self.marker).write_text("x")
            if self.interrupt:
                raise KeyboardInterrupt
            os._exit(1)
        return {"seed_logged": seed}


@dataclass(frozen=True)
class DesignProbe:
    """Returns what the batch engine hands it as ``design``: the LQG's K_1 and the number of
    designed values held fixed (0 without a design)."""

    columns: tuple = (("probe_K_1", "float", "V/rad"), ("probe_keys", "int", "1"))

    def __call__(self, params, *, design=None):
        design = design or {}
        return {"probe_K_1": design.get("K_1", float("nan")), "probe_keys": len(design)}


def blas_threads() -> int:
    """The most threads any loaded BLAS library would use now."""
    from threadpoolctl import threadpool_info

    return max(p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas")


@dataclass(frozen=True)
class BlasThreads:
    """Returns :func:`blas_threads` during the run."""

    columns: tuple = (("blas_threads", "int", "1"),)

    def __call__(self, params):
        return {"blas_threads": blas_threads()}
