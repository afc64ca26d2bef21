"""Export: zero validation problems, everything generated from the tables, sources kept."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexdesign.errors import ParameterError
from flexdesign.system import Variable
from fmu.archive import read_member, safe_extract
from fmu.errors import FmuExportError, FmuInputError
from fmu.export import KINDS, TIME_NAME, export_fmu, export_kind, fmi3_include_dir
from fmu.guard import GuardEntry, guard_header, patch_wrapper
from fmu.model_description import derivative_unit, si_base_units
from fmu.validate import compare_with_shipped_reference, simulate_fmu_file, validate_fmu_file


def _variables(path: Path) -> dict[str, ET.Element]:
    root = ET.fromstring(read_member(path, "modelDescription.xml"))
    return {v.get("name"): v for v in root.find("ModelVariables")}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_each_kind_has_zero_validation_problems(fmus, kind):
    assert validate_fmu_file(fmus[kind]) == []


def test_toy_has_zero_validation_problems(toy_fmu):
    assert validate_fmu_file(toy_fmu) == []


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_variables_generated_from_tables(fmus, systems, kind):
    system = systems[kind]
    md = _variables(fmus[kind])
    expected = {TIME_NAME, *(v.name for v in (*system.states, *system.inputs,
                                               *system.parameters, *system.outputs)),
                *(f"der({v.name})" for v in system.states)}
    assert set(md) == expected                      # no __assign__ helpers left
    for var in system.parameters:
        el = md[var.name]
        assert el.get("causality") == "parameter" and el.get("variability") == "tunable"
        assert float(el.get("start")) == var.value  # round-trip precision
        assert el.get("description") == var.description
        assert el.get("unit", "") == var.unit
        if var.min is not None:
            low = math.nextafter(var.min, math.inf) if var.min_exclusive else var.min
            assert float(el.get("min")) == low
        if var.max is not None:
            assert float(el.get("max")) == var.max
    for var in system.states:
        el = md[var.name]
        assert el.get("initial") == "exact"
        assert float(el.get("start")) == var.value
    for var in system.inputs:
        assert md[var.name].get("causality") == "input"
    for var in system.outputs:
        assert md[var.name].get("causality") == "output"


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_units_are_declared(fmus, kind):
    root = ET.fromstring(read_member(fmus[kind], "modelDescription.xml"))
    declared = {u.get("name") for u in root.find("UnitDefinitions")}
    used = {v.get("unit") for v in root.find("ModelVariables") if v.get("unit")}
    assert used <= declared


def test_si_base_units():
    assert si_base_units("V") == {"kg": 1, "m": 2, "s": -3, "A": -1}
    assert si_base_units("V.s2/rad") == {"kg": 1, "m": 2, "s": -1, "A": -1, "rad": -1}
    assert si_base_units("1/m") == {"m": -1}
    assert si_base_units("rad/s2") == {"rad": 1, "s": -2}
    assert si_base_units("1/(m.s)") == {"m": -1, "s": -1}
    assert si_base_units("furlong") is None


def test_derivative_units():
    assert derivative_unit("rad") == "rad/s"
    assert derivative_unit("rad/s") == "rad/s2"
    assert derivative_unit("1/m") == "1/(m.s)"
    assert derivative_unit("1/(m.s)") == "1/(m.s2)"
    assert derivative_unit("") == "1/s"
    assert si_base_units(derivative_unit("V.s2/rad")) == {"kg": 1, "m": 2, "s": -2, "A": -1,
                                                        "rad": -1}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_sources_and_build_description_kept(fmus, kind):
    with zipfile.ZipFile(fmus[kind]) as archive:
        names = set(archive.namelist())
    ident = kind.replace("-", "_")
    for member in ("sources/buildDescription.xml", f"sources/{ident}.c", f"sources/{ident}.h",
                   f"sources/{ident}_wrap.c", f"sources/{ident}_guard.h",
                   f"binaries/x86_64-linux/{ident}.so"):
        assert member in names
    build = ET.fromstring(read_member(fmus[kind], "sources/buildDescription.xml"))
    files = {f.get("name") for f in build.iter("SourceFile")}
    assert {f"{ident}.c", f"{ident}_wrap.c", f"{ident}_guard.h"} <= files


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_rebuild_from_shipped_sources(toy_fmu, tmp_path):
    """A user can rebuild the binary from sources/ with buildDescription.xml alone."""
    root = safe_extract(toy_fmu, tmp_path / "unzipped")
    build = ET.fromstring((root / "sources" / "buildDescription.xml").read_bytes())
    sources = [root / "sources" / f.get("name") for f in build.iter("SourceFile")
               if f.get("name").endswith(".c")]
    libs = [f"-l{lib.get('name')}" for lib in build.iter("Library")]
    binary = root / "binaries" / "x86_64-linux" / "toy.so"
    binary.unlink()
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", f"-I{fmi3_include_dir()}",
                    *map(str, sources), "-o", str(binary), *libs], check=True)
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as archive:
        for file in root.rglob("*"):
            if file.is_file():
                archive.write(file, file.relative_to(root).as_posix())
    a = simulate_fmu_file(toy_fmu, duration=3.0, output_interval=0.1)
    b = simulate_fmu_file(rebuilt, duration=3.0, output_interval=0.1)
    np.testing.assert_allclose(b["y_pos"], a["y_pos"], rtol=0, atol=1e-9)
    # ... and the rebuilt FMU reproduces the reference output shipped inside it.
    report = compare_with_shipped_reference(rebuilt, tolerances={"y_pos": 1e-5, "y_err": 1e-5})
    assert report.passed, report.summary()


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_each_kind_ships_a_reference_it_reproduces(fmus, systems, kind):
    from fmu.export import KIND_REFERENCE_DURATION
    from fmu.validate import DEFAULT_TOLERANCES, read_shipped_reference

    t, signals = read_shipped_reference(fmus[kind])
    assert t[-1] == pytest.approx(KIND_REFERENCE_DURATION)
    report = compare_with_shipped_reference(fmus[kind], tolerances=DEFAULT_TOLERANCES)
    assert report.passed, report.summary()
    system = systems[kind]
    assert set(signals) == {v.name for v in (*system.inputs, *system.outputs)}
    assert set(report.deviations) == {v.name for v in system.outputs}


def test_export_writes_atomically_and_leaves_no_temporary(toy, tmp_path):
    out = export_fmu(toy, tmp_path / "a.fmu")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.fmu"]
    assert out == (tmp_path / "a.fmu").resolve()


def test_export_rejects_bad_names(toy, tmp_path):
    bad = replace(toy, states=(Variable("der(x)", "m", "bad"), toy.states[1]))
    with pytest.raises(FmuInputError, match="not a valid FMU variable name"):
        export_fmu(bad, tmp_path / "bad.fmu")
    with pytest.raises(FmuInputError, match="not a C identifier"):
        export_fmu(toy, tmp_path / "bad.fmu", model_name="my model")
    with pytest.raises(FmuInputError, match="must end in .fmu"):
        export_fmu(toy, tmp_path / "bad.zip")
    assert list(tmp_path.iterdir()) == []


def test_export_rejects_nominal_outside_own_range(toy, tmp_path):
    k = toy.parameters[0]
    bad = replace(toy, parameters=(replace(k, value=-1.0), *toy.parameters[1:]))
    with pytest.raises(ParameterError, match="k = -1.0 is outside"):
        export_fmu(bad, tmp_path / "bad.fmu")


def test_export_rejects_constant_nan_output(toy, tmp_path):
    import casadi as ca

    bad = replace(toy, output=ca.vertcat(toy.output[0], toy.output[1], ca.SX(math.nan)))
    with pytest.raises(ParameterError, match="outputs \\['y_err'\\] are constant NaN"):
        export_fmu(bad, tmp_path / "bad.fmu")


def test_export_kind_rejects_unknown_kind(params, tmp_path):
    with pytest.raises(ParameterError, match="unknown FMU kind 'sensor'"):
        export_kind("sensor", params, tmp_path / "x.fmu")


def test_guard_patch_refuses_changed_template():
    with pytest.raises(FmuExportError, match="template changed"):
        patch_wrapper("int main(void) { return 0; }\n", model_identifier="m")


def test_guard_header_tables():
    text = guard_header(model_identifier="m", instantiation_token="tok",
                        entries=[GuardEntry("time", False),
                                 GuardEntry("k", True, 0.0, math.inf, True)], time_vr=0)
    assert "#define FD_N_VAR 2" in text
    assert '"k"' in text and "INFINITY" in text
    assert 'FD_INSTANTIATION_TOKEN "tok"' in text


def test_no_files_left_in_working_directory(toy, tmp_path):
    before = set(os.listdir(Path.cwd()))
    export_fmu(toy, tmp_path / "b.fmu")
    assert set(os.listdir(Path.cwd())) == before
