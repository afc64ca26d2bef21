"""Issue 24, parts 5 and 6: every command writes into its own ``results/<command>/`` (the default
defined once) and prints the paths it wrote the same way; each option's help speaks of the command
it is shown in; ``tune --budget`` states and enforces its minimum; ``analyze`` prints the verdict
it computed; a failed tune leaks no warnings and draws no empty panel; ``compare`` resumes like the
other studies."""

from __future__ import annotations

import json
import re
import socket
import warnings
from pathlib import Path
from types import SimpleNamespace

import pytest

import flexdesign.batch
from flexdesign import cli
from flexdesign import defaults as D
from flexdesign.cli import COMMANDS, main
from flexdesign.files import write_json
from flexdesign.options import OUT_OPTIONAL

#: Each command that writes, and where it writes unless --out says otherwise.
DEFAULT_OUT = {"reproduce": "results/reproduce", "run": "results/run", "verify": "results/verify",
               "analyze": "results/analyze", "robustness": "results/robustness",
               "tune": "results/tune", "compare": "results/compare",
               "export-fmu": "results/export-fmu/closed-loop.fmu",
               "export-ssp": "results/export-ssp/closed-loop.ssp", "excite": "results/excite",
               "identify": "results/identify", "export-c": "results/export-c"}
REQUIRED = {"export-fmu": ["--kind", "closed-loop"],
            "identify": ["--data", "rig.csv", "--estimate", "plant.F_C"]}
SPEC = ('runs = 4\nseed = 2\n[plant.F_C]\ndistribution = "uniform"\nrelative = true\nlow = 0.9\n'
        'high = 1.1\n')


def _parsers() -> dict:
    parser = cli._build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices


def _helps(command: str) -> dict[str, str]:
    """Flag -> help text, as ``flexdesign <command> --help`` shows them."""
    return {a.option_strings[0] if a.option_strings else a.dest: a.help
            for a in _parsers()[command]._actions if a.dest != "help"}


def _wrote(out: str) -> str:
    lines = [line for line in out.splitlines() if line.startswith("wrote ")]
    assert len(lines) == 1, out
    return lines[0]


# -- part 5: one folder per command -----------------------------------------------------------------

def test_each_command_writes_into_its_own_folder_by_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    writers = {name for name, row in COMMANDS.items()
               if any(entry.partition("=")[0] == "out" and entry != OUT_OPTIONAL for entry in row[3])}
    assert writers == set(DEFAULT_OUT)  # check writes a folder only when given --out
    for name in writers:
        args = cli._build_parser().parse_args([name, *REQUIRED.get(name, [])])
        assert cli._out(args) == Path(DEFAULT_OUT[name]), name
        assert Path(DEFAULT_OUT[name]).parts[:2] == (D.OUT_DIR, name)
        # the help quotes the same default (KIND for the option that names the file)
        shown = re.search(r"\(default (\S+)\)", _helps(name)["--out"]).group(1)
        assert shown == DEFAULT_OUT[name].replace("closed-loop.fmu", "KIND.fmu"), name
    plant = cli._build_parser().parse_args(["export-fmu", "--kind", "plant"])
    assert cli._out(plant) == Path("results/export-fmu/plant.fmu")
    assert list(tmp_path.iterdir()) == []       # checked writable, nothing created before the work


def test_the_default_folder_is_defined_once(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(D, "OUT_DIR", "elsewhere")
    for name, default in DEFAULT_OUT.items():
        args = cli._build_parser().parse_args([name, *REQUIRED.get(name, [])])
        assert cli._out(args) == Path("elsewhere", *Path(default).parts[1:]), name
        assert "(default elsewhere/" in _helps(name)["--out"]


def test_paths_are_shown_relative_to_the_current_folder_when_under_it(tmp_path, monkeypatch):
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    cwd = Path.cwd()
    assert cli._shown("results/tune/x.json") == "results/tune/x.json"
    assert cli._shown(cwd / "results" / "a.png") == "results/a.png"
    assert cli._shown("../there/a.png") == str(cwd.parent / "there" / "a.png")
    assert cli._shown(cwd.parent / "there") == str(cwd.parent / "there")


def test_verify_writes_into_results_verify_and_prints_what_it_wrote(tmp_path, monkeypatch, capsys):
    import flexdesign.derivation.report as report
    from flexdesign.derivation.result import CheckResult

    monkeypatch.setattr(report, "run_checks",
                        lambda **_: (CheckResult("a", (1,), "holds", "x", "x", None, ""),))
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    assert main(["verify"]) == 0
    assert _wrote(capsys.readouterr().out) == ("wrote results/verify/proof_report.md, "
                                               "results/verify/proof_report.json, "
                                               "results/verify/report.html")
    assert sorted(p.name for p in (here / "results" / "verify").iterdir()) == [
        "proof_report.json", "proof_report.md", "provenance.json", "report.html"]
    assert main(["verify", "--out", str(Path.cwd() / "mine")]) == 0     # absolute, under here
    assert _wrote(capsys.readouterr().out) == ("wrote mine/proof_report.md, mine/proof_report.json, "
                                               "mine/report.html")
    assert main(["verify", "--out", "../there"]) == 0                  # outside: absolute
    there = Path.cwd().parent / "there"
    assert _wrote(capsys.readouterr().out) == (f"wrote {there / 'proof_report.md'}, "
                                               f"{there / 'proof_report.json'}, {there / 'report.html'}")


def test_export_fmu_prints_the_fmu_and_the_files_written_with_it(tmp_path, monkeypatch, capsys):
    import flexdesign.fmu.export as export
    import flexdesign.fmu.validate as validate

    monkeypatch.chdir(tmp_path)

    def export_kind(kind, params, out, **_):
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(b"PK")
        for suffix in ("_ref.csv", "_ref.opt"):   # an FMU without inputs: no _in.csv
            out.with_name(out.stem + suffix).write_text("x")
        return out

    monkeypatch.setattr(export, "export_kind", export_kind)
    monkeypatch.setattr(validate, "describe_fmu", lambda path: "FMI 2.0 Co-Simulation, plant")
    assert main(["export-fmu", "--kind", "plant"]) == 0
    assert _wrote(capsys.readouterr().out) == (
        "wrote results/export-fmu/plant.fmu, results/export-fmu/plant_ref.csv, "
        "results/export-fmu/plant_ref.opt (FMI 2.0 Co-Simulation, plant)")


def test_a_law_file_is_kept_absolute_for_resume(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cwd = Path.cwd()
    assert cli._law_file_absolute("gains/tuned.toml+zvd") == f"{cwd / 'gains' / 'tuned.toml'}+zvd"
    assert cli._law_file_absolute("laws/pid.py:Pid") == f"{cwd / 'laws' / 'pid.py'}:Pid"
    assert cli._law_file_absolute("lqg+zv") == "lqg+zv"
    assert cli._law_file_absolute("pkg.module:Law") == "pkg.module:Law"


# -- part 6: each command's help speaks of that command -------------------------------------------

def test_no_help_names_an_option_its_command_lacks_or_speaks_to_another_command():
    for name, p in _parsers().items():
        flags = {s for a in p._actions for s in a.option_strings}
        for a in p._actions:
            for flag in re.findall(r"--[a-z][a-z-]*", a.help or ""):
                assert flag in flags, (name, a.dest, flag)
            for other in set(COMMANDS) - {name}:
                # a note addressed to another command, as in "(default 30; tune: the spec's)"
                assert not re.search(rf"[;(]\s*{re.escape(other)}:", a.help or ""), (name, a.dest)


def test_modes_help_does_not_mention_the_check(capsys):
    assert main(["modes", "--help"]) == 0
    assert "check" not in capsys.readouterr().out.lower()
    assert "converged in N" in _helps("check")["--modes"]     # what the check does without it


def test_compare_help_has_resume_and_speaks_of_compare(capsys):
    assert main(["compare", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--resume DIR" in text and "flexdesign compare --resume results/compare" in text
    helps = _helps("compare")
    assert "robustness" not in helps["--uncertainty"] and "every law" in helps["--uncertainty"]
    assert "compare" in helps["--resume"] and "robustness" not in helps["--resume"]
    assert "--resume" not in helps["--uncertainty"]
    assert "unless --resume" in _helps("robustness")["--uncertainty"]


@pytest.mark.parametrize("flag, key, default", [
    ("--min-phase-margin", "min_phase_margin_deg", D.MIN_PHASE_MARGIN_DEG),
    ("--min-gain-margin", "min_gain_margin_db", D.MIN_GAIN_MARGIN_DB),
    ("--delay-samples", "delay_samples", D.DELAY_SAMPLES),
    ("--max-modes", "max_modes", D.MAX_CHECK_MODES)])
def test_the_check_criteria_speak_of_the_command_they_are_shown_in(flag, key, default):
    texts = {name: _helps(name)[flag] for name in ("check", "robustness", "tune", "compare")}
    for name in ("check", "robustness", "compare"):
        assert "tune" not in texts[name] and "spec" not in texts[name], name
        assert texts[name].endswith(f"(default {default:g})"), name
    assert texts["tune"].endswith(f"(default: the spec's constraints.{key})")
    assert "each run's check" in texts["robustness"] and "every law's check" in texts["compare"]
    assert len(set(texts.values())) == 4


def test_tune_budget_states_its_minimum_and_refuses_less_at_parse_time(tmp_path, capsys):
    from flexdesign.analysis.tune import default_tune_spec
    from flexdesign.params import load_params

    text = _helps("tune")["--budget"]
    population = default_tune_spec(load_params()).population
    assert f">= {D.TUNE_MIN_POPULATION}" in text and f"{population} for the built-in spec" in text
    with pytest.raises(SystemExit) as stop:                          # argparse itself refuses it
        cli._build_parser().parse_args(["tune", "--budget", str(D.TUNE_MIN_POPULATION - 1)])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert (f"--budget: must be an integer >= {D.TUNE_MIN_POPULATION} (one CMA-ES generation: at "
            f"least the spec's population") in err
    # above that floor, the spec's own population: named before any work
    out = tmp_path / "t"
    assert main(["tune", "--budget", str(population - 1), "--out", str(out)]) == 2
    assert (f"--budget: must be >= the spec's population ({population}), got {population - 1}"
            in capsys.readouterr().err)
    assert not out.exists()


def test_the_minimum_population_is_what_cma_es_needs():
    import cma

    from flexdesign.analysis.errors import TuneSpecError
    from flexdesign.analysis.tune import default_tune_spec, parse_tune_spec
    from flexdesign.params import load_params

    with pytest.raises(ValueError):
        cma.CMAEvolutionStrategy([0.5] * 3, 0.25, {"popsize": D.TUNE_MIN_POPULATION - 1, "verbose": -9})
    es = cma.CMAEvolutionStrategy([0.5] * 3, 0.25, {"popsize": D.TUNE_MIN_POPULATION, "verbose": -9})
    xs = es.ask()
    es.tell(xs, [sum(x) for x in xs])
    base = load_params()
    data = {"variables": {"controller": {"k": {"low": 0.5, "high": 100.0}}},
            "objective": {"weights": {"dwell_error_max_rad": 1.0}}}
    assert parse_tune_spec(data | {"population": D.TUNE_MIN_POPULATION}, base).population == 2
    with pytest.raises(TuneSpecError, match="population"):
        parse_tune_spec(data | {"population": D.TUNE_MIN_POPULATION - 1}, base)
    assert default_tune_spec(base).population >= D.TUNE_MIN_POPULATION


# -- analyze prints its verdict ---------------------------------------------------------------------

@pytest.mark.parametrize("passed", [True, False])
def test_analyze_prints_the_check_verdict_it_wrote(passed, tmp_path, monkeypatch, capsys):
    import flexdesign.analysis.report as report

    problems = [] if passed else ["dwell, sampled loop: phase margin 2.2 deg < 30 deg",
                                  "dwell, sampled loop: gain margin 0.3 dB, |GM| < 6 dB"]

    from types import SimpleNamespace

    from flexdesign.analysis.check import CheckResult

    # what CheckResult.headline reads of a check
    check = SimpleNamespace(passed=passed, failures=tuple(problems), min_phase_margin_deg=30.0,
                            min_gain_margin_db=6.0, delay_samples=1, modes_used=6, converged=True)
    check.headline = lambda: CheckResult.headline(check)

    def write_analysis(params, out_dir, *, progress=None):
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "pole_map.png").write_bytes(b"png")
        path = write_json(out_dir / "analysis.json", {"plots": ["pole_map.png"]})
        return report.WrittenAnalysis(path, (out_dir / "pole_map.png",), check)

    monkeypatch.setattr(report, "write_analysis", write_analysis)
    monkeypatch.chdir(tmp_path)
    assert main(["analyze"]) == 0               # a report, like verify: exit 0 either way
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (f"check: {'PASS' if passed else 'FAIL'} at N = 6 assumed modes (converged; "
                        "phase margin >= 30 deg, gain margin >= 6 dB, 1-sample delay)")
    assert lines[1:-1] == [f"  - {p}" for p in problems]
    assert lines[-1] == ("wrote results/analyze/pole_map.png, results/analyze/analysis.json, "
                         "results/analyze/report.html")


@pytest.mark.slow
def test_analyze_of_the_paper_prints_the_failed_check_of_its_report(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["analyze"]) == 0
    out = capsys.readouterr().out
    check = json.loads((tmp_path / "results" / "analyze" / "analysis.json").read_text())["check"]
    assert check["passed"] is False and check["failures"]            # the paper's gains
    assert f"check: FAIL at N = {check['modes_used']} assumed modes (converged;" in out
    assert [line[4:] for line in out.splitlines() if line.startswith("  - ")] == check["failures"]
    assert "results/analyze/convergence.png" in _wrote(out)
    assert not (tmp_path / "results" / "figure3.png").exists()


# -- a failed tune ---------------------------------------------------------------------------------

def _tune_result(feasible: list[bool]):
    history = [{"index": i + 1, "feasible": f, "objective": 1.0 / (i + 1) if f else None,
                "tier": 0 if f else 2, "violation": 0.0 if f else 5.0 + i}
               for i, f in enumerate(feasible)]
    return SimpleNamespace(history=history, start={"objective": None, "feasible": False},
                           spec=SimpleNamespace(risk="worst", population=len(feasible), seed=1))


@pytest.mark.parametrize("feasible, panels", [
    ([False] * 4, ["constraint violation V"]),
    ([True] * 4, ["objective (worst case)"]),
    ([True, False, False, True], ["objective (worst case)", "constraint violation V"])])
def test_the_convergence_plot_draws_no_empty_panel(feasible, panels):
    import matplotlib.pyplot as plt

    from flexdesign.analysis.tune import convergence_plot

    with warnings.catch_warnings():
        warnings.simplefilter("error")          # e.g. "No artists with labels found to put in legend"
        fig = convergence_plot(_tune_result(feasible))
    try:
        assert [ax.get_ylabel() for ax in fig.axes] == panels
        assert all(ax.lines for ax in fig.axes)
        assert fig.axes[-1].get_xlabel() == "gain sets evaluated"
        assert ("no feasible candidate" in fig.axes[0].get_title()) is (not any(feasible))
    finally:
        plt.close(fig)


@pytest.mark.slow
def test_a_failed_tune_leaks_no_warnings_and_plots_what_it_has(tmp_path, monkeypatch, capfd):
    from flexdesign.analysis.tune import default_tune_spec
    from flexdesign.params import load_params

    budget = default_tune_spec(load_params()).population        # the minimum: one generation
    monkeypatch.chdir(tmp_path)
    busy = socket.socket()                      # Dask's default HTTP port taken, as by another study
    try:
        busy.bind(("127.0.0.1", 8787))
        busy.listen()
    except OSError:
        pass                                    # taken already
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code = main(["tune", "--budget", str(budget), "--min-phase-margin", "89",
                         "--workers", "2", "--out", "t"])
    finally:
        busy.close()
    out, err = capfd.readouterr()
    assert code == 1 and "FAILED: no candidate met every constraint" in out
    assert [f"{w.filename}: {w.message}" for w in caught
            if re.search(r"matplotlib|distributed|dask|tune\.py", w.filename)] == []
    assert "Warning" not in err and "warn" not in err.lower()
    assert _wrote(out) == ("wrote t/tune_report.json, t/uncertainty.toml, t/convergence.png, "
                           "t/report.html")
    assert not (tmp_path / "t" / "tuned.toml").exists()


# -- compare resumes ---------------------------------------------------------------------------------

@pytest.mark.slow
def test_compare_resumes_like_the_other_studies(tmp_path, monkeypatch, capsys, interrupted_study):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "cmp"
    real, calls = interrupted_study
    argv = ["compare", "--laws", "pd_strain", "--uncertainty", str(spec), "--duration", "0.5"]
    assert main([*argv, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    line = re.search(r"interrupted; continue with: (flexdesign compare --resume \S+)", err)
    assert line and line.group(1) == f"flexdesign compare --resume {out}"
    saved = json.loads((out / "study.json").read_text())
    assert saved["study"] == "compare" and saved["inputs"]["uncertainty"] == str(spec.resolve())
    assert not (out / "compare.json").exists()
    monkeypatch.setattr(flexdesign.batch, "run_chunk", real)
    assert main(["compare", "--resume", str(out), "--runs", "5"]) == 2     # not the same study
    assert "--runs differ from the interrupted study" in capsys.readouterr().err
    assert main(line.group(1).split()[1:]) == 0                             # the printed command
    assert "pd_strain: 3 chunk(s) computed, 1 reused" in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0              # uninterrupted
    assert "pd_strain: 4 chunk(s) computed, 0 reused" in capsys.readouterr().err
    resumed, whole = (json.loads((p / "compare.json").read_text()) for p in (out, tmp_path / "whole"))
    assert resumed == whole
    assert resumed["laws"][0]["runs"] == 4
