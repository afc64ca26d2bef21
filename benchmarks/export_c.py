"""The exported C controller on a Cortex-M4F: size and instructions per step against a 168 MHz part at 1 kHz.

For every built-in law with feedback and the example user law (``pid_notch``), in double and in
float: ``flexdesign.fmu.standalone.export_c`` writes the library with the readings of the
in-process run (``--duration`` seconds, the paper's 30 s by default), ``make cortex-m4``
cross-builds its replay (arm-none-eabi-gcc ``-mcpu=cortex-m4 -mfpu=fpv4-sp-d16
-mfloat-abi=hard -O2 -ffp-contract=off``), and qemu-system-arm replays the whole trace on the
mps2-an386 board (``flexdesign.fmu.target``).  Per row: text, data and bss of the library alone
(``libfdc-m4.o``: the law, its tables and the sample, without the example main, newlib's libm
and, in double, libgcc's software floating point, which the linker adds), the
instructions of ``fdc_step`` (worst over the trace, and mean), and the baseline: the budget of a
168 MHz Cortex-M4F at 1 kHz, 168 000 cycles per step.  qemu counts instructions
(``-icount shift=0``, read through SysTick to 40 instructions), not cycles: most Cortex-M4
instructions take one cycle, loads, taken branches and divides more, so the cycle count is
somewhat higher than the instruction count.  Double precision runs in software on this
single-precision FPU.  The last column compares the board's voltages with the host build of the
same precision: the arithmetic is IEEE and uncontracted on both, so a difference comes from the
math functions (newlib's libm on the board, glibc's on the host), in the last bits.

Run: ``python benchmarks/export_c.py [--duration S] [--only LAW]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _record import Record  # noqa: E402

from flexdesign.fmu.standalone import build_host, export_c, replay  # noqa: E402
from flexdesign.fmu.target import (  # noqa: E402
    BUDGET_CLOCK_HZ,
    build_cortex_m4,
    library_size,
    missing_tools,
    run_qemu,
)
from flexdesign.params import load_params  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: The laws measured: every built-in law with feedback and the example user law.
LAWS = {"adaptive": None, "pd_strain": "pd_strain.toml", "lqg": "lqg.toml",
        "pid_notch": "pid_notch.toml"}


def _agreement(board: np.ndarray, host: np.ndarray, real: str) -> str:
    """The board's voltages against the host build's: bit for bit, or the largest distance in
    units in the last place of the precision."""
    u_board, u_host = board[:, 1], host[:, 1]
    if np.array_equal(u_board, u_host):
        return "bit for bit"
    ulp = np.spacing(np.abs(u_host).astype(np.float32 if real == "float" else np.float64))
    ulps = np.abs(u_board - u_host) / ulp
    return (f"{np.count_nonzero(u_board != u_host)} of {u_host.size} samples differ, by "
            f"{ulps.max():.0f} ulp ({real}) at most")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="trace length, s (default 30)")
    ap.add_argument("--only", choices=sorted(LAWS), default=None, help="one law only")
    args = ap.parse_args(argv)
    why = missing_tools()
    if why is not None:
        print(f"export_c: the Cortex-M4 tool chain is not here: {why}", file=sys.stderr)
        return 2
    rec = Record("export_c", __doc__)
    budget = BUDGET_CLOCK_HZ * 1e-3
    rec.figure("budget_cycles_per_step", int(budget),
               f"{budget:,.0f} cycles (168 MHz at 1 kHz)")
    rec.table(["law", "real", "text [B]", "data [B]", "bss [B]", "worst instr./step",
               "mean instr./step", "worst / budget", "board vs host build"])
    laws = [args.only] if args.only else list(LAWS)
    with tempfile.TemporaryDirectory(prefix="flexdesign_export_c_") as tmp:
        for law in laws:
            config = ROOT / "examples" / "controllers" / LAWS[law] if LAWS[law] else None
            params = load_params(config)
            for real in ("float", "double"):
                lib = export_c(params, Path(tmp) / f"{law}-{real}", real=real,
                               duration=args.duration)
                host = replay(build_host(lib.folder), lib.folder / "trace.csv",
                              lib.folder / "outputs.csv")
                build_cortex_m4(lib.folder)
                board = run_qemu(lib.folder, timeout=3600.0)
                size = library_size(lib.folder)
                rec.row([law, real, str(size["text"]), str(size["data"]), str(size["bss"]),
                         f"{board.worst_instructions:,.0f}", f"{board.mean_instructions:,.0f}",
                         f"{board.budget_fraction:.2%}", _agreement(board.outputs, host, real)])
                key = f"{law}_{real}"
                rec.figure(f"{key}_worst_instructions", board.worst_instructions,
                           f"{board.worst_instructions:,.0f} over {board.steps} steps "
                           f"({board.budget_fraction:.2%} of the budget)")
                rec.figure(f"{key}_text_bytes", size["text"])
    rec.line(f"trace: {args.duration:g} s at 1 kHz per law (the in-process run's readings)")
    rec.write()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
