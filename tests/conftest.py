"""Suite-wide rules: the regression pins' module on the path, the built wheel once per session,
and no silent skips in CI.

Strict mode (``FLEXDESIGN_STRICT=1``, set by ``.ci/run``): a test or a test module that is skipped
and is not declared in ``tests/allowed_skips.txt`` fails the run (exit status 1), with a list of
what was skipped and why.  Without it a skip is only reported (``-ra``), as pytest does.
"""

from __future__ import annotations

import fnmatch
import os
import sys
from pathlib import Path

import pytest
from packaging.markers import Marker

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))  # pins.py (the labelled regression pins), wheelhouse.py

ALLOWED_SKIPS = TESTS / "allowed_skips.txt"
_SKIPPED: list[tuple[str, str]] = []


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


def pytest_sessionfinish(session, exitstatus):
    if not _strict():
        return
    bad = disallowed(_SKIPPED, allowed_skips())
    session.config._flexdesign_bad_skips = bad
    if bad and exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    bad = getattr(config, "_flexdesign_bad_skips", [])
    if bad:
        terminalreporter.section("skipped tests CI must run (FLEXDESIGN_STRICT=1)", red=True)
        for nodeid, why in bad:
            terminalreporter.line(f"{nodeid}: {why}")
        terminalreporter.line(f"{len(bad)} skip(s) not declared in tests/{ALLOWED_SKIPS.name}: "
                              "the run fails", red=True)
