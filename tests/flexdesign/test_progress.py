"""No silent minutes: steps, progress lines off a terminal, the compile message, verify's progress
and a command's wall time (flexdesign.progress and its callers)."""

from __future__ import annotations

import re
import subprocess
import sys
import time

import casadi as ca
import numpy as np
import pytest

import flexdesign.derivation.report as report
from flexdesign import compile as fc
from flexdesign import progress
from flexdesign.cli import main
from flexdesign.derivation import controller
from flexdesign.params import load_preset


def _lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line]


def test_off_a_terminal_progress_is_a_line_per_quarter_and_quiet_unless_reporting(capsys,
                                                                                  monkeypatch):
    monkeypatch.setattr(progress, "LINE_INTERVAL_S", 0.0)
    with progress.Progress(8, unit="run", label="runs") as bar:    # from Python: quiet
        for _ in range(8):
            bar.update(1)
    assert capsys.readouterr().err == ""
    with progress.reporting(), progress.Progress(8, unit="run", label="runs") as bar:
        for i in range(8):
            bar.update(1, note=f"run {i}")
    lines = _lines(capsys.readouterr().err)
    assert [re.match(r"runs: (\d+) % \((\d)/8 runs\), [\d.]+ s; run (\d)$", line).groups()
            for line in lines] == [("25", "2", "1"), ("50", "4", "3"), ("75", "6", "5"),
                                   ("100", "8", "7")]
    assert not any(c in "".join(lines) for c in "\r\x1b|")         # no bar, no control codes


def test_line_every_gives_a_line_per_amount_of_work_off_a_terminal(capsys, monkeypatch):
    """Five generations of 3 gain sets of a budget of 30: a line each (a line per quarter of
    the budget would give two), and a step of no work is refused."""
    monkeypatch.setattr(progress, "LINE_INTERVAL_S", 0.0)
    with progress.reporting(), progress.Progress(30, unit="gain set", line_every=3) as bar:
        for g in range(1, 6):
            bar.update(3, note=f"generation {g}")
    lines = _lines(capsys.readouterr().err)
    assert [re.match(r"gain sets: \d+ % \((\d+)/30 gain sets\), [\d.]+ s; generation (\d)$",
                     line).groups() for line in lines] == [
        (str(3 * g), str(g)) for g in range(1, 6)]
    with pytest.raises(ValueError, match="line_every: must be > 0, got 0"):
        progress.Progress(30, unit="gain set", line_every=0)


def test_a_quarter_passed_too_soon_is_reported_by_a_later_update_and_the_end_always(capsys,
                                                                                  monkeypatch):
    monkeypatch.setattr(progress, "LINE_INTERVAL_S", 0.2)
    with progress.reporting(), progress.Progress(4, unit="check") as bar:
        bar.update(1)                  # 25 % at once: too soon after the start
        time.sleep(0.25)
        bar.update(0.5)                # the waiting mark is reported now
        bar.update(0.5)                # 50 %, but too soon after that line
        bar.update(2)                  # the end: always
    lines = _lines(capsys.readouterr().err)
    assert [line.split(",")[0] for line in lines] == ["checks: 38 % (1.5/4 checks)",
                                                      "checks: 100 % (4/4 checks)"]


def test_on_a_terminal_the_bar_stays(capsys, monkeypatch):
    monkeypatch.setattr(progress, "_isatty", lambda: True)
    with progress.reporting(), progress.Progress(4, unit="run", label="runs") as bar:
        bar.update(4)
    err = capsys.readouterr().err
    assert "runs: 100%" in err and "4/4" in err and "\r" in err    # tqdm's bar
    assert "100 % (4/4 runs)" not in err                           # not the plain line


def test_steps_say_what_runs_and_how_long_it_took(capsys, monkeypatch):
    with progress.step("quiet"):                                   # reporting off: nothing
        pass
    assert capsys.readouterr().err == ""
    with progress.reporting("flexdesign demo"):
        with progress.step("generating C", "model and tables"):
            with progress.step("compiling the binary") as s:
                time.sleep(0.05)
                s.outcome = "2 files"
        with pytest.raises(RuntimeError), progress.step("validating"):
            raise RuntimeError("the step fails")
        progress.note("binary for x86_64-linux: cached")
    lines = _lines(capsys.readouterr().err)
    assert lines[:3] == ["generating C (model and tables) ...", "  compiling the binary ...",
                         "  compiling the binary: 2 files, " + lines[2].rsplit(", ", 1)[1]]
    took = float(re.fullmatch(r"  compiling the binary: 2 files, ([\d.]+) s", lines[2]).group(1))
    assert took >= 0.05
    assert re.fullmatch(r"generating C: [\d.]+ s", lines[3])
    assert lines[4] == "validating ..." and re.fullmatch(r"validating: failed after [\d.]+ s",
                                                         lines[5])
    assert lines[6] == "binary for x86_64-linux: cached"
    assert re.fullmatch(r"flexdesign demo: done in [\d.]+ s \(from the call of the command\)",
                        lines[7]) and len(lines) == 8
    # on a terminal the time completes the step's line (unless something came between)
    monkeypatch.setattr(progress, "_isatty", lambda: True)
    with progress.reporting():
        with progress.step("packing"):
            pass
        with progress.step("outer"):
            progress.note("inner")
    assert re.fullmatch(r"packing \.\.\. [\d.]+ s\nouter \.\.\.\n  inner\nouter: [\d.]+ s\n",
                        capsys.readouterr().err)


def _tiny(name: str) -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function(name, [x], [ca.vertcat(ca.sin(x[0]) * x[1], x[0] ** 2)])


def test_a_compilation_is_announced_with_an_estimate_and_a_cache_hit_is_silent(
        monkeypatch, tmp_path, capsys):
    if fc.find_compiler() is None:
        pytest.skip("needs a C compiler")
    monkeypatch.setenv("FLEXDESIGN_CACHE", str(tmp_path / "quiet"))
    fc.compile_function(_tiny("fd_test_progress_quiet"))          # from Python: quiet
    assert capsys.readouterr().err == ""
    cache = tmp_path / "cache"
    monkeypatch.setenv("FLEXDESIGN_CACHE", str(cache))
    with progress.reporting():
        fun = fc.compile_function(_tiny("fd_test_progress"), what="a tiny function")
    lines = _lines(capsys.readouterr().err)
    assert len(lines) == 2
    assert re.fullmatch(r"compiling a tiny function \(first run for this model structure, "
                        rf"~\d+ s; cached in {re.escape(str(cache))}\) \.\.\.", lines[0])
    assert re.fullmatch(r"compiling a tiny function: [\d.]+ s", lines[1])
    assert fun.class_name() == "External" and list(cache.glob("fd_test_progress_*.so"))
    np.testing.assert_allclose(np.array(fun([0.5, 2.0])).ravel(), [2 * np.sin(0.5), 0.25])
    with progress.reporting("flexdesign demo"):                    # the same structure again
        fc.compile_function(_tiny("fd_test_progress"), what="a tiny function")
    lines = _lines(capsys.readouterr().err)                        # no compile line: the time only
    assert len(lines) == 1 and lines[0].startswith("flexdesign demo: done in ")


def test_the_estimate_is_the_rate_of_the_last_compilation(monkeypatch, tmp_path):
    monkeypatch.setenv("FLEXDESIGN_CACHE", str(tmp_path))
    assert fc.estimate_seconds(140_000) == pytest.approx(140_000 / fc.DEFAULT_COMPILE_RATE)
    fc.record_rate(10_000, 4.0)                                    # a loaded machine
    assert fc.estimate_seconds(50_000) == pytest.approx(20.0)
    assert progress.format_seconds(20.0, rough=True) == "~20 s"
    assert progress.format_seconds(150.0, rough=True) == "~2 min"


def _cheap_checks(monkeypatch, *extra):
    checks = (controller.check_assertion_1, controller.check_integral_limit, *extra)
    monkeypatch.setattr(report, "CHECKS", checks)
    return checks


def test_run_checks_reports_each_check_to_its_callback_only(monkeypatch, capsys):
    _cheap_checks(monkeypatch)
    calls = []
    results = report.run_checks(progress=lambda *a: calls.append(a))
    assert calls == [(0, 2, "controller.assertion_1"), (1, 2, "controller.integral_limit"),
                     (2, 2, "")]
    assert [r.id for r in results] == ["assertion_1", "integral_limit_15"]
    assert report.run_checks() == results and capsys.readouterr().err == ""


def test_verify_progress_lines_reach_stderr(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(progress, "LINE_INTERVAL_S", 0.0)
    _cheap_checks(monkeypatch)
    assert main(["verify", "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    lines = _lines(captured.err)
    assert re.fullmatch(r"checks: 50 % \(1/2 checks\), [\d.]+ s; running controller\."
                        r"integral_limit", lines[0])
    assert re.fullmatch(r"checks: 100 % \(2/2 checks\), [\d.]+ s", lines[1])
    assert lines[2].startswith("flexdesign verify: done in ") and len(lines) == 3
    assert "2 checks: 0 hold, 2 hold with correction" in captured.out   # the report: stdout


def _slow_check():
    time.sleep(0.3)
    return controller.check_assertion_1()


def _done_in(err: str) -> float:
    return float(re.search(r"done in ([\d.]+) s \(", err).group(1))


def test_the_wall_time_covers_the_command_files_included(monkeypatch, tmp_path, capsys):
    _cheap_checks(monkeypatch, _slow_check)
    real_write = report.write_report

    def slow_write(*args, **kwargs):
        time.sleep(0.4)                  # the files are part of the command
        return real_write(*args, **kwargs)

    monkeypatch.setattr(report, "write_report", slow_write)
    start = time.perf_counter()
    assert main(["verify", "--out", str(tmp_path)]) == 0
    took = time.perf_counter() - start
    err = capsys.readouterr().err
    assert "(from the call of the command)" in err
    assert 0.7 <= _done_in(err) <= took + 0.01


def test_the_wall_time_of_a_command_that_is_the_process_counts_from_its_start(tmp_path):
    """Run as the process (argv from sys.argv), the time counts from the interpreter's start:
    here a second spent before flexdesign is even imported."""
    code = ("import sys, time; time.sleep(1.0)\n"
            "import flexdesign.derivation.report as r, flexdesign.derivation.controller as c\n"
            "r.CHECKS = (c.check_assertion_1,)\n"
            f"sys.argv = ['flexdesign', 'verify', '--out', {str(tmp_path)!r}]\n"
            "from flexdesign.cli import main\n"
            "sys.exit(main())\n")
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    took = time.perf_counter() - start
    assert done.returncode == 0, done.stderr
    assert "(the whole command: interpreter start-up, imports, work and files)" in done.stderr
    assert 1.0 <= _done_in(done.stderr) <= took


def test_the_runs_summary_says_what_its_wall_time_covers():
    from flexdesign.experiment import ExperimentResult

    result = ExperimentResult(params=load_preset(), duration_s=30.0, runs={},
                              metrics={"controllers": {}, "wall_time_s": 1.5,
                                       "compile_time_s": 0.5})
    last = result.summary().splitlines()[-1]
    assert last == ("runs and metrics: wall time 1.50 s, of which 0.50 s building and compiling "
                    "loops (cached for later runs; start-up, plots and files not counted)")


@pytest.mark.slow
def test_export_fmu_reports_each_step_with_its_time(monkeypatch, tmp_path, capsys):
    from flexdesign.fmu.platforms import host_platform

    monkeypatch.setenv("FLEXDESIGN_CACHE", str(tmp_path / "cache"))     # the binary is compiled
    assert main(["export-fmu", "--kind", "plant", "--out", str(tmp_path / "p.fmu")]) == 0
    ends = [line for line in _lines(capsys.readouterr().err) if not line.endswith(" ...")]
    names = [re.fullmatch(r"\s*(.+?): (?:[\d.]+ s|done in .*)", line).group(1) for line in ends]
    assert names == ["building the model and its state nominals",
                     "simulating the reference output", "generating C and the model description",
                     f"compiling the binary for {host_platform()}", "packing p.fmu",
                     "validating the model description (FMPy)", "exporting the plant FMU",
                     "flexdesign export-fmu"]
