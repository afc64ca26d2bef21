"""The documentation site's command line guide (docs/cli.rst) is rendered from the parser: built
alone with the site's own extension, it shows every command of :data:`flexdesign.cli.COMMANDS`
with what its ``--help`` prints, so the guide and the command line cannot drift apart."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture(scope="module")
def cli_page(tmp_path_factory) -> str:
    """docs/cli.rst built as text, alone, with the site's extensions; the warnings as errors."""
    from sphinx.cmd.build import build_main

    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("out")
    shutil.copy(DOCS / "cli.rst", src / "index.rst")
    (src / "conf.py").write_text(
        f"import sys\nsys.path.insert(0, {str(DOCS / '_ext')!r})\n"
        "extensions = ['sphinx.ext.autodoc', 'numpydoc', 'flexdesign_cli']\n")
    path = list(sys.path)
    try:
        assert build_main(["-q", "-W", "-b", "text", str(src), str(out)]) == 0
    finally:  # conf.py put docs/_ext on the path and the extensions were imported from it
        sys.path[:] = path
        for name in ("flexdesign_cli", "flexdesign_api"):
            sys.modules.pop(name, None)
    return (out / "index.txt").read_text()


def test_the_cli_page_shows_every_command_and_its_help(cli_page):
    from flexdesign.cli import COMMANDS, _build_parser

    parser = _build_parser()
    assert "usage: flexdesign [-h]" in cli_page                 # the top-level help
    for name, (_, _help, example, _options) in COMMANDS.items():
        assert f'"flexdesign {name}"\n===' in cli_page, name    # its section's title
        assert f"usage: flexdesign {name} [-h]" in cli_page, name
        assert example.splitlines()[0] in cli_page, name
    # every option of every command, as the parser has it
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        for action in p._actions:
            for flag in action.option_strings:
                assert flag in cli_page, (name, flag)
    assert set(sub.choices) == set(COMMANDS)
    # one section per command, and the module docstring's exit codes
    assert cli_page.count("usage: flexdesign ") == len(COMMANDS) + 1
    assert "Exit codes" in cli_page


def _extension(name: str):
    """A module of docs/_ext, imported from its file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, DOCS / "_ext" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_bar_in_a_docstring_is_text_except_in_literals():
    api = _extension("flexdesign_api")
    lines = ["stable while |z| < 1 (``a|b`` kept, :math:`|x|` kept)", "", "Example::", "",
             "    |a| literal", "", ">>> x | y", "", "back to |text|"]
    api.escape_bars(None, "module", "m", None, {}, lines)
    assert lines[0] == r"stable while \|z\| < 1 (``a|b`` kept, :math:`|x|` kept)"
    assert lines[4] == "    |a| literal" and lines[6] == ">>> x | y"
    assert lines[8] == r"back to \|text\|"      # a doctest block ends at a blank line


def test_a_package_page_documents_its_classes_and_functions_not_its_data():
    api = _extension("flexdesign_api")
    public = api.reexported("flexdesign.controllers")
    assert "Law" in public and "check_law" in public
    assert "INPUTS" not in public and "LAWS" not in public   # data: with their #: comment
    assert "flexdesign.controllers.base" in api.modules_of("flexdesign.controllers")


def test_ci_builds_the_whole_site_with_warnings_as_errors():
    ci = (DOCS.parent / ".ci" / "run").read_text()
    assert "python3 -m sphinx -W --keep-going -q -b html docs " in ci
    assert ci.index("-m sphinx") < ci.index("second=$(bash .ci/readme_command 2)")  # before the tests
    for page in ("tutorial", "cli", "architecture", "api/index", "methods/check", "methods/tuning",
                 "methods/robustness", "methods/fmus"):
        assert page in (DOCS / "index.md").read_text(), page       # in the site's table of contents
