"""HTML of results: one Jinja2 environment and its templates, for the report pages of result
folders (:mod:`flexdesign.htmlreport`) and the ``_repr_html_`` of result objects in notebooks.

Both render the same templates (``flexdesign/templates``): a page is ``report.html.j2``, a notebook
cell ``repr.html.j2``; both draw their sections with the macros of ``macros.html.j2`` and the one
style sheet ``style.css``.  What they are given is plain data, built by the helpers here:

- :func:`section` -- a titled block: a verdict list, tables, figures, links, a note;
- :func:`table` -- a table of rows; :func:`json_tables` turns any JSON document (a result
  folder's ``*.json``) into key/value and record tables, so a field a writer adds shows up
  without a template edit;
- :func:`figure` -- an image embedded as a ``data:`` URI (PNG or SVG bytes, a file, or a
  matplotlib figure), with its alt text and caption: a page needs no other file and no network.

Everything is autoescaped: text from a result (a law's name, a config path) cannot inject markup.
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .cache import memoize

__all__ = ["Figure", "Section", "Table", "Verdict", "figure", "format_value", "json_tables",
           "render", "repr_html", "section", "table", "transposed"]

_MIME = {".png": "image/png", ".svg": "image/svg+xml"}
#: Longest list shown in full in a cell; a longer one shows its length, first and last values.
_LIST_CELL = 8


@dataclass(frozen=True)
class Verdict:
    """One verdict line: ``ok`` True (pass), False (fail) or None (a figure, no criterion)."""

    ok: bool | None
    text: str


@dataclass(frozen=True)
class Table:
    """A table: column names and rows of cells (already formatted text), with a caption."""

    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Figure:
    """An embedded image: its ``data:`` URI, alt text and caption."""

    src: str
    alt: str
    caption: str = ""


@dataclass(frozen=True)
class Section:
    """A titled block of a page or repr (see :func:`section`)."""

    title: str
    id: str
    verdicts: tuple[Verdict, ...] = ()
    tables: tuple[Table, ...] = ()
    figures: tuple[Figure, ...] = ()
    links: tuple[tuple[str, str], ...] = ()
    note: str = ""
    figures_beside: bool = field(default=False)


def section(title: str, *, id: str | None = None, verdicts: Iterable[Verdict] = (),
            tables: Iterable[Table] = (), figures: Iterable[Figure] = (),
            links: Iterable[tuple[str, str]] = (), note: str = "",
            figures_beside: bool = False) -> Section:
    """A section: ``id`` (the page anchor, default from the title), its verdicts first, then
    tables, figures (beside the tables with ``figures_beside``), links ``(href, text)``, a note."""
    anchor = id or "".join(c if c.isalnum() else "-" for c in title.lower()).strip("-")
    return Section(title, anchor, tuple(verdicts), tuple(tables), tuple(figures), tuple(links),
                   note, figures_beside)


def format_value(value: Any) -> str:
    """A JSON value as cell text: floats to 4 significant digits, ``none`` for null, booleans as
    yes/no, short lists inline, long ones as their length with the first and last value."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        if len(value) <= _LIST_CELL and all(not isinstance(v, (dict, list)) for v in value):
            return ", ".join(format_value(v) for v in value)
        if value and all(not isinstance(v, (dict, list)) for v in value):
            return (f"{len(value)} values: {format_value(value[0])} ... "
                    f"{format_value(value[-1])}")
        return f"{len(value)} entries"
    if isinstance(value, Mapping):
        return ", ".join(f"{k} {format_value(v)}" for k, v in value.items())
    return str(value)


def table(rows: Iterable[Mapping[str, Any]] | Mapping[str, Any], *, caption: str = "",
          columns: Sequence[str] | None = None) -> Table:
    """A table from records (one dict per row; the columns are the union of their keys, in
    order, unless given) or from one mapping (a key/value table)."""
    if isinstance(rows, Mapping):
        return Table(("key", "value"), tuple((str(k), format_value(v)) for k, v in rows.items()),
                     caption)
    rows = list(rows)
    cols = list(columns or {})
    if columns is None:
        for r in rows:
            cols += [k for k in r if k not in cols]
    return Table(tuple(cols), tuple(tuple(format_value(r.get(c)) for c in cols) for r in rows),
                 caption)


def transposed(rows: Sequence[Mapping[str, Any]], *, by: str, caption: str = "") -> Table:
    """Records side by side: one column per record (headed by its field ``by``), one row per
    other field (the union of their keys, in order): several laws' rows, compared."""
    fields: list[str] = []
    for r in rows:
        fields += [k for k in r if k != by and k not in fields]
    return Table(("", *(format_value(r.get(by)) for r in rows)),
                 tuple((f, *(format_value(r.get(f)) for r in rows)) for f in fields), caption)


def _records(value: Any) -> bool:
    return (isinstance(value, list) and bool(value)
            and all(isinstance(v, Mapping) for v in value))


def _matrix(value: Mapping) -> bool:
    """A dict of dicts of scalars (a metric table by controller, say): one row per outer key."""
    return bool(value) and all(isinstance(v, Mapping) and v and all(
        not isinstance(x, (Mapping, list)) or not _nested(x) for x in v.values())
        for v in value.values())


def _nested(value: Any) -> bool:
    return isinstance(value, Mapping) or _records(value)


def json_tables(doc: Mapping[str, Any], *, name: str = "", skip: Iterable[str] = ()) -> list[Table]:
    """Tables of a JSON document, generically: its scalar (and short-list) fields as one key/value
    table, each list of records as a record table, each dict of dicts as a table with a row per
    key, and any other nested dict recursively (its caption the dotted path).  ``skip``: the
    top-level keys left out (shown elsewhere)."""
    skipped = set(skip)
    scalars = {k: v for k, v in doc.items() if k not in skipped and not _nested(v)}
    out = [table(scalars, caption=name or "values")] if scalars else []
    for key, value in doc.items():
        if key in skipped or not _nested(value):
            continue
        path = f"{name}.{key}" if name else key
        if _records(value):
            out.append(table(value, caption=path))
        elif _matrix(value):
            out.append(table([{"": k, **v} for k, v in value.items()], caption=path))
        else:
            out += json_tables(value, name=path)
    return out


def figure(source: bytes | str | Path | Any, *, alt: str, caption: str = "",
           kind: str = "png", dpi: int = 80) -> Figure:
    """An embedded figure from PNG/SVG bytes (``kind``), a ``.png``/``.svg`` file, or a matplotlib
    figure (drawn as PNG at ``dpi``, then closed)."""
    if not alt.strip():
        raise ValueError("figure: alt text must not be empty (it is what a reader without the "
                         "image gets)")
    if isinstance(source, (str, Path)):
        path = Path(source)
        kind = path.suffix.lower().lstrip(".")
        data = path.read_bytes()
    elif isinstance(source, bytes):
        data = source
    else:  # a matplotlib figure
        import matplotlib.pyplot as plt

        buf = io.BytesIO()
        source.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
        plt.close(source)
        data, kind = buf.getvalue(), "png"
    mime = _MIME.get(f".{kind}")
    if mime is None:
        raise ValueError(f"figure: kind must be png or svg, got {kind!r}")
    return Figure(f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}", alt, caption)


@memoize("htmlview.environment", holds="the Jinja2 environment of the package's templates", maxsize=1)
def _environment():
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("flexdesign", "templates"),
                             autoescape=True, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    env.filters["value"] = format_value
    return env


def render(template: str, **context: Any) -> str:
    """Render one of the package's templates (``report.html.j2``, ``repr.html.j2``) with
    ``context``; the style sheet is passed in as ``css``."""
    import markupsafe

    env = _environment()
    css = markupsafe.Markup(env.loader.get_source(env, "style.css")[0])  # ours, not a result's
    return env.get_template(template).render(css=css, **context)


def repr_html(title: str, sections: Sequence[Section]) -> str:
    """The HTML of a result in a notebook cell: ``title``, then ``sections`` (the verdict first)."""
    return render("repr.html.j2", title=title, sections=list(sections))
