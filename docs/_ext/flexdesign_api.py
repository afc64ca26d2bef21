"""How the docstrings render on the site.

- ``.. flexdesign-modules:: PACKAGE`` renders every module of PACKAGE: its own docstring first
  (with the names it re-exports in ``__all__``, documented there, under their public name), then
  each module's, alphabetically, a section each with its public members.  The modules are found
  by importing the package, so a new module is in the reference without an edit here.
- ``.. flexdesign-docstrings:: MODULE ...`` renders the docstrings of the modules named, a
  section each with a link to its members in the API reference: the method pages, whose text is
  the module docstrings, written once.
- A name in a docstring is written as its module sees it (``:class:`Law``` in the module that
  defines ``Law``, ``:mod:`fmu``` for the subpackage), while the reference documents it where the
  user imports it (``flexdesign.controllers.Law``): a reference Sphinx cannot find is looked up in
  Python from the module it stands in, and linked to where that same object is documented (a
  dataclass's field, described in its class's Attributes section, links to its class).
- A ``|`` in a docstring is the text's own absolute value or norm (``|z| < 1``), never a reST
  substitution: it is escaped, except in literals, roles, doctests and literal blocks.
"""

from __future__ import annotations

import builtins
import importlib
import inspect
import pkgutil
import re

from docutils import nodes
from docutils.nodes import Element
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles


def modules_of(package: str) -> list[str]:
    """The modules of ``package``, alphabetically; a subpackage has a page of its own."""
    pkg = importlib.import_module(package)
    return sorted(f"{package}.{m.name}" for m in pkgutil.iter_modules(pkg.__path__) if not m.ispkg)


def reexported(package: str) -> list[str]:
    """The classes and functions of ``package.__all__``: its public interface, documented under the
    package's name.  Its data stay with the module that defines them, where their ``#:`` comment
    is (a package's ``__init__`` imports them: it has no comment to show)."""
    pkg = importlib.import_module(package)
    members = {n: getattr(pkg, n, None) for n in getattr(pkg, "__all__", ())}  # None: a module
    return [n for n, obj in members.items() if inspect.isclass(obj) or inspect.isfunction(obj)]


class ModulesDirective(SphinxDirective):
    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        package = self.arguments[0]
        public = reexported(package)
        lines = [f".. automodule:: {package}"]
        lines += [f"   :members: {', '.join(public)}", ""] if public else ["   :no-members:", ""]
        for name in modules_of(package):
            lines += [name, "-" * len(name), "", f".. automodule:: {name}", "   :members:"]
            lines += [f"   :exclude-members: {', '.join(public)}", ""] if public else [""]
        return parsed(self, lines, f"<modules of {package}>")


class DocstringsDirective(SphinxDirective):
    required_arguments = 1
    final_argument_whitespace = True

    def run(self) -> list[nodes.Node]:
        lines = []
        for name in self.arguments[0].split():
            title = f"``{name}``"
            lines += [title, "-" * len(title), "", f".. automodule:: {name}", "   :no-members:",
                      "   :no-index:", "", f"Its functions and classes: :mod:`{name}`.", ""]
        return parsed(self, lines, "<module docstrings>")


def parsed(directive: SphinxDirective, lines: list[str], source: str) -> list[nodes.Node]:
    """``lines`` of reST parsed where the directive stands, their section titles included."""
    node = nodes.section()
    node.document = directive.state.document
    nested_parse_with_titles(directive.state, StringList(lines, source=source), node)
    return node.children


#: What keeps its ``|`` as written: ``literal``, :role:`text`, `interpreted`.
_PROTECTED = re.compile(r"``.*?``|(?::[\w:.-]+:)?`[^`]*`")


def _escaped(line: str) -> str:
    out, last = [], 0
    for m in _PROTECTED.finditer(line):
        out += [line[last:m.start()].replace("|", r"\|"), m.group()]
        last = m.end()
    return "".join(out + [line[last:].replace("|", r"\|")])


def escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    """``autodoc-process-docstring``, after numpydoc: escape the text's ``|`` (module docstring)."""
    block = None  # indentation of the paragraph that opened a literal block, or None
    doctest = False
    for i, line in enumerate(lines):
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        if block is not None and stripped and indent <= block:
            block = None
        doctest = stripped.startswith(">>>") or (doctest and bool(stripped))
        if block is None and not doctest:
            lines[i] = _escaped(line)
        if block is None and stripped.endswith("::"):
            block = indent


def _resolved(dotted: str) -> object | None:
    """The Python object named ``dotted`` (a module, then attributes), or None."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except (ImportError, ValueError):  # ValueError: an empty name
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


_DOCUMENTED: dict[tuple[int, str], str] = {}  # of this process's objects: never pickled


def _documented(env) -> dict[tuple[int, str], str]:
    """(id of the object, its last name) -> the name it is documented under (the shortest)."""
    if not _DOCUMENTED:
        for name in sorted(env.get_domain("py").objects, key=len):
            obj = _resolved(name)
            if obj is not None:
                _DOCUMENTED.setdefault((id(obj), name.rpartition(".")[2]), name)
    return _DOCUMENTED


def resolve_as_python_does(app, env, node: Element, contnode: Element):
    """``missing-reference``: the documented name of the object the target names in Python (or,
    for an attribute Python cannot look up, such as a dataclass field, its class's)."""
    if node.get("refdomain") != "py" or hasattr(builtins, node["reftarget"].partition(".")[0]):
        return None  # str, float, None, ...: Python's own
    target, module = node["reftarget"], node.get("py:module") or ""
    klass = node.get("py:class") or ""
    home = getattr(_resolved(f"{module}.{klass}"), "__module__", module) if klass else module
    documented, objects = _documented(env), env.get_domain("py").objects
    found = []  # (name, type) candidates, the exact ones first
    for context in (f"{module}.{klass}", module, home, "flexdesign", ""):
        head, _, rest = f"{context}.{target}".strip(".").replace("..", ".").rpartition(".")
        for dotted, tail in ((f"{head}.{rest}".strip("."), ""), (head, rest)):  # the name, or its class's
            obj = _resolved(dotted) if dotted else None
            name = obj is not None and documented.get((id(obj), dotted.rpartition(".")[2]))
            if name:
                found.append((".".join(filter(None, (name, tail))), node["reftype"]))
                if tail and inspect.isclass(obj):  # a field described in its class's docstring
                    found.append((name, "class"))
    for name, reftype in sorted(found, key=lambda c: c[1] == "class" and node["reftype"] != "class"):
        if name in objects:
            return env.get_domain("py").resolve_xref(env, node["refdoc"], app.builder, reftype, name,
                                                     node, contnode)
    return None


def setup(app: Sphinx) -> dict:
    app.add_directive("flexdesign-modules", ModulesDirective)
    app.add_directive("flexdesign-docstrings", DocstringsDirective)
    app.connect("autodoc-process-docstring", escape_bars, priority=900)  # numpydoc's: 500
    app.connect("missing-reference", resolve_as_python_does)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
