"""What ``pyproject.toml`` cannot say: the layout's four top-level folders install under the one
import name ``flexdesign``, and their packages and data files are found, not listed.

Every folder with an ``__init__.py`` below ``flexdesign/``, ``derivation/``, ``analysis/`` and
``fmu/`` is a package (``flexdesign.analysis.<sub>`` for ``analysis/<sub>/``); every other file in a
package's folder tree (presets, specs, C sources) is its package data, except Python byte code and
build products.  A new module or data file therefore reaches the wheel without an edit here, and
``tests/flexdesign/test_packaging.py`` fails when a tracked file of these folders does not.
"""

from pathlib import Path

from setuptools import find_packages, setup

#: import name -> folder of the layout (one import name: generic names such as ``analysis`` and
#: ``fmu`` would collide with other distributions in a user's environment).
ROOTS = {"flexdesign": "flexdesign", "flexdesign.derivation": "derivation",
         "flexdesign.analysis": "analysis", "flexdesign.fmu": "fmu"}
#: Suffixes that are never package data: modules (installed as such), byte code, build products.
NOT_DATA = {".py", ".pyc", ".pyo", ".so", ".o", ".dll", ".dylib", ".fmu", ".tmp"}


def _packages() -> dict[str, Path]:
    """Every package name -> its folder."""
    found = {}
    for name, folder in ROOTS.items():
        found[name] = Path(folder)
        for sub in find_packages(folder):
            found[f"{name}.{sub}"] = Path(folder, *sub.split("."))
    return found


def _package_data(packages: dict[str, Path]) -> dict[str, list[str]]:
    """Package name -> its data files (paths relative to its folder); a file belongs to the
    innermost package whose folder holds it."""
    owner = {folder: name for name, folder in packages.items()}
    data: dict[str, list[str]] = {}
    for folder, name in owner.items():
        for path in sorted(folder.rglob("*")):
            parts = path.relative_to(folder).parts
            if (not path.is_file() or path.suffix in NOT_DATA or "__pycache__" in parts
                    or any(p.startswith(".") for p in parts)):
                continue
            if next(p for p in path.parents if p in owner) == folder:
                data.setdefault(name, []).append(path.relative_to(folder).as_posix())
    return data


PACKAGES = _packages()
setup(packages=sorted(PACKAGES), package_dir=ROOTS, package_data=_package_data(PACKAGES))
