"""The Python API tutorial of the documentation site (docs/tutorial.md) runs as written: its code
blocks, in order, in a fresh folder, and what they compute is what the page says."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # compiles a loop and an FMU when the cache is cold (~20 s of CPU)

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorial.md"


def code_blocks(text: str) -> list[str]:
    """The ```python blocks of a MyST page, in order."""
    return re.findall(r"^```python\n(.*?)^```$", text, re.S | re.M)


def test_code_blocks_are_found_whole():
    blocks = code_blocks("x\n```python\na = 1\n```\n```sh\nls\n```\n```python\nb = a\n```\n")
    assert blocks == ["a = 1\n", "b = a\n"]


def test_the_tutorial_runs_and_computes_what_it_says(tmp_path, monkeypatch, capsys):
    blocks = code_blocks(TUTORIAL.read_text())
    assert len(blocks) == 5  # config, simulate, check, design, FMU: one block a step
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for n, block in enumerate(blocks, 1):
        exec(compile(block, f"{TUTORIAL.name}, block {n}", "exec"), ns)
    capsys.readouterr()
    # 1: the config's keys over the preset
    assert ns["params"].controller.k_m == 0.1 and ns["params"].controller.law == "adaptive"
    # 2: 2 s at the 1 kHz sampling rate, the hub moving along the reference
    run = ns["run"]
    assert run.t[-1] == pytest.approx(2.0, abs=1e-3) and np.isfinite(run["u"]).all()
    assert ns["figures"]["move_error_max_rad"][0] < 0.3
    # 3: the gains of examples/checked_gains.toml pass; the paper's do not (as the page says)
    from flexdesign.analysis.check import check_stability
    from flexdesign.params import load_params
    assert ns["result"].passed and ns["result"].modes_used == 3
    assert not check_stability(load_params(), modes=3).passed
    # 4: the LQG law designed on this arm passes too
    assert ns["gains"] and all(np.isfinite(v) for v in ns["gains"].values())
    assert ns["lqg_check"].passed
    # 5: the FMU written where the page says, and it reproduces the in-process loop
    assert ns["fmu"].samefile(tmp_path / "lqg.fmu")
    assert ns["report"].passed, ns["report"].summary()
