"""The wheel a user installs, built from the checkout's tracked files, and its unpacked layout.

The editable install maps ``flexdesign.analysis``, ``.fmu`` and ``.derivation`` onto folders beside
``flexdesign/``; only the wheel has them where a user's interpreter finds them (and where grimp,
which walks a package's folder, sees them).  ``tests/conftest.py`` turns these functions into the
session fixtures ``wheel`` and ``wheel_site``, so one session builds the wheel once.

Import as ``from wheelhouse import ...`` (``tests/conftest.py`` puts this folder on ``sys.path``).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

__all__ = ["ROOT", "can_build", "tracked", "build_wheel", "unpack"]

#: The checkout.
ROOT = Path(__file__).resolve().parents[1]


def can_build() -> bool:
    """True in a git checkout (the wheel is built from its tracked files)."""
    return shutil.which("git") is not None and (ROOT / ".git").exists()


def tracked() -> list[str]:
    """The checkout's tracked files, relative to its root."""
    return [n for n in subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                                      check=True).stdout.decode().split("\0") if n]


def build_wheel(src: Path, out: Path) -> Path:
    """Copy the tracked files into ``src``, build the wheel into ``out`` and return its path."""
    for name in tracked():
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--quiet", "-w", str(out), str(src)], check=True, capture_output=True)
    return next(out.glob("flexdesign-*.whl"))


def unpack(wheel: Path, site: Path) -> Path:
    """The wheel unpacked into ``site`` (a folder to put first on ``PYTHONPATH``)."""
    zipfile.ZipFile(wheel).extractall(site)
    return site
