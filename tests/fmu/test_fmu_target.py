"""The standalone controller on a Cortex-M4F (:mod:`flexdesign.fmu.target`): cross-built with
arm-none-eabi-gcc (hard float, fpv4-sp-d16) and replayed under qemu-system-arm (mps2-an386).
Single precision: the arithmetic is IEEE single with no contraction on both, so the outputs can
differ only where newlib's float math functions (expf, tanhf) round differently from glibc's: on
this trace nowhere, bit for bit (over 30 s of every law, in a few samples by a few ulp:
benchmarks/export_c.py, docs/export-c.md).  Double precision: the
FPU is single only, so double runs in libgcc's software arithmetic (correctly rounded, as on the
host) with newlib's libm instead of glibc's; where a libm function's last bit differs the two
builds differ, by about one unit in the last place of the voltage (a few ulp at most)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from flexdesign.fmu.standalone import build_host, export_c, read_outputs, replay
from flexdesign.fmu.target import build_cortex_m4, library_size, missing_tools, run_qemu

WHY = missing_tools()
pytestmark = [pytest.mark.skipif(WHY is not None, reason=f"Cortex-M4 tool chain: {WHY}"),
              pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")]
#: The replayed trace: a few seconds of the paper's first move.
TRACE_S = 0.5


@pytest.fixture(scope="module", params=["float", "double"])
def on_target(request, params, tmp_path_factory):
    lib = export_c(params, tmp_path_factory.mktemp(request.param) / "c", real=request.param,
                   duration=TRACE_S)
    host = replay(build_host(lib.folder), lib.folder / "trace.csv", lib.folder / "outputs.csv")
    build_cortex_m4(lib.folder)
    return request.param, lib, host, run_qemu(lib.folder)


@pytest.mark.slow
def test_board_replay_equals_the_host_build(on_target):
    real, lib, host, board = on_target
    assert board.steps == host.shape[0] == int(round(TRACE_S * 1000))
    if real == "float":
        np.testing.assert_array_equal(board.outputs, host)
    else:
        u_host, u_board = host[:, 1], board.outputs[:, 1]
        ulps = np.abs(u_board - u_host) / np.spacing(np.abs(u_host))
        assert ulps.max() <= 4, f"largest difference {ulps.max():.0f} ulp"
        assert np.mean(u_board == u_host) > 0.9  # most samples are identical
    assert np.ptp(host[:, 1]) > 1.0


@pytest.mark.slow
def test_library_on_the_board_is_small_and_within_the_budget(on_target):
    real, lib, _, board = on_target
    size = library_size(lib.folder)
    assert size["data"] == 0 and size["bss"] == 0  # no global state: the caller's struct only
    assert 1000 < size["text"] < 200_000
    # a step is a fraction of a 168 MHz part's 1 ms period (double: software floating point)
    assert 0 < board.worst_instructions < (0.05 if real == "float" else 0.5) * 168_000
    assert board.mean_instructions <= board.worst_instructions
    assert read_outputs(lib.folder / "outputs-m4.csv").shape == board.outputs.shape
