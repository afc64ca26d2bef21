"""The wheel: one import name (``flexdesign`` and nothing else at the top level), and every module
and data file of the four source folders in it (found by setup.py, not listed)."""

import subprocess
import sys
import zipfile

import pytest
from wheelhouse import ROOT, tracked

pytestmark = pytest.mark.slow  # the quick subset is -m "not slow"

#: source folder -> where its files land in the wheel (the fixture ``wheel``: tests/conftest.py)
FOLDERS = {"flexdesign": "flexdesign", "derivation": "flexdesign/derivation",
           "analysis": "flexdesign/analysis", "fmu": "flexdesign/fmu"}


def test_wheel_has_one_top_level_name_and_the_package_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"flexdesign"}
    for member in ("flexdesign/presets/erfanian2009.toml", "flexdesign/analysis/tune_default.toml",
                   "flexdesign/fmu/c/fd_core.c", "flexdesign/derivation/report.py"):
        assert member in names


def test_every_tracked_file_of_the_source_folders_is_in_the_wheel(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"{FOLDERS[top]}/{rest}" for top, _, rest in (n.partition("/") for n in tracked())
                if top in FOLDERS and (ROOT / top / rest).is_file()}
    assert len(expected) > 60  # the modules of all four folders, not an empty listing
    assert sorted(expected - names) == []
    # the laws, the first thing every user runs, are there (a hand-kept list once lost them)
    assert {"flexdesign/controllers/adaptive.py", "flexdesign/controllers/lqg.py"} <= names


def test_installed_names_import_and_the_old_ones_do_not(wheel_site, tmp_path):
    site = wheel_site
    code = (
        "import importlib, sys\n"
        "import flexdesign.analysis.check, flexdesign.fmu.export, flexdesign.derivation.report\n"
        f"assert flexdesign.analysis.check.__file__.startswith({str(site)!r})\n"
        "for name in ('analysis', 'fmu', 'derivation'):\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except ImportError:\n"
        "        continue\n"
        "    sys.exit(f'{name} is importable')\n"
    )
    # run outside the checkout, with the unpacked wheel first on the path
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
