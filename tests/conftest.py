"""Suite-wide rules: the regression pins' module on the path, the built wheel once per session,
and no silent skips in CI.

Strict mode (``FLEXDESIGN_STRICT=1``, set by ``.ci/run``): a test or a test module that is skipped
and is not declared in ``tests/allowed_skips.txt`` fails the run (exit status 1), with a list of
what was skipped and why.  Without it a skip is only reported (``-ra``), as pytest does.

The quick subset stays quick (``-m "not slow"``): every test not marked ``slow`` has its time
recorded -- the wall time of pytest's own durations (setup + call + teardown) and the CPU time of
the process over the same phases (user + system, with the waited-for child processes: robust to a
loaded machine, where the wall time is not).  The terminal summary gives their totals.  With
``FLEXDESIGN_QUICK_LIMIT_S`` set (``.ci/run``: 5), a test not marked ``slow`` that used more CPU
seconds than that fails the run (exit status 1), with the list of those tests and their times;
tests marked ``slow`` are never limited.

BLAS runs single-threaded in the tests and the processes they start, unless
``OPENBLAS_NUM_THREADS`` is set: the suite's matrices are small, and idle OpenBLAS threads spinning
between calls made the quick analysis tests four times slower (35 s of CPU against 8.5 s on a
loaded two-core machine, the wall time alike) and their CPU time a function of the load.
"""

from __future__ import annotations

import fnmatch
import os
import sys
from pathlib import Path

import pytest
from packaging.markers import Marker
from threadpoolctl import threadpool_limits

if "OPENBLAS_NUM_THREADS" not in os.environ:  # see the module docstring
    os.environ["OPENBLAS_NUM_THREADS"] = "1"  # the processes the tests start, BLAS loaded later
    threadpool_limits(limits=1, user_api="blas")  # the BLAS libraries loaded already

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    # pins.py (the labelled regression pins), wheelhouse.py, htmlparts.py, browser.py
    sys.path.insert(0, str(TESTS))

ALLOWED_SKIPS = TESTS / "allowed_skips.txt"
_SKIPPED: list[tuple[str, str]] = []

#: Environment variable of the quick subset's limit: CPU seconds a test not marked ``slow`` may use.
QUICK_LIMIT_ENV = "FLEXDESIGN_QUICK_LIMIT_S"
#: Per session: node id of each test not marked slow -> [wall s, CPU s] over setup+call+teardown.
_QUICK = pytest.StashKey[dict]()
_QUICK_LIMIT = pytest.StashKey["float | None"]()
#: Key of the quick-test times in a pytest-xdist worker's output to the controller.
_QUICK_OUTPUT = "flexdesign_quick_times"


@pytest.fixture(scope="session")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from the checkout's tracked files (once per session: ``wheelhouse``)."""
    import wheelhouse  # here, not at the top: tests/test_suite_rules.py runs this file alone

    if not wheelhouse.can_build():
        pytest.skip("needs the git checkout (the wheel is built from its tracked files)")
    return wheelhouse.build_wheel(tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel"))


@pytest.fixture(scope="session")
def wheel_site(wheel, tmp_path_factory) -> Path:
    """The wheel unpacked: the installed layout, to put first on ``PYTHONPATH``."""
    import wheelhouse

    return wheelhouse.unpack(wheel, tmp_path_factory.mktemp("site"))


@pytest.fixture
def interrupted_study(monkeypatch):
    """A study interrupted (Ctrl-C) at its second chunk: the batch engine's ``run_chunk`` patched;
    yields the real one (to restore before a resume) and the start of each chunk called."""
    import flexdesign.batch

    real, calls = flexdesign.batch.run_chunk, []

    def interrupted_at_the_second_chunk(task):
        calls.append(task.start)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(flexdesign.batch, "run_chunk", interrupted_at_the_second_chunk)
    return real, calls


def allowed_skips(path: Path = ALLOWED_SKIPS) -> list[str]:
    """The patterns of ``allowed_skips.txt`` whose environment marker holds here."""
    out = []
    for number, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        pattern, _, condition = (part.strip() for part in line.partition(";"))
        try:
            applies = Marker(condition).evaluate() if condition else True
        except Exception as exc:  # packaging's InvalidMarker and friends
            raise pytest.UsageError(f"{path.name}:{number}: {condition!r} is not a PEP 508 "
                                    f"environment marker ({exc})") from None
        if applies:
            out.append(pattern)
    return out


def disallowed(skipped: list[tuple[str, str]], patterns: list[str]) -> list[tuple[str, str]]:
    """The skips that match no pattern (a pattern matches a test id or the file it is in)."""
    return [(nodeid, why) for nodeid, why in skipped
            if not any(fnmatch.fnmatchcase(nodeid, p) or fnmatch.fnmatchcase(nodeid.split("::")[0], p)
                       for p in patterns)]


def _strict() -> bool:
    return os.environ.get("FLEXDESIGN_STRICT", "").strip() == "1"


def _reason(report) -> str:
    longrepr = report.longrepr
    text = str(longrepr[2]) if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)
    return text.removeprefix("Skipped: ")


def pytest_collectreport(report):
    if report.skipped:  # a module-level skip, e.g. pytest.importorskip
        _SKIPPED.append((report.nodeid, _reason(report)))


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail"):
        _SKIPPED.append((report.nodeid, _reason(report)))


def quick_limit(raw: str | None = None) -> float | None:
    """CPU seconds a test not marked ``slow`` may use: ``raw`` or ``$FLEXDESIGN_QUICK_LIMIT_S``;
    None (no limit) when unset or blank."""
    raw = os.environ.get(QUICK_LIMIT_ENV, "") if raw is None else raw
    if not raw.strip():
        return None
    try:
        limit = float(raw)
    except ValueError:
        limit = float("nan")
    if not 0 < limit < float("inf"):
        raise pytest.UsageError(f"{QUICK_LIMIT_ENV}={raw!r}: must be a number of seconds > 0")
    return limit


def over_quick_limit(times: dict[str, list[float]], limit: float | None
                     ) -> list[tuple[str, float, float]]:
    """(node id, wall s, CPU s) of the quick tests above ``limit`` CPU seconds, most CPU first."""
    if limit is None:
        return []
    return sorted(((nodeid, wall, cpu) for nodeid, (wall, cpu) in times.items() if cpu > limit),
                  key=lambda row: -row[2])


def _cpu_seconds() -> float:
    """CPU time of this process and of its waited-for children (all threads)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def pytest_configure(config):
    config.stash[_QUICK] = {}
    config.stash[_QUICK_LIMIT] = quick_limit()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    # setup + call + teardown of a test not marked slow (its fixtures' setup and teardown included)
    if item.get_closest_marker("slow") is not None:
        yield
        return
    times = item.config.stash[_QUICK].setdefault(item.nodeid, [0.0, 0.0])
    start = _cpu_seconds()
    yield
    times[1] += _cpu_seconds() - start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    times = item.config.stash[_QUICK].get(item.nodeid)
    if times is not None:
        times[0] += outcome.get_result().duration  # pytest's own duration of the phase


def _worker_output(config) -> dict | None:
    """Where a pytest-xdist worker hands its results to the controller (None: not a worker)."""
    return getattr(config, "workeroutput", None)


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    # pytest-xdist, in the controller: a worker's quick-test times join the session's
    times = getattr(node, "workeroutput", {}).get(_QUICK_OUTPUT, {})
    node.config.stash[_QUICK].update({nodeid: list(t) for nodeid, t in times.items()})


def pytest_sessionfinish(session, exitstatus):
    output = _worker_output(session.config)
    if output is not None:  # a worker: the controller judges skips (it sees every report) and times
        output[_QUICK_OUTPUT] = session.config.stash[_QUICK]
        return
    bad = disallowed(_SKIPPED, allowed_skips()) if _strict() else []
    session.config._flexdesign_bad_skips = bad
    over = over_quick_limit(session.config.stash[_QUICK], session.config.stash[_QUICK_LIMIT])
    if (bad or over) and exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    bad = getattr(config, "_flexdesign_bad_skips", [])
    if bad:
        terminalreporter.section("skipped tests CI must run (FLEXDESIGN_STRICT=1)", red=True)
        for nodeid, why in bad:
            terminalreporter.line(f"{nodeid}: {why}")
        terminalreporter.line(f"{len(bad)} skip(s) not declared in tests/{ALLOWED_SKIPS.name}: "
                              "the run fails", red=True)
    _quick_summary(terminalreporter, config)


def _quick_summary(terminalreporter, config) -> None:
    times, limit = config.stash[_QUICK], config.stash[_QUICK_LIMIT]
    if not times:
        return
    over = over_quick_limit(times, limit)
    terminalreporter.section("quick tests (not marked slow)", red=bool(over))
    wall, cpu = (sum(row[i] for row in times.values()) for i in (0, 1))
    terminalreporter.line(f"{len(times)} quick test(s) ran: {wall:.1f} s wall (pytest's durations, "
                          f"setup + call + teardown), {cpu:.1f} s CPU (process and waited-for "
                          "children)")
    if limit is None:
        terminalreporter.line(f"no CPU limit per test ({QUICK_LIMIT_ENV} is not set)")
        return
    for nodeid, w, c in over:
        terminalreporter.line(f"{nodeid}: {c:.2f} s CPU, {w:.2f} s wall")
    if over:
        terminalreporter.line(f"{len(over)} test(s) not marked slow used more than {limit:g} s of "
                              f"CPU ({QUICK_LIMIT_ENV}): the run fails; mark them "
                              "@pytest.mark.slow or make them cheaper", red=True)
        return
    nodeid, (w, c) = max(times.items(), key=lambda kv: kv[1][1])
    terminalreporter.line(f"every quick test within {limit:g} s of CPU ({QUICK_LIMIT_ENV}); "
                          f"the most: {nodeid} ({c:.2f} s CPU, {w:.2f} s wall)")
    waiting = sorted(((n, w) for n, (w, c) in times.items() if w > limit), key=lambda r: -r[1])
    if waiting:  # not failed: wall time counts waiting and the machine's load, CPU time does not
        terminalreporter.line(f"note: {len(waiting)} quick test(s) took more than {limit:g} s wall "
                              "but not CPU: " + ", ".join(f"{n} ({w:.1f} s)" for n, w in waiting))
