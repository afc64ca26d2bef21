"""The standalone controller on a Cortex-M4F (:mod:`flexdesign.fmu.standalone`): cross-built with
Debian's ``gcc-arm-none-eabi`` (``-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard``, newlib's
semihosting for the trace and output files) and run under ``qemu-system-arm`` on the mps2-an386
board (a Cortex-M4 with its FPU).

Instructions per step: qemu runs with ``-icount shift=0`` (each instruction advances the virtual
clock by 1 ns) and the replay reads the SysTick timer, which counts the board's 25 MHz system
clock, around each ``fdc_step``: one tick is :data:`INSTRUCTIONS_PER_TICK` instructions.  qemu
models no pipeline or memory timing, so these are instructions, not cycles: on a real
Cortex-M4F most instructions take one cycle, loads, branches and FP divides more.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdesign.fmu.errors import FmuExportError

__all__ = ["BUDGET_CLOCK_HZ", "INSTRUCTIONS_PER_TICK", "TargetRun", "build_cortex_m4",
           "library_size", "missing_tools", "run_qemu"]

#: The mps2-an386's SysTick clock (its 25 MHz system clock) [Hz].
SYSTICK_HZ = 25e6
#: Instructions per SysTick tick under ``-icount shift=0`` (1 ns per instruction).
INSTRUCTIONS_PER_TICK = 1e9 / SYSTICK_HZ
#: The part the budget is stated for: a 168 MHz Cortex-M4F (an STM32F4), at 1 kHz.
BUDGET_CLOCK_HZ = 168e6
_TOOLS = {"arm-none-eabi-gcc": "gcc-arm-none-eabi", "arm-none-eabi-size": "binutils-arm-none-eabi",
          "qemu-system-arm": "qemu-system-arm"}


def missing_tools() -> str | None:
    """Why the Cortex-M4 build or run cannot be done here (None: it can)."""
    missing = [f"{tool} (Debian: {pkg})" for tool, pkg in _TOOLS.items() if not shutil.which(tool)]
    if not missing:
        probe = subprocess.run(["arm-none-eabi-gcc", "-print-file-name=rdimon.specs"],
                               capture_output=True, text=True, check=False).stdout.strip()
        if not Path(probe).is_file():
            missing.append("newlib's rdimon.specs (Debian: libnewlib-arm-none-eabi)")
    return ("missing " + ", ".join(missing)) if missing else None


def _make(folder: Path, target: str) -> None:
    proc = subprocess.run(["make", "-s", "-C", str(folder), target], capture_output=True,
                          text=True, check=False)
    if proc.returncode != 0:
        raise FmuExportError(f"{folder}: make {target} failed: "
                             f"{(proc.stderr or proc.stdout).strip()[:2000]}")


def build_cortex_m4(folder: Path) -> Path:
    """``make cortex-m4`` in an exported folder: ``replay.elf``."""
    _make(Path(folder), "cortex-m4")
    return Path(folder) / "replay.elf"


def library_size(folder: Path) -> dict[str, int]:
    """text, data and bss of the library alone for the Cortex-M4F (``libfdc-m4.o``: the law,
    its tables and the sample; without the example main and newlib) [bytes]."""
    _make(Path(folder), "libfdc-m4.o")
    out = subprocess.run(["arm-none-eabi-size", str(Path(folder) / "libfdc-m4.o")],
                         capture_output=True, text=True, check=True).stdout.splitlines()
    text, data, bss = (int(v) for v in out[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


@dataclass(frozen=True)
class TargetRun:
    """A replay on the emulated board.

    Attributes
    ----------
    outputs : ndarray
        The replay's outputs (as :func:`flexdesign.fmu.standalone.read_outputs`).
    steps : int
        Samples replayed.
    worst_instructions, mean_instructions : float
        Instructions of ``fdc_step``, worst over the trace and mean (to a tick:
        :data:`INSTRUCTIONS_PER_TICK`).
    """

    outputs: np.ndarray
    steps: int
    worst_instructions: float
    mean_instructions: float

    @property
    def budget_fraction(self) -> float:
        """The worst step's instructions over the cycles of one period of the budget part at
        1 kHz (a lower bound of the fraction of the period it takes)."""
        return self.worst_instructions / (BUDGET_CLOCK_HZ * 1e-3)


def run_qemu(folder: Path, *, timeout: float = 600.0) -> TargetRun:
    """``make qemu`` in a folder with ``replay.elf``: replay ``trace.csv`` on the emulated
    board, read ``outputs-m4.csv`` and the worst step's ticks it printed."""
    from flexdesign.fmu.standalone import read_outputs

    folder = Path(folder)
    proc = subprocess.run(["make", "-s", "-C", str(folder), "qemu"], capture_output=True,
                          text=True, check=False, timeout=timeout)
    found = re.search(r"steps (\d+) worst_ticks (\d+) total_ticks (\d+)", proc.stdout)
    if proc.returncode != 0 or not found:
        raise FmuExportError(f"{folder}: the replay on qemu failed ({proc.returncode}): "
                             f"{(proc.stderr or proc.stdout).strip()[:2000]}")
    steps, worst, total = (int(v) for v in found.groups())
    return TargetRun(outputs=read_outputs(folder / "outputs-m4.csv"), steps=steps,
                     worst_instructions=worst * INSTRUCTIONS_PER_TICK,
                     mean_instructions=total * INSTRUCTIONS_PER_TICK / max(steps, 1))
