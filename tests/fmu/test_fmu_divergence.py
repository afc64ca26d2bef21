"""A reference run that diverges: export-fmu refuses it (exit 1, the time and the signal), or with
--until-divergence ships it up to the divergence and says so; validate-fmu compares the whole
duration asked for (issue 26, item 2)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from flexdesign.cli import main
from flexdesign.errors import SimulationDiverged
from flexdesign.fmu.archive import read_member
from flexdesign.fmu.validate import read_shipped_reference
from flexdesign.params import load_params
from flexdesign.simulate import simulate

LAW = f"{Path(__file__).resolve().parent / 'laws_broken.py'}:FlipsAt"
DURATION = "2"


@pytest.fixture(scope="module")
def config(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("diverging") / "flips.toml"
    path.write_text(f'[controller]\nlaw = "{LAW}"\n')
    return path


@pytest.fixture(scope="module")
def divergence(config) -> SimulationDiverged:
    """Where the in-process loop diverges (after t_flip = 0.5 s, before the 2 s asked for)."""
    with pytest.raises(SimulationDiverged) as info:
        simulate(load_params(config), duration=float(DURATION))
    assert 0.5 < info.value.time < float(DURATION)
    return info.value


@pytest.fixture(scope="module")
def short_fmu(config, tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("short") / "flips.fmu"
    argv = ["export-fmu", "--kind", "closed-loop", "--config", str(config), "--duration",
            DURATION, "--until-divergence", "--out", str(out)]
    return out, argv


def test_export_refuses_a_diverging_reference_and_writes_nothing(config, divergence, tmp_path,
                                                                 capsys):
    out = tmp_path / "flips.fmu"
    assert main(["export-fmu", "--kind", "closed-loop", "--config", str(config), "--duration",
                 DURATION, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"t = {divergence.time:.4f} s: {divergence.signal} = " in err
    assert "none is written" in err and "--until-divergence" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # neither the FMU nor its compatibility files


def test_until_divergence_ships_the_reference_up_to_it_and_says_so(short_fmu, divergence,
                                                                   capsys):
    out, argv = short_fmu
    assert main(argv) == 0
    said = capsys.readouterr().out
    assert f"diverges at t = {divergence.time:.4f} s ({divergence.signal})" in said
    root = ET.fromstring(read_member(out, "modelDescription.xml"))
    stop = float(root.find("DefaultExperiment").get("stopTime"))
    # the last 10 ms grid point at least one interval before the divergence
    assert divergence.time - 0.02 <= stop < divergence.time - 0.01 + 1e-9
    assert f"diverges at t = {divergence.time:.4f} s" in root.get("description")
    assert f"end at {stop:g} s" in root.get("description")
    assert read_shipped_reference(out).time[-1] == pytest.approx(stop, abs=1e-12)
    opt = out.with_name("flips_ref.opt").read_text()
    assert re.search(rf"StopTime, {stop!r}\n", opt)


def test_validation_compares_the_whole_duration(short_fmu, config, divergence, capsys):
    out, argv = short_fmu
    if not out.exists():
        assert main(argv) == 0
    capsys.readouterr()
    assert main(["validate-fmu", str(out), "--config", str(config), "--duration", DURATION]) == 1
    said = capsys.readouterr().out
    assert f"{float(DURATION):g} s scenario: FAILED" in said
    assert f"t = {divergence.time:.4f} s" in said and "cannot be compared" in said
    before = f"{divergence.time - 0.1:.2f}"
    assert main(["validate-fmu", str(out), "--config", str(config), "--duration", before]) == 0
    assert f"{float(before):g} s scenario: PASSED" in capsys.readouterr().out
