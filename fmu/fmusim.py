"""fmusim, the FMI project's reference simulator, as an importer of our FMUs (a test tool).

fmusim is the C command-line simulator of modelica/Reference-FMUs (v0.0.39, the last tag that has
it).  It is not part of flexdesign and none of its code is: the project's checkout finds its
sources and build script beside it, in ``<checkout>/../shared/tools/fmusim`` (``build.sh OUTDIR``
builds it against Debian's CVODE 6, minizip, libxml2 and zlib, and installs what is missing when
run as root).

* :func:`locate` -- the source folder beside a checkout (None when absent);
* :func:`build` -- build it once into a cache folder keyed by the sources (about 2 minutes);
* :class:`Fmusim` -- run an FMU with it (Co-Simulation at a communication step; Model Exchange
  with CVODE or forward Euler) and read the result as an
  :class:`~flexdesign.fmu.validate.FmuSimulation`, so that
  :func:`~flexdesign.fmu.validate.validate_against_simulation` compares it with the in-process
  model exactly as it compares FMPy's runs.

Worth knowing about fmusim's Model Exchange loop (``FMI2MESimulation.c``, ``FMI3MESimulation.c``):
CVODE runs in ``CV_NORMAL`` mode without a stop time, so it may step past a time event and
interpolate back, and after an event it is re-initialized only when the FMU reports
``valuesOfContinuousStatesChanged`` or ``nominalsOfContinuousStatesChanged``.  Its Euler
solver takes one step per output interval (or up to the next event).
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import subprocess
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from flexdesign.fmu.build import tool_cache
from flexdesign.fmu.errors import FmuSimulationError, FmusimUnavailable
from flexdesign.fmu.inputs import FMUSIM_SOLVERS as SOLVERS
from flexdesign.fmu.inputs import check_input

__all__ = ["SOLVERS", "SOURCE_ENV", "Fmusim", "build", "locate"]

# SOLVERS (Model Exchange solvers of fmusim): flexdesign.fmu.inputs.FMUSIM_SOLVERS, re-exported.
#: Environment variable naming fmusim's source folder when it is not beside the checkout (a
#: worktree elsewhere); CI finds it beside the checkout.
SOURCE_ENV = "FLEXDESIGN_FMUSIM_SOURCE"
_SOURCES = ("Reference-FMUs-0.0.39.tar.gz", "build.sh", "debian-libraries.patch")


def locate(checkout: Path) -> Path | None:
    """``<checkout>/../shared/tools/fmusim`` (or the folder named by :data:`SOURCE_ENV`) when it
    holds fmusim's sources and build script, else None."""
    override = os.environ.get(SOURCE_ENV)
    folder = (Path(override) if override
              else Path(checkout).resolve().parent / "shared" / "tools" / "fmusim")
    return folder if all((folder / name).is_file() for name in _SOURCES) else None


def build(source: Path, *, cache: Path | None = None, timeout: float = 1800.0) -> Path:
    """Build fmusim from ``source`` (see :func:`locate`) once; return the binary.

    The build goes to ``cache / "fmusim-<hash of the sources>"`` (default folder:
    :func:`flexdesign.fmu.build.tool_cache`), under a lock so that concurrent callers build it
    once, and is renamed into place only when complete.

    Raises
    ------
    FmusimUnavailable
        When the sources are incomplete or ``build.sh`` fails (its last lines say why, e.g. the
        Debian packages it needs and cannot install without root).
    """
    source = Path(source)
    missing = [name for name in _SOURCES if not (source / name).is_file()]
    if missing:
        raise FmusimUnavailable(f"fmusim sources incomplete in {source}: missing {missing}")
    digest = hashlib.sha256()
    for name in _SOURCES:
        digest.update(name.encode() + b"\0" + (source / name).read_bytes())
    root = Path(cache) if cache is not None else tool_cache()
    target = root / f"fmusim-{digest.hexdigest()[:16]}"
    binary = target / "bin" / "fmusim"
    if binary.is_file():
        return binary
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".fmusim.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if binary.is_file():
            return binary
        with tempfile.TemporaryDirectory(prefix=".fmusim-build-", dir=root) as tmp:
            out = Path(tmp) / "out"
            try:
                proc = subprocess.run(["bash", str(source / "build.sh"), str(out)],
                                      capture_output=True, text=True, timeout=timeout,
                                      check=False)
            except (OSError, subprocess.TimeoutExpired) as exc:
                raise FmusimUnavailable(f"fmusim build failed: {exc}") from None
            if proc.returncode != 0 or not (out / "bin" / "fmusim").is_file():
                tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-8:])
                raise FmusimUnavailable(f"fmusim build failed (exit {proc.returncode}): {tail}")
            os.replace(out, target)
    return binary


class Fmusim:
    """fmusim as an importer: ``Fmusim(binary)(fmu, duration=..., output_interval=...)``.

    Parameters
    ----------
    binary : Path
        The fmusim executable (:func:`build`).
    solver : {"cvode", "euler"}
        Model Exchange solver.
    tolerance : float
        CVODE relative tolerance (fmusim's absolute tolerance is ``tolerance * nominal``).
    """

    def __init__(self, binary: Path, *, solver: str = "cvode", tolerance: float = 1e-8) -> None:
        check_input("fmusim.solver", solver, where="solver")
        check_input("fmusim.tolerance", tolerance, where="tolerance")
        self.binary = Path(binary)
        self.solver = solver
        self.tolerance = tolerance

    @property
    def name(self) -> str:
        """Label of the runs (``"fmusim 0.0.39"``)."""
        return "fmusim 0.0.39"

    def label(self, interface: str, output_interval: float) -> str:
        """How a run is described in a comparison report."""
        if interface == "me":
            what = (f"CVODE rtol {self.tolerance:g}" if self.solver == "cvode"
                    else f"Euler step {output_interval * 1e3:g} ms")
            return f"{self.name} Model Exchange, {what}"
        return f"{self.name} Co-Simulation, step {output_interval * 1e3:g} ms"

    def __call__(self, fmu: Path, *, duration: float, output_interval: float,
                 interface: str = "cs", start_values: Mapping[str, float] | None = None,
                 outputs: Sequence[str] | None = None):
        """Simulate ``fmu`` from 0 to ``duration`` and read the recorded variables.

        Rows at the same instant (before and after an event) are reduced to the last one, as in
        :func:`~flexdesign.fmu.validate.simulate_fmu_file`.

        Raises
        ------
        FmuSimulationError
            When fmusim exits with an error (``.messages`` holds its log).
        """
        from flexdesign.fmu.validate import FmuSimulation

        check_input("interface", interface)
        for name, value in (("duration", duration), ("output_interval", output_interval)):
            check_input(name, value)
        with tempfile.TemporaryDirectory(prefix="flexdesign_fmusim_") as tmp:
            csv = Path(tmp) / "out.csv"
            log = Path(tmp) / "fmu.log"
            cmd = [str(self.binary), "--interface-type", interface, "--stop-time", repr(duration),
                   "--output-interval", repr(output_interval), "--output-file", str(csv),
                   "--logging-on", "--log-level", "warning", "--log-file", str(log)]
            if interface == "me":
                cmd += ["--solver", self.solver, "--tolerance", repr(self.tolerance)]
            for name, value in (start_values or {}).items():
                cmd += ["--start-value", name, repr(float(value))]
            for name in outputs or ():
                cmd += ["--output-variable", name]
            cmd.append(str(fmu))
            start = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            wall = time.perf_counter() - start
            messages = [line for text in (proc.stdout, proc.stderr,
                                          log.read_text(errors="replace") if log.exists() else "")
                        for line in text.splitlines() if line.strip()]
            if proc.returncode != 0 or not csv.is_file():
                detail = f"; log: {messages[-1]}" if messages else ""
                raise FmuSimulationError(f"{Path(fmu).name}: fmusim exited with status "
                                         f"{proc.returncode}{detail}", messages=messages)
            header = csv.read_text().split("\n", 1)[0]
            names = [n.strip().strip('"') for n in header.split(",")]
            data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
        t = data[:, 0]
        last = np.r_[t[1:] != t[:-1], True]
        data = data[last]
        signals = {n: data[:, i] for i, n in enumerate(names) if i > 0}
        return FmuSimulation(data[:, 0], signals, messages, wall)

