"""The suite's own rule for the quick subset: with ``FLEXDESIGN_QUICK_LIMIT_S`` set, a test not
marked slow that uses more CPU seconds than that fails the run; a test marked slow never does.

The suite's ``tests/conftest.py`` runs on a small suite in this process (pytester).
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).resolve().parent / "conftest.py"

#: Two tests burning 0.3 s of CPU each (process time, which the limit counts), one marked slow.
SUITE = '''
import time

import pytest


def _burn(seconds):
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_quick_but_burning():
    _burn(0.3)


@pytest.mark.slow
def test_slow_and_burning():
    _burn(0.3)


def test_idle():
    pass
'''


@pytest.fixture
def suite(pytester, monkeypatch):
    monkeypatch.delenv("FLEXDESIGN_STRICT", raising=False)   # no allowed_skips.txt here
    monkeypatch.delenv("FLEXDESIGN_QUICK_LIMIT_S", raising=False)
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")  # hypothesis & co.: 0.8 s a run
    pytester.makeconftest(CONFTEST.read_text(encoding="utf-8"))
    pytester.makeini("[pytest]\nmarkers =\n    slow: a slow test\n")
    pytester.makepyfile(test_burning=SUITE)
    return pytester


def _run(pytester, *args):
    # importlib mode: the copied conftest is not mistaken for the suite's own; a process of its
    # own: in this one, a child an earlier test left behind and reaped meanwhile would count as
    # the CPU time of a test of the inner run (measured: test_idle at 0.2 s in a full run)
    return pytester.runpytest_subprocess("-p", "no:cacheprovider", "--import-mode=importlib",
                                         *args)


def test_a_quick_test_above_the_limit_fails_the_run_and_a_slow_one_does_not(suite, monkeypatch):
    monkeypatch.setenv("FLEXDESIGN_QUICK_LIMIT_S", "0.1")
    result = _run(suite)
    result.assert_outcomes(passed=3)
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.stdout.fnmatch_lines([
        "*= quick tests (not marked slow) =*",
        "2 quick test(s) ran: * s wall (pytest's durations, setup + call + teardown), * s CPU *",
        "test_burning.py::test_quick_but_burning: 0.* s CPU, * s wall",
        "1 test(s) not marked slow used more than 0.1 s of CPU (FLEXDESIGN_QUICK_LIMIT_S): the run "
        "fails*",
    ])
    summary = result.stdout.str().split("quick tests (not marked slow)")[1]
    assert "test_slow_and_burning" not in summary and "test_idle" not in summary


def test_a_slow_test_above_the_limit_passes(suite, monkeypatch):
    monkeypatch.setenv("FLEXDESIGN_QUICK_LIMIT_S", "0.1")
    result = _run(suite, "-k", "slow or idle")
    result.assert_outcomes(passed=2)
    assert result.ret == pytest.ExitCode.OK
    result.stdout.fnmatch_lines([
        "1 quick test(s) ran: *",
        "every quick test within 0.1 s of CPU (FLEXDESIGN_QUICK_LIMIT_S); the most: "
        "test_burning.py::test_idle (*",
    ])


def test_without_the_limit_the_times_are_only_reported(suite):
    result = _run(suite, "-k", "quick")
    assert result.ret == pytest.ExitCode.OK
    result.stdout.fnmatch_lines(["1 quick test(s) ran: *",
                                 "no CPU limit per test (FLEXDESIGN_QUICK_LIMIT_S is not set)"])


@pytest.mark.parametrize("value", ["five", "0", "-1", "nan"])
def test_a_limit_that_is_not_a_positive_number_is_a_usage_error(suite, monkeypatch, value):
    monkeypatch.setenv("FLEXDESIGN_QUICK_LIMIT_S", value)
    result = _run(suite, "-k", "idle")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines([f"*FLEXDESIGN_QUICK_LIMIT_S='{value}': must be a number of "
                                 "seconds > 0"])
