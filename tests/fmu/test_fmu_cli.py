"""The export-fmu, validate-fmu and export-ssp subcommands: one library call each, exit codes."""

from __future__ import annotations

import os
import stat
import xml.etree.ElementTree as ET

import pytest

from flexdesign.cli import main
from flexdesign.fmu.archive import read_member


@pytest.mark.slow
def test_export_fmu_defaults_to_fmi2_cs_sampled(tmp_path, capsys):
    out = tmp_path / "plant.fmu"
    old = os.umask(0o022)
    try:
        assert main(["export-fmu", "--kind", "plant", "--duration", "0.5", "--out", str(out)]) == 0
    finally:
        os.umask(old)
    # FMUs are meant to be shared: 0644 under umask 022 (mkstemp's 0600 before)
    assert {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()} == dict.fromkeys(
        ("plant.fmu", "plant_ref.csv", "plant_in.csv", "plant_ref.opt"), 0o644)
    # the plant has no controller, so no controller timing (the label said "sampled timing")
    assert "(FMI 2.0 Co-Simulation, plant: no controller, no timing)" in capsys.readouterr().out
    root = ET.fromstring(read_member(out, "modelDescription.xml"))
    assert root.get("fmiVersion") == "2.0" and root.find("CoSimulation") is not None
    assert {p.name for p in tmp_path.iterdir()} == {"plant.fmu", "plant_ref.csv",
                                                    "plant_in.csv", "plant_ref.opt"}


@pytest.mark.slow
def test_export_fmu_fmi3_me_continuous_stays_reachable(tmp_path):
    out = tmp_path / "cl.fmu"
    assert main(["export-fmu", "--kind", "closed-loop", "--fmi-version", "3", "--interface",
                 "me", "--timing", "continuous", "--duration", "0.5", "--out", str(out)]) == 0
    root = ET.fromstring(read_member(out, "modelDescription.xml"))
    assert root.get("fmiVersion") == "3.0" and root.find("ModelExchange") is not None


@pytest.mark.parametrize("argv, message", [
    (["--kind", "plant", "--fmi-version", "1"], "--fmi-version: must be one of 2, 3, got 1\n"),
    (["--kind", "plant", "--interface", "hybrid"], "--interface: must be one of cs, me, got hybrid\n"),
    (["--kind", "plant", "--timing", "clocked"], "--timing: must be one of sampled, continuous, got "
                                                 "clocked\n"),
    (["--kind", "closedloop"], "--kind: must be one of closed-loop, plant, controller, got "
                               "closedloop (did you mean 'closed-loop'?)\n"),
])
def test_export_fmu_unknown_variant_exits_2(argv, message, capsys):
    assert main(["export-fmu", *argv]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--kind", "plant", "--duration", "0.0005"], "duration: must be a multiple of the sampling period "
                                                     "0.001, got 0.0005\n"),
    (["--kind", "plant", "--out", "x.zip"], "--out: must end in .fmu, got x.zip"),
    (["--kind", "plant", "--timing", "continuous"], "--timing: applies to the closed loop and the "
                                                    "controller"),
])
def test_export_fmu_bad_input_exits_2(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["export-fmu", *argv]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_validate_fmu_exit_codes(export, tmp_path, capsys):
    fmu = export("closed-loop", 2, "cs")
    assert main(["validate-fmu", str(fmu), "--duration", "1"]) == 0
    assert "PASSED" in capsys.readouterr().out
    config = tmp_path / "ideal.toml"
    config.write_text("[sensors]\nideal = true\n")
    assert main(["validate-fmu", str(fmu), "--duration", "1", "--config", str(config)]) == 2
    assert "sensors.ideal: false in the FMU, true in the configuration" in capsys.readouterr().err
    assert main(["validate-fmu", str(tmp_path / "missing.fmu")]) == 2
    assert "missing.fmu' does not exist" in capsys.readouterr().err


@pytest.mark.slow
def test_export_ssp(tmp_path, capsys):
    out = tmp_path / "loop.ssp"
    old = os.umask(0o022)
    try:
        assert main(["export-ssp", "--out", str(out)]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o644
    assert "plant + controller Co-Simulation FMUs" in capsys.readouterr().out
    assert read_member(out, "SystemStructure.ssd")
    assert main(["export-ssp", "--out", str(tmp_path / "loop.zip")]) == 2


@pytest.mark.parametrize("command", ["export-fmu", "validate-fmu", "export-ssp"])
def test_help_has_an_example(command, capsys):
    assert main([command, "--help"]) == 0
    assert f"example:\n  flexdesign {command}" in capsys.readouterr().out
