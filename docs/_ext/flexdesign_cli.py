"""The command line guide, rendered from the command line's own parser.

``.. flexdesign-cli::`` renders the :mod:`flexdesign.cli` module docstring (the exit codes), then
what ``flexdesign --help`` prints and, a section each in the order of
:data:`flexdesign.cli.COMMANDS`, what ``flexdesign <command> --help`` prints: the page cannot
differ from the parser, nor miss a command.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterator

from docutils import nodes
from flexdesign_api import parsed
from sphinx.application import Sphinx
from sphinx.util.docutils import SphinxDirective

#: The width the help is formatted to (argparse reads ``COLUMNS``), the width of the page's code blocks.
WIDTH = 80


def commands() -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """``(name, parser)`` of every subcommand of ``flexdesign``, in the parser's order."""
    from flexdesign.cli import _build_parser

    parser = _build_parser()
    yield "", parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def help_text(parser: argparse.ArgumentParser) -> str:
    """What ``--help`` prints for ``parser``, at :data:`WIDTH` columns."""
    before = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(WIDTH)
    try:
        return parser.format_help()
    finally:
        if before is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = before


def cli_lines() -> list[str]:
    """The reST of the guide: the module docstring, then a section per command."""
    lines = [".. automodule:: flexdesign.cli", "   :no-members:", "   :no-index:", ""]
    for _name, parser in commands():
        title = f"``{parser.prog}``"
        lines += [title, "-" * len(title), ""]
        lines += [".. code-block:: text", ""]
        lines += [f"   {line}".rstrip() for line in help_text(parser).splitlines()] + [""]
    return lines


class CliDirective(SphinxDirective):
    def run(self) -> list[nodes.Node]:
        return parsed(self, cli_lines(), "<flexdesign --help>")


def setup(app: Sphinx) -> dict:
    app.add_directive("flexdesign-cli", CliDirective)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
