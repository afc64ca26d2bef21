"""What a new user hit on the command line (issue 18), each fixed: output paths checked before any
work, errors naming the option typed, the --resume line on Ctrl-C, nothing left behind by a failed
connection, verify's summary and exit status, one wording per option, --out under results/
(each command its own results/<command>, issue 24)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import flexdesign.backends
import flexdesign.batch
from flexdesign import cli
from flexdesign.cli import COMMANDS, main
from flexdesign.options import OUT_OPTIONAL

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SPEC = ('runs = 4\nseed = 2\n[plant.F_C]\ndistribution = "uniform"\nrelative = true\nlow = 0.9\n'
        'high = 1.1\n')


@pytest.fixture
def no_work(monkeypatch):
    """Every library call that does work fails the test if it is reached."""
    import flexdesign.analysis.report
    import flexdesign.analysis.robustness
    import flexdesign.analysis.tune
    import flexdesign.derivation.report
    import flexdesign.experiment
    import flexdesign.fmu.export
    import flexdesign.fmu.ssp

    def fail(*args, **kwargs):
        raise AssertionError("work started before the output path was checked")

    for module, name in ((flexdesign.experiment, "run_experiment"),
                         (flexdesign.derivation.report, "run_checks"),
                         (flexdesign.analysis.report, "write_analysis"),
                         (flexdesign.fmu.export, "export_kind"), (flexdesign.fmu.ssp, "export_ssp"),
                         (flexdesign.analysis.robustness, "run_robustness"),
                         (flexdesign.analysis.tune, "run_tune"), (flexdesign.batch, "make_backend")):
        monkeypatch.setattr(module, name, fail)


@pytest.mark.parametrize("argv", [
    ["reproduce"], ["verify"], ["analyze"], ["export-fmu", "--kind", "plant"], ["export-ssp"],
    ["robustness", "--uncertainty", str(EXAMPLES / "uncertainty.toml")], ["tune"]])
def test_an_unwritable_out_fails_before_any_work(argv, tmp_path, capsys, no_work):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    out = blocker / ("x.fmu" if "export-fmu" in argv else "x.ssp" if "export-ssp" in argv else "x")
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"flexdesign {argv[0]}: error: --out: cannot create {out}" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.parametrize("argv, message", [
    (["robustness", "--runs", "0"], "--runs: must be an integer >= 1, got 0"),
    (["robustness", "--duration", "-1"], "--duration: must be > 0, got -1"),
    (["robustness", "--max-failure-probability", "2"], "--max-failure-probability: must "
                                                       "satisfy 0 <= value <= 1, got 2"),
    (["tune", "--workers", "0"], "--workers: must be an integer >= 1, got 0"),
    (["tune", "--seed", "-1"], "--seed: must be an integer >= 0, got -1"),
    (["check", "--modes", "13"], "--modes: must be an integer >= 1 and <= 12, got 13"),
    (["check", "--min-phase-margin", "nan"], "--min-phase-margin: must not be NaN, got nan"),
    (["identify", "--data", "x.csv", "--estimate", "plant.F_C", "--restarts", "-1"],
     "--restarts: must be an integer >= 0, got -1"),
])
def test_a_bad_value_is_blamed_on_the_option_typed(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"flexdesign {argv[0]}: error: {message}" in err and "Traceback" not in err


def test_study_options_are_checked_naming_the_options(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    base = ["robustness", "--uncertainty", str(spec), "--out", str(tmp_path / "s")]
    cases = [
        (base + ["--backend", "processes"], "--backend processes: needs --workers N"),
        (base + ["--max-modes", "3"], "--max-modes: must be >= link.modes + 2 = 5"),
        (["tune", "--budget", "5", "--out", str(tmp_path / "t")],
         "--budget: must be >= the spec's population (10), got 5"),
        (["tune", "--max-modes", "2", "--out", str(tmp_path / "t")], "--max-modes: must be >= "
                                                                      "link.modes + 2 = 5"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.toml"]  # nothing written


def test_a_failed_scheduler_connection_leaves_nothing_behind(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(flexdesign.backends, "SCHEDULER_TIMEOUT_S", 1.0)  # not 10 s of waiting
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "study"
    assert main(["robustness", "--uncertainty", str(spec), "--scheduler", "tcp://127.0.0.1:9",
                 "--out", str(out)]) == 2
    assert "--scheduler: no Dask scheduler answered at tcp://127.0.0.1:9" in capsys.readouterr().err
    assert not out.exists()   # no study.json that --resume would then take for a study


def test_ctrl_c_prints_the_line_that_resumes_the_study(tmp_path, capsys, monkeypatch,
                                                       interrupted_study):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "study"
    real, calls = interrupted_study
    argv = ["robustness", "--uncertainty", str(spec), "--duration", "0.5", "--no-linear",
            "--chunk-size", "2", "--out", str(out)]
    assert main(argv) == 130
    err = capsys.readouterr().err
    line = re.search(r"interrupted; continue with: (flexdesign robustness --resume \S+)", err)
    assert line and line.group(1) == f"flexdesign robustness --resume {out}"
    monkeypatch.setattr(flexdesign.batch, "run_chunk", real)
    assert main(line.group(1).split()[1:]) == 0            # the printed command continues it
    assert "1 chunk(s) computed, 1 reused" in capsys.readouterr().out


def test_verify_reports_counts_and_fails_only_with_strict(tmp_path, capsys, monkeypatch):
    import flexdesign.derivation.report as report
    from flexdesign.derivation.result import CheckResult

    results = (CheckResult("a", (1,), "holds", "x", "x", None, ""),
               CheckResult("b", (2,), "holds-with-correction", "x", "y", "z", ""),
               CheckResult("c", (3,), "fails", "x", "y", "z", ""))
    monkeypatch.setattr(report, "run_checks", lambda **_: results)
    assert main(["verify", "--out", str(tmp_path)]) == 0          # findings on the paper
    assert "3 checks: 1 hold, 1 hold with correction, 1 fail" in capsys.readouterr().out
    assert main(["verify", "--out", str(tmp_path), "--strict"]) == 1
    assert "FAILED (--strict): 1 check(s) fail: c" in capsys.readouterr().out
    monkeypatch.setattr(report, "run_checks", lambda **_: results[:2])
    assert main(["verify", "--out", str(tmp_path), "--strict"]) == 0


def _parsers():
    parser = cli._build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices


def test_every_option_has_help_and_one_wording_everywhere():
    """An option with one help text (not one per command, issue 24) reads the same everywhere,
    up to the command's name and --out's and --duration's subject and default."""
    from flexdesign.options import OPTIONS

    helps: dict[str, set[str]] = {}
    for name, p in _parsers().items():
        assert "example:\n  flexdesign" in p.epilog, name
        for action in p._actions:
            if action.dest == "help":
                continue
            assert action.help and len(action.help) > 10, (name, action.dest)
            assert action.default in (None, False), (name, action.dest)   # the library decides
            if not isinstance(OPTIONS[action.dest]["help"], str):
                continue  # a text per command (tests/flexdesign/test_cli_folders_help.py)
            if action.dest == "out" and OUT_OPTIONAL in COMMANDS[name][3]:
                continue  # writes only when asked (check): its own wording, no default folder
            flag = action.option_strings[0] if action.option_strings else action.dest
            # --out and --duration name their subject and default; the rest is word for word
            text = re.sub(r"^output (folder|file) \(default \S+\)$", "output X (default Y)",
                          re.sub(r"^simulated time of .*, s \(", "simulated time of X, s (",
                                 action.help)).replace(f" {name} ", " CMD ")
            helps.setdefault(flag, set()).add(text)
    assert {flag for flag, texts in helps.items() if len(texts) > 1} == set()
    assert {"--config", "--duration", "--out", "--resume", "--workers"} <= set(helps)


def test_every_out_defaults_under_results():
    defaults = {}
    for name, p in _parsers().items():
        for action in p._actions:
            if action.dest == "out" and OUT_OPTIONAL not in COMMANDS[name][3]:
                defaults[name] = re.search(r"\(default (\S+)\)", action.help).group(1)
    assert defaults == {"reproduce": "results/reproduce", "verify": "results/verify",
                        "analyze": "results/analyze", "robustness": "results/robustness",
                        "tune": "results/tune", "export-fmu": "results/export-fmu/KIND.fmu",
                        "export-ssp": "results/export-ssp/closed-loop.ssp", "run": "results/run",
                        "compare": "results/compare", "excite": "results/excite",
                        "identify": "results/identify", "export-c": "results/export-c"}
