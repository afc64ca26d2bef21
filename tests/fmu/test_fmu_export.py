"""Export: zero validation problems for every variant, everything generated from the tables,
sources that rebuild the binary, the FMI project's compatibility files."""

from __future__ import annotations

import math
import os
import shutil
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexdesign.closedloop import sampled_loop
from flexdesign.errors import ParameterError
from flexdesign.fmu.archive import read_member, safe_extract
from flexdesign.fmu.export import KINDS, METADATA_MEMBER, TIME_NAME, export_fmu, export_kind
from flexdesign.fmu.generate import derivative_unit, si_base_units
from flexdesign.fmu.model import sampled_closed_loop
from flexdesign.fmu.validate import compare_with_shipped_reference, simulate_fmu_file, validate_fmu_file
from flexdesign.system import Variable

VARIANTS = [(kind, v, i) for kind in KINDS for v in (2, 3) for i in ("cs", "me")]


def _root(path: Path) -> ET.Element:
    return ET.fromstring(read_member(path, "modelDescription.xml"))


def _variables(path: Path) -> dict[str, ET.Element]:
    """name -> element holding the attributes (ScalarVariable + Real merged for FMI 2)."""
    out = {}
    for el in _root(path).find("ModelVariables"):
        merged = dict(el.attrib)
        for child in el:
            merged.update(child.attrib)
        out[el.get("name")] = merged
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind, version, interface", VARIANTS)
def test_every_sampled_variant_has_zero_validation_problems(export, kind, version, interface):
    assert validate_fmu_file(export(kind, version, interface)) == []


@pytest.mark.parametrize("kind, version, interface",
                         [("closed-loop", 3, "me"), ("closed-loop", 2, "cs"),
                          ("controller", 2, "me"), ("controller", 3, "cs")])
@pytest.mark.slow
def test_continuous_timing_has_zero_validation_problems(export, kind, version, interface):
    assert validate_fmu_file(export(kind, version, interface, "continuous")) == []


def test_toy_has_zero_validation_problems(toy_fmu):
    assert validate_fmu_file(toy_fmu) == []


@pytest.mark.slow
def test_default_export_is_fmi2_cosimulation_sampled(params, tmp_path):
    path = export_kind("plant", params, tmp_path / "plant.fmu", reference_duration=0.1)
    root = _root(path)
    assert root.get("fmiVersion") == "2.0"
    assert root.find("CoSimulation") is not None and root.find("ModelExchange") is None
    assert read_member(path, METADATA_MEMBER)


@pytest.mark.parametrize("version", [2, 3])
def test_variables_generated_from_tables(export, params, version):
    loop = sampled_loop(params)
    model = sampled_closed_loop(loop)
    md = _variables(export("closed-loop", version, "cs"))
    expected = {*(v.name for v in (*model.parameters, *model.constants, *model.inputs,
                                   *model.states, *model.outputs,
                                   *model.discrete_states, *model.indicators)),
                *(f"der({v.name})" for v in model.states)}
    # FMI 2 leaves the (optional) independent variable out: FMI Library < 3.0 rejects it
    # without a start value, which the standard forbids it (fmi-library issue #21)
    assert set(md) == (expected if version == 2 else expected | {TIME_NAME})
    for var in model.parameters:
        el = md[var.name]
        assert el["causality"] == "parameter"
        assert el["variability"] == ("fixed" if var.name == "noise_seed" else "tunable")
        assert float(el["start"]) == var.value            # round-trip precision
        assert el["description"] == var.description
        assert el.get("unit", "") == var.unit
        if var.min is not None:
            low = math.nextafter(var.min, math.inf) if var.min_exclusive else var.min
            assert float(el["min"]) == low
        if var.max is not None:
            assert float(el["max"]) == var.max
    # derived parameters (modal data, encoder resolution) are constants, never settable
    derived = {v.name for v in loop.parameters if v.derived}
    assert derived and derived == {v.name for v in model.constants}
    for name in derived:
        assert md[name]["causality"] == "local" and md[name]["variability"] == "constant"
    for var in model.states:
        assert md[var.name]["initial"] == "exact" and float(md[var.name]["start"]) == var.value
    # the controller states keep their start values; sensors and noise generator are computed
    assert md["x_J_h_hat"]["initial"] == "exact"
    assert md["x_rng_1"]["initial"] == "calculated" and "start" not in md["x_rng_1"]
    for var in model.outputs:
        assert md[var.name]["causality"] == "output"


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_units_are_declared(export, kind):
    root = _root(export(kind, 3, "me"))
    declared = {u.get("name") for u in root.find("UnitDefinitions")}
    used = {v.get("unit") for v in root.find("ModelVariables") if v.get("unit")}
    assert used <= declared


def test_si_base_units_and_derivative_units():
    assert si_base_units("V") == {"kg": 1, "m": 2, "s": -3, "A": -1}
    assert si_base_units("V.s2/rad") == {"kg": 1, "m": 2, "s": -1, "A": -1, "rad": -1}
    assert si_base_units("1/(m.s)") == {"m": -1, "s": -1}
    assert si_base_units("furlong") is None
    assert derivative_unit("rad") == "rad/s"
    assert derivative_unit("rad/s") == "rad/s2"
    assert derivative_unit("1/m") == "1/(m.s)"
    assert derivative_unit("") == "1/s"


@pytest.mark.slow
def test_controller_timing_is_declared(export, params):
    """CS controller: one update per period (FMI 2 stepSize + no variable steps, FMI 3
    fixedInternalStepSize) and no direct feedthrough; ME controller: outputs may depend on the
    inputs (at the sample event)."""
    h = params.sensors.period
    for version in (2, 3):
        root = _root(export("controller", version, "cs"))
        cs = root.find("CoSimulation")
        assert cs.get("canHandleVariableCommunicationStepSize") == "false"
        assert float(root.find("DefaultExperiment").get("stepSize")) == h
        if version == 3:
            assert float(cs.get("fixedInternalStepSize")) == h
        structure = root.find("ModelStructure")
        outputs = (structure.find("Outputs").iter("Unknown") if version == 2
                   else structure.iter("Output"))
        deps = [o.get("dependencies") for o in outputs]
        assert deps and all(d == "" for d in deps)          # declared: no feedthrough
    me = _root(export("controller", 3, "me")).find("ModelStructure")
    assert all(o.get("dependencies") is None for o in me.iter("Output"))


@pytest.mark.slow
def test_plant_outputs_declare_direct_dependencies(export):
    """Only the joint friction depends on the voltage directly: no algebraic loop with the
    controller."""
    root = _root(export("plant", 3, "cs"))
    names = {v.get("valueReference"): v.get("name") for v in root.find("ModelVariables")}
    deps = {names[o.get("valueReference")]: {names[d] for d in o.get("dependencies").split()}
            for o in root.find("ModelStructure").iter("Output")}
    assert deps["friction"] == {"u", "tau_d"}
    assert all(not deps[n] for n in ("theta", "theta_dot", "w0pp", "w0pp_dot", "w_tip"))


@pytest.mark.slow
@pytest.mark.parametrize("version, interface", [(2, "cs"), (3, "me")])
def test_sources_and_build_description_kept(export, version, interface):
    path = export("closed-loop", version, interface)
    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
    layer = f"fd_fmi{version}.c"
    assert {f"sources/{n}" for n in (layer, "fd_core.c", "fd_core.h", "fd_model.h",
                                     "fd_casadi.c")} <= names
    platform = "linux64" if version == 2 else "x86_64-linux"
    assert f"binaries/{platform}/closed_loop.so" in names
    if version == 3:
        build = ET.fromstring(read_member(path, "sources/buildDescription.xml"))
        assert [f.get("name") for f in build.iter("SourceFile")] == [layer]
    else:
        files = _root(path).find("CoSimulation").find("SourceFiles")
        assert [f.get("name") for f in files] == [layer]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
@pytest.mark.parametrize("version, interface", [(2, "cs"), (3, "me")])
def test_rebuild_from_sources_gives_identical_output(export, tmp_path, version, interface):
    """fmpy.build.build_platform_binary rebuilds the binary from the FMU alone."""
    from fmpy.build import build_platform_binary

    original = export("closed-loop", version, interface)
    root = safe_extract(original, tmp_path / "unzipped")
    binary = next((root / "binaries").rglob("closed_loop.so"))
    binary.unlink()
    (tmp_path / "build").mkdir()
    build_platform_binary(root, build_dir=tmp_path / "build")
    assert binary.is_file()
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as archive:
        for file in root.rglob("*"):
            if file.is_file():
                archive.write(file, file.relative_to(root).as_posix())
    interval = 1e-3 if interface == "cs" else 0.01
    a = simulate_fmu_file(original, duration=2.0, output_interval=interval)
    b = simulate_fmu_file(rebuilt, duration=2.0, output_interval=interval)
    for name in ("theta", "u", "s", "F_C_hat"):
        np.testing.assert_array_equal(b[name], a[name])
    report = compare_with_shipped_reference(rebuilt)   # ... and it reproduces its reference
    assert report.passed, report.summary()


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_compatibility_files_next_to_the_fmu(export, kind):
    path = export(kind, 2, "cs")
    stem = path.with_suffix("")
    ref = Path(f"{stem}_ref.csv").read_text().splitlines()
    columns = ref[0].split(",")
    assert columns[0] == "time" and 1 < len(columns) <= 11
    data = np.array([[float(v) for v in line.split(",")] for line in ref[1:]])
    assert data[-1, 0] == pytest.approx(2.0) and np.all(np.diff(data[:, 0]) > 0)
    opt = dict(line.split(", ") for line in Path(f"{stem}_ref.opt").read_text().splitlines())
    assert set(opt) == {"StartTime", "StopTime", "StepSize", "RelTol"}
    assert float(opt["StepSize"]) == 1e-3
    inputs = Path(f"{stem}_in.csv").read_text().splitlines()
    names = [v.get("name") for v in _root(path).find("ModelVariables")
             if v.get("causality") == "input"]
    assert inputs[0].split(",") == ["time", *names]


@pytest.mark.slow
def test_shipped_reference_is_reproduced(export):
    for kind in KINDS:
        report = compare_with_shipped_reference(export(kind, 3, "cs"))
        assert report.passed, report.summary()


def test_export_writes_atomically_and_leaves_no_temporary(toy, tmp_path):
    out = export_fmu(toy, tmp_path / "a.fmu")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.fmu"]
    assert out == (tmp_path / "a.fmu").resolve()


def test_export_rejects_bad_names(toy, tmp_path):
    bad = replace(toy, states=(Variable("x.y", "m", "bad"), toy.states[1]))
    with pytest.raises(ParameterError, match="not a valid FMU variable name"):
        export_fmu(bad, tmp_path / "bad.fmu")
    with pytest.raises(ParameterError, match=r"^model_name: must be a C identifier .*, got 'my model'$"):
        export_fmu(toy, tmp_path / "bad.fmu", model_name="my model")
    with pytest.raises(ParameterError, match=r"^path: must end in \.fmu, got "
                                             r"'.*bad\.zip'$"):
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


def test_export_rejects_unknown_kind_and_variant(params, tmp_path):
    with pytest.raises(ParameterError, match=r"^kind: must be one of closed-loop, plant, "
                                             r"controller, got 'sensor'$"):
        export_kind("sensor", params, tmp_path / "x.fmu")
    with pytest.raises(ParameterError, match=r"^kind: .*, got 'closed_loop' \(did you mean "
                                             r"'closed-loop'\?\)$"):
        export_kind("closed_loop", params, tmp_path / "x.fmu")
    with pytest.raises(ParameterError, match=r"^fmi_version: must be one of 2, 3, got 1$"):
        export_kind("plant", params, tmp_path / "x.fmu", fmi_version=1)
    with pytest.raises(ParameterError, match=r"^fmi_version: must be one of 2, 3, got '3'$"):
        export_kind("plant", params, tmp_path / "x.fmu", fmi_version="3")
    with pytest.raises(ParameterError, match=r"^interface: must be one of cs, me, got 'se'"):
        export_kind("plant", params, tmp_path / "x.fmu", interface="se")
    with pytest.raises(ParameterError, match=r"^timing: must be one of sampled, continuous, got "
                                             r"'clocked'$"):
        export_kind("plant", params, tmp_path / "x.fmu", timing="clocked")
    with pytest.raises(ParameterError, match=r"^reference_duration: must be > 0, got -1$"):
        export_kind("plant", params, tmp_path / "x.fmu", reference_duration=-1.0)
    with pytest.raises(ParameterError, match=r"^out: must end in \.fmu, got "
                                             r"'.*x\.zip'$"):
        export_kind("plant", params, tmp_path / "x.zip")
    assert list(tmp_path.iterdir()) == []


def test_no_files_left_in_working_directory(toy, tmp_path):
    before = set(os.listdir(Path.cwd()))
    export_fmu(toy, tmp_path / "b.fmu")
    assert set(os.listdir(Path.cwd())) == before


@pytest.mark.slow
def test_variants_share_one_compiled_binary(export):
    """Model Exchange and Co-Simulation FMUs of one model and FMI version carry the same binary
    (one compilation), FMI 2 and FMI 3 different ones."""
    def binary(path):
        with zipfile.ZipFile(path) as archive:
            return next(archive.read(n) for n in archive.namelist() if n.endswith(".so"))

    assert binary(export("plant", 2, "cs")) == binary(export("plant", 2, "me"))
    assert binary(export("plant", 2, "cs")) != binary(export("plant", 3, "cs"))
