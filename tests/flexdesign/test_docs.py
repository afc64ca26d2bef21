"""The README is a user guide: short, two Quickstart commands (the second is what CI runs), the
suite's time and its quick subset; docs/measurements.md is what the records regenerate."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def test_readme_is_a_short_guide_with_a_two_command_quickstart():
    assert len(README.splitlines()) <= 300
    quick = README.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", quick, re.S).group(1).strip().splitlines()
    assert block == ['pip install . && flexdesign reproduce',
                     'pip install -e ".[test]" && python -m pytest']
    # CI runs both, read from the README: the first on the wheel in a fresh venv, the second here
    for n, line in enumerate(block, 1):
        printed = subprocess.run(["bash", str(ROOT / ".ci" / "readme_command"), str(n)],
                                 capture_output=True, text=True, check=True).stdout.strip()
        assert printed == line
    assert "second=$(bash .ci/readme_command 2)" in (ROOT / ".ci" / "run").read_text()
    assert "bash .ci/quickstart" in (ROOT / ".ci" / "run").read_text()
    assert "first=$(bash .ci/readme_command 1)" in (ROOT / ".ci" / "quickstart").read_text()
    # the suite's time and the quick subset are stated, and the subset's marker exists
    assert re.search(r"takes about \d+ minutes", quick) and 'pytest -m "not slow"' in quick
    markers = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"][
        "ini_options"]["markers"]
    assert any(m.startswith("slow:") for m in markers)
    assert "compil" in quick                                    # the first run's compilation
    for heading in ("## Concepts", "## Commands", "## Writing a config", "## The FMUs",
                    "## Write your own controller", "## Where to read more"):
        assert heading in README, heading


def test_readme_links_resolve():
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        assert (ROOT / target).exists(), target


def test_committed_measurements_page_is_the_generated_one(tmp_path):
    out = tmp_path / "measurements.md"
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "measurements.py"), "--out",
                    str(out)], check=True, capture_output=True)
    assert out.read_text() == (ROOT / "docs" / "measurements.md").read_text()
