"""Bad input a new user gives the command line: exit 2, one message on stderr naming the key,
option or file and the rule, never a traceback (issue 24, part 3)."""

from __future__ import annotations

import json
import re
import socket
import zipfile
from pathlib import Path

import pytest

from flexdesign import backends, batch
from flexdesign.cli import main
from flexdesign.closedloop import structure_difference, structure_key
from flexdesign.errors import CalibrationError, ParameterError
from flexdesign.files import check_writable
from flexdesign.params import load_params, load_preset, read_toml

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: Commands whose --out is a folder, with the options they need to get as far as checking it.
FOLDER_OUT = {"reproduce": [], "run": [], "verify": [], "analyze": [], "tune": [], "compare": [],
              "robustness": ["--uncertainty", str(EXAMPLES / "uncertainty.toml")]}


def _bad_input(argv: list[str], capsys) -> str:
    """Run the command line; it must exit 2 with a message and no traceback: the message."""
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert "Traceback" not in captured.err and "Traceback" not in captured.out
    assert captured.err.strip(), "no message on stderr"
    return captured.err


def _write(path: Path, data: str | bytes) -> Path:
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


# -- 1. a link that takes the calibration beyond the floats -------------------------------------------

@pytest.mark.parametrize("command", [["check"], ["run"], ["modes"]])
def test_huge_thickness_is_refused_naming_the_key(command, tmp_path, capsys):
    config = _write(tmp_path / "x.toml", "[link]\nthickness = 1e300\n")
    err = _bad_input([*command, "--config", str(config), *(["--out", str(tmp_path / "o")]
                                                             if command == ["run"] else [])], capsys)
    assert "link.thickness: 1e+300 is too large" in err
    assert "must be a finite number > 0" in err
    assert "OverflowError" not in err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("link, key, word", [
    ({"thickness": 1e-300}, "link.thickness", "small"),
    ({"E": 1e300, "thickness": 1e10}, "link.E", "large"),
    ({"density": 1e-320}, "link.density", "small"),  # a tiny density: EI/(rho A) overflows
])
def test_strip_ratio_out_of_the_floats_names_the_key_that_takes_it_there(link, key, word):
    with pytest.raises(ParameterError, match=rf"^{key}: .* is too {word}: the strip's EI/\(rho A\)"):
        load_preset().with_overrides({"link": link})


@pytest.mark.parametrize("text, match", [
    ("[link]\nf_1 = 1e-300\nf_2 = 1e-299\n", r"link\.f_1, link\.f_2: must give a finite calibration"),
    ("[link]\nlength = 1e200\ntip_mass = 1e-300\n",
     r"link\.length, link\.tip_mass: must give a finite calibration"),
    ("[link]\nf_1 = 1.0\nf_2 = 2.0\n", r"link\.f_1, link\.f_2: frequency ratio f_2/f_1 = 2 is not "
                                        r"reachable"),
])
def test_calibration_beyond_the_floats_or_unreachable_exits_2(text, match, tmp_path, capsys):
    config = _write(tmp_path / "x.toml", text)
    err = _bad_input(["modes", "--config", str(config)], capsys)
    assert re.search(match, err), err


def test_calibration_error_is_a_parameter_error():
    assert issubclass(CalibrationError, ParameterError)


# -- 2. TOML files that are not UTF-8 ------------------------------------------------------------------

LATIN1 = "[plant]\nEI = 6.5  # Young's modulus \xe9\n".encode("latin-1")


def test_read_toml_names_the_file_and_utf8(tmp_path):
    path = _write(tmp_path / "latin.toml", LATIN1)
    with pytest.raises(ParameterError, match=r"^spec: .*latin\.toml is not UTF-8 text \(byte 0xe9 at "
                                             r"offset 36\)"):
        read_toml(path, what="spec")
    with pytest.raises(ParameterError, match=r"^spec: cannot read .*missing\.toml"):
        read_toml(tmp_path / "missing.toml", what="spec")
    assert read_toml(_write(tmp_path / "ok.toml", "[plant]\nEI = 6.5  # é\n"), what="spec") == {
        "plant": {"EI": 6.5}}


@pytest.mark.parametrize("argv, what", [
    (["modes", "--config", "{file}"], "config"),
    (["check", "--config", "{file}"], "config"),
    (["robustness", "--uncertainty", "{file}", "--out", "{out}"], "uncertainty"),
    (["tune", "--spec", "{file}", "--out", "{out}"], "tune spec"),
    (["compare", "--laws", "{file}", "--out", "{out}"], "--laws"),
])
def test_a_toml_input_that_is_not_utf8_exits_2_naming_the_file(argv, what, tmp_path, capsys):
    path = _write(tmp_path / "latin.toml", LATIN1)
    argv = [a.format(file=path, out=tmp_path / "out") for a in argv]
    err = _bad_input(argv, capsys)
    assert f"{what}: {path} is not UTF-8 text" in err
    assert "UnicodeDecodeError" not in err and len(err.strip().splitlines()) == 1


def test_a_tune_spec_naming_an_uncertainty_file_that_is_not_utf8(tmp_path):
    from flexdesign.analysis.errors import TuneSpecError
    from flexdesign.analysis.tune import load_tune_spec

    _write(tmp_path / "latin.toml", LATIN1)
    text = (Path(__file__).resolve().parents[2] / "analysis" / "tune_default.toml").read_text()
    text = text.split("\n[scenarios]\n")[0] + '\n[scenarios]\nuncertainty = "latin.toml"\n'
    spec = _write(tmp_path / "spec.toml", text)
    with pytest.raises(TuneSpecError, match=r"scenarios\.uncertainty: .*latin\.toml is not UTF-8 text"):
        load_tune_spec(spec, load_preset())


# -- 3. the Dask scheduler's address ------------------------------------------------------------------

@pytest.mark.parametrize("address", ["notanaddress", "tcp://host:port", "http://127.0.0.1:8786",
                                     "tcp://127.0.0.1:99999"])
def test_a_malformed_scheduler_address_exits_2_naming_the_form(address, tmp_path, capsys):
    err = _bad_input(["robustness", "--uncertainty", str(EXAMPLES / "uncertainty.toml"),
                      "--scheduler", address, "--out", str(tmp_path / "r")], capsys)
    assert "--scheduler: expected a Dask scheduler address tcp://host:port" in err
    assert repr(address) in err and "ValueError" not in err


def _closed_port() -> int:
    """A port of 127.0.0.1 nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_exits_2_saying_none_answered(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(backends, "SCHEDULER_TIMEOUT_S", 1.0)
    address = f"tcp://127.0.0.1:{_closed_port()}"
    err = _bad_input(["robustness", "--uncertainty", str(EXAMPLES / "uncertainty.toml"),
                      "--scheduler", address, "--out", str(tmp_path / "r")], capsys)
    assert f"--scheduler: no Dask scheduler answered at {address} within 1 s" in err


def test_the_library_checks_the_address_too():
    with pytest.raises(ParameterError, match="tcp://host:port"):
        batch.make_backend(scheduler="localhost")
    assert backends._scheduler_address("127.0.0.1:8786") == "127.0.0.1:8786"  # Dask's tcp default


# -- 4. validate-fmu on what is not a (whole) FMU ------------------------------------------------------

CUT = ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
       'modelName="flexdesign_closed_loop" guid="{0}">\n  <ModelVariables>\n    <ScalarVar')


def _fmu(path: Path, description: str, metadata: dict | None = None) -> Path:
    from flexdesign.fmu.export import METADATA_MEMBER

    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml", description)
        if metadata is not None:
            archive.writestr(METADATA_MEMBER, json.dumps(metadata))
    return path


@pytest.mark.parametrize("metadata", [None, {"kind": "closed-loop", "timing": "sampled",
                                             "interface": "cs", "fmi_version": 2}])
def test_a_cut_model_description_exits_2_naming_the_file(metadata, tmp_path, capsys):
    fmu = _fmu(tmp_path / "cut.fmu", CUT, metadata)
    err = _bad_input(["validate-fmu", str(fmu)], capsys)
    assert f"{fmu}: its modelDescription.xml is not well-formed XML" in err
    assert "ParseError" not in err


def test_validate_fmu_on_a_directory_or_a_missing_file(tmp_path, capsys):
    err = _bad_input(["validate-fmu", str(tmp_path)], capsys)
    assert f"'{tmp_path}' is a directory, not an FMU file" in err and "does not exist" not in err
    err = _bad_input(["validate-fmu", str(tmp_path / "missing.fmu")], capsys)
    assert f"FMU file '{tmp_path / 'missing.fmu'}' does not exist" in err


# -- 5. an output folder where no file can be made ----------------------------------------------------

@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="no /proc here (not Linux)")
def test_out_under_proc_names_the_real_reason(capsys):
    err = _bad_input(["reproduce", "--out", "/proc/x"], capsys)
    assert "--out: cannot create /proc/x: /proc is on the kernel's proc file system, which accepts " \
           "no new files" in err
    assert "No such file or directory" not in err
    with pytest.raises(ParameterError, match="sysfs file system, which accepts no new files"):
        check_writable("/sys/x", name="--out")


# -- 6. validate-fmu with a configuration of another structure -------------------------------------------

@pytest.mark.parametrize("text, difference", [
    ("[link]\nmodes = 4\n", "link.modes: 3 in the FMU, 4 in the configuration"),
    ('[friction]\nmodel = "lugre"\n', "friction.model: 'static' in the FMU, 'lugre' in the configuration"),
    ('[controller]\nlaw = "pd_strain"\n',
     "controller.law: 'adaptive' in the FMU, 'pd_strain' in the configuration"),
])
def test_another_structure_exits_2_naming_the_key_and_both_values(text, difference, tmp_path,
                                                                   capsys):
    """An FMU whose metadata records the preset's structure (what export-fmu writes), validated
    with a configuration of another one."""
    md = ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
          'modelName="flexdesign_closed_loop" guid="{0}"/>\n')
    meta = {"kind": "closed-loop", "timing": "sampled", "interface": "cs", "fmi_version": 2,
            "structure_key": json.loads(json.dumps(list(structure_key(load_preset()))))}
    fmu = _fmu(tmp_path / "loop.fmu", md, meta)
    config = _write(tmp_path / "c.toml", text)
    err = _bad_input(["validate-fmu", str(fmu), "--config", str(config)], capsys)
    assert "another structure than the configuration's" in err
    assert difference in err
    assert "[3, 'static'" not in err and "(3, 'static'" not in err  # no internal tuple
    assert "RK4 sub-steps" not in err  # a consequence of the key that differs, not said


def test_structure_difference_names_each_key():
    base = load_preset()
    key = json.loads(json.dumps(list(structure_key(base))))  # as an FMU's metadata holds it
    assert structure_difference(key, structure_key(base)) == []
    other = base.with_overrides({"sensors": {"ideal": True, "computation_delay": 1},
                                 "drive": {"tau_e": 1e-3}})
    assert structure_difference(key, structure_key(other), names=("here", "there")) == [
        "drive.tau_e: 0 (no lag) here, > 0 (a drive lag) there",
        "sensors.ideal: false here, true there",
        "sensors.computation_delay: 0 here, 1 there"]


@pytest.mark.slow
def test_a_real_export_validated_with_four_modes_exits_2(tmp_path, capsys):
    fmu = tmp_path / "loop.fmu"
    assert main(["export-fmu", "--kind", "closed-loop", "--duration", "1", "--out", str(fmu)]) == 0
    capsys.readouterr()
    config = _write(tmp_path / "c.toml", "[link]\nmodes = 4\n")
    err = _bad_input(["validate-fmu", str(fmu), "--config", str(config)], capsys)
    assert "link.modes: 3 in the FMU, 4 in the configuration" in err


# -- 7. --out: a file where a folder is wanted ------------------------------------------------------------

@pytest.mark.parametrize("command", sorted(FOLDER_OUT))
def test_out_that_is_a_file_is_refused_before_any_work(command, tmp_path, capsys, monkeypatch):
    import flexdesign.derivation.report as report

    def no_work(*args, **kwargs):
        raise AssertionError("the checks ran before --out was checked")

    monkeypatch.setattr(report, "run_checks", no_work)
    afile = _write(tmp_path / "afile", "x")
    err = _bad_input([command, *FOLDER_OUT[command], "--out", str(afile)], capsys)
    assert f"--out: {afile} exists and is not a folder: it is a file" in err
    assert afile.read_text() == "x"


@pytest.mark.parametrize("command, name", [("export-fmu", "x.fmu"), ("export-ssp", "x.ssp")])
def test_out_that_is_a_folder_is_refused_where_a_file_is_wanted(command, name, tmp_path, capsys):
    (tmp_path / name).mkdir()
    err = _bad_input([command, *(["--kind", "plant"] if command == "export-fmu" else []),
                      "--out", str(tmp_path / name)], capsys)
    assert f"--out: {tmp_path / name} is a folder, not a file" in err


# -- 8. a misspelt section -----------------------------------------------------------------------------

def test_a_misspelt_section_gets_a_suggestion(tmp_path, capsys):
    config = _write(tmp_path / "x.toml", "[controler]\nk = 1.0\n")
    err = _bad_input(["modes", "--config", str(config)], capsys)
    assert "[controler]: unknown section (did you mean [controller]?)" in err
    with pytest.raises(ParameterError, match=r"^link\.modez: unknown key \(did you mean 'modes'\?\)"):
        load_params(_write(tmp_path / "y.toml", "[link]\nmodez = 3\n"))


# -- 9. an unknown option: the subcommand's usage -------------------------------------------------------

def test_an_unknown_option_prints_the_subcommands_usage(capsys):
    err = _bad_input(["run", "--frobnicate"], capsys)
    assert err.startswith("usage: flexdesign run [-h]")
    assert "flexdesign run: error: unrecognized arguments: --frobnicate" in err
    assert "{reproduce,run" not in err  # not the top-level usage


# -- 10. the native binary is always shipped ------------------------------------------------------------

def test_the_native_platform_is_always_resolved(monkeypatch):
    from flexdesign.fmu import platforms

    monkeypatch.setattr(platforms, "compiler_command", lambda name: ["cc"])  # no compilers needed
    host = platforms.host_platform()
    other = next(n for n in platforms.PLATFORMS if n != host)
    assert platforms.resolve(other) == (host, other)
    assert platforms.resolve(f"{other},native") == (host, other)
    assert platforms.resolve("all")[0] == host


def test_the_platforms_help_says_the_native_binary_is_included(capsys):
    assert main(["export-fmu", "--help"]) == 0
    assert "machine's binary is always included" in " ".join(capsys.readouterr().out.split())


@pytest.mark.slow
def test_a_windows_export_still_validates_here(tmp_path, capsys):
    """``--platforms x86_64-windows`` ships this machine's binary too: validate-fmu runs it."""
    from flexdesign.fmu.platforms import PLATFORMS, host_platform

    fmu = tmp_path / "loop.fmu"
    assert main(["export-fmu", "--kind", "closed-loop", "--fmi-version", "2", "--platforms",
                 "x86_64-windows", "--duration", "1", "--out", str(fmu)]) == 0
    folders = {n.split("/")[1] for n in zipfile.ZipFile(fmu).namelist() if n.startswith("binaries/")}
    assert folders == {PLATFORMS[host_platform()].folder(2), "win64"}
    capsys.readouterr()
    assert main(["validate-fmu", str(fmu), "--duration", "1"]) == 0, capsys.readouterr()


def test_a_resume_with_another_value_of_an_option_exits_2_before_any_work(
        tmp_path, capsys, monkeypatch, interrupted_study):
    """A real robustness study interrupted at its second chunk, resumed by the command line (the
    study folder's own check is tests/flexdesign/test_study.py's): an option given again with
    another value, or one the study was started without, is refused naming it and the saved
    value, and leaves the folder as it was; given again with its saved value it resumes."""
    spec = _write(tmp_path / "spec.toml", 'runs = 2\nseed = 5\n[plant.F_C]\ndistribution = '
                  '"uniform"\nrelative = true\nlow = 0.9\nhigh = 1.1\n')
    out = tmp_path / "r"
    assert main(["robustness", "--uncertainty", str(spec), "--seed", "3", "--duration", "0.05",
                 "--no-linear", "--chunk-size", "1", "--out", str(out)]) == 130
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert "study.json" in before
    for argv, named in ((["--seed", "4"], r"--seed differ .*seed: saved 3; given 4"),
                        (["--duration", "0.1", "--seed", "3"],   # --seed as saved: not named
                         r"--resume: --duration differ .*\(duration: saved 0\.05; given 0\.1\)"),
                        (["--check-modes", "run"], r"--check-modes differ .*check_modes: not given")):
        err = _bad_input(["robustness", "--resume", str(out), *argv], capsys)
        assert re.search(named, err), err
        assert "start a new study" in err
        assert {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    real, _ = interrupted_study
    monkeypatch.setattr(batch, "run_chunk", real)
    assert main(["robustness", "--resume", str(out), "--seed", "3", "--duration", "0.05"]) == 0
    assert json.loads((out / "robustness.json").read_text())["runs"] == 2
