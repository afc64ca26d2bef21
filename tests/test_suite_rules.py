"""The suite's own rules: in strict mode (CI) an undeclared skip fails the run."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # runs pytest in subprocesses; the quick subset is -m "not slow"

TESTS = Path(__file__).resolve().parent

MINI = '''
import pytest

def test_runs():
    assert 1 + 1 == 2

def test_declared():
    pytest.skip("declared in allowed_skips.txt")

@pytest.mark.skipif(True, reason="an extra is missing")
def test_undeclared():
    pass
'''


def _run(folder: Path, strict: bool) -> subprocess.CompletedProcess:
    # the skip rules alone: neither CI's strict mode nor its CPU limit per quick test (whose
    # summary names the heaviest test) comes from the outer run
    env = {k: v for k, v in os.environ.items()
           if k not in ("FLEXDESIGN_STRICT", "FLEXDESIGN_QUICK_LIMIT_S")}
    if strict:
        env["FLEXDESIGN_STRICT"] = "1"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-p", "no:hypothesispytest", "-rs", str(folder)], cwd=folder, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture
def mini(tmp_path):
    shutil.copy(TESTS / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_mini.py").write_text(MINI)
    (tmp_path / "allowed_skips.txt").write_text(
        "# comment\ntest_mini.py::test_declared\n"
        'test_mini.py::test_undeclared ; sys_platform == "no-such-platform"  # not here\n')
    return tmp_path


def test_an_undeclared_skip_fails_only_in_strict_mode(mini):
    relaxed = _run(mini, strict=False)
    assert relaxed.returncode == 0, relaxed.stdout
    strict = _run(mini, strict=True)
    assert strict.returncode == 1, strict.stdout
    assert "test_mini.py::test_undeclared: an extra is missing" in strict.stdout
    assert "test_declared" not in strict.stdout.split("skipped tests CI must run")[1]
    assert "1 skip(s) not declared in tests/allowed_skips.txt" in strict.stdout


def test_declared_skips_pass_in_strict_mode(mini):
    (mini / "allowed_skips.txt").write_text("test_mini.py::test_declared\n"
                                            'test_mini.py::test_undeclared ; os_name == "'
                                            f'{os.name}"\n')
    done = _run(mini, strict=True)
    assert done.returncode == 0, done.stdout


def test_a_skipped_module_counts(mini):
    (mini / "test_extra.py").write_text('import pytest\npytest.importorskip("no_such_module_xyz")\n')
    (mini / "allowed_skips.txt").write_text("test_mini.py::test_*\n")
    done = _run(mini, strict=True)
    assert done.returncode == 1
    assert "test_extra.py: could not import 'no_such_module_xyz'" in done.stdout


def test_a_bad_marker_is_a_usage_error(tmp_path):
    from conftest import allowed_skips

    path = tmp_path / "allowed_skips.txt"
    path.write_text("test_mini.py ; platform_system ==\n")
    with pytest.raises(pytest.UsageError, match="allowed_skips.txt:1: .* is not a PEP 508"):
        allowed_skips(path)
    path.write_text('a.py ; os_name == "no-such-os"\nb.py\n# c.py\n')
    assert allowed_skips(path) == ["b.py"]


def test_the_suites_allowed_skips_parse_and_name_existing_files():
    lines = [line.split("#", 1)[0].strip() for line in
             (TESTS / "allowed_skips.txt").read_text().splitlines()]
    patterns = [line.partition(";")[0].strip() for line in lines if line]
    assert patterns
    root = TESTS.parent
    for pattern in patterns:
        assert list(root.glob(pattern.split("::")[0])), f"{pattern}: names no test file"
