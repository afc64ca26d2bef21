"""The layer order of docs/architecture.md holds: the import contracts of ``pyproject.toml``
(``[tool.importlinter]``) checked with import-linter on the installed layout, every module in a
layer, and a lower layer importing a higher one -- inside a function too -- breaks them.

The layout is the wheel's (fixture ``wheel_site``, tests/conftest.py): the editable install keeps
``flexdesign.analysis``, ``.fmu`` and ``.derivation`` in folders beside ``flexdesign/``, where
grimp, which walks the package's folder, does not look.  Each check runs in a subprocess from a
folder outside the checkout, with the unpacked wheel first on the path.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

from wheelhouse import ROOT

CONFIG = ROOT / "pyproject.toml"
_LINT = ("import sys; from importlinter.cli import lint_imports_command; "
         "sys.exit(lint_imports_command())")
#: Modules in no layer: package folders of the layout whose __init__ imports nothing.
_UNLAYERED = {"flexdesign", "flexdesign.analysis"}


def _run(site: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def _lint(site: Path, cwd: Path) -> subprocess.CompletedProcess:
    return _run(site, cwd, "-c", _LINT, str(CONFIG), "--no-cache")


def _layers() -> list[str]:
    """Every module of the main layers contract."""
    contracts = tomllib.loads(CONFIG.read_text())["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["type"] == "layers" and "containers" not in c)
    names = []
    for row in layers["layers"]:
        sep = "|" if "|" in row else ":"
        names += [n.strip().strip("()") for n in row.split(sep)]
    return names


def test_the_import_contracts_hold_on_the_installed_layout(wheel_site, tmp_path):
    proc = _lint(wheel_site, tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr  # the broken contracts and why
    assert "0 broken" in proc.stdout and "layers: a lower layer never imports" in proc.stdout


def test_every_module_is_in_a_layer(wheel_site, tmp_path):
    code = ("import grimp, json; g = grimp.build_graph('flexdesign'); print(json.dumps("
            "{m: sorted(g.find_modules_directly_imported_by(m)) for m in g.modules}))")
    proc = _run(wheel_site, tmp_path, "-c", code)
    assert proc.returncode == 0, proc.stderr
    graph = json.loads(proc.stdout)
    assert len(graph) > 70  # the four folders' modules, not the editable install's one folder
    layers = _layers()
    outside = {m for m in graph if not any(m == n or m.startswith(n + ".") for n in layers)}
    assert outside == _UNLAYERED, "modules in no layer of pyproject.toml: add them to one"
    assert all(graph[m] == [] for m in _UNLAYERED)


def test_a_lower_layer_importing_a_higher_one_inside_a_function_breaks_the_contract(
        wheel_site, tmp_path):
    site = tmp_path / "site"
    shutil.copytree(wheel_site, site)
    base = site / "flexdesign" / "controllers" / "base.py"
    base.write_text(base.read_text() + "\n\ndef _model(params):\n"
                    "    from ..closedloop import plant_system\n\n"
                    "    return plant_system(params)\n")
    proc = _lint(site, tmp_path)
    assert proc.returncode == 1
    assert "flexdesign.controllers is not allowed to import flexdesign.closedloop" in proc.stdout
    assert "flexdesign.controllers.base -> flexdesign.closedloop" in proc.stdout
