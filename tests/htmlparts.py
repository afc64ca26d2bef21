"""What a test reads of a report page or a notebook repr: its verdicts, tables, images, sections.

Import as ``from htmlparts import Html`` (``tests/conftest.py`` puts this folder on ``sys.path``).
"""

from __future__ import annotations

from html.parser import HTMLParser


class Html(HTMLParser):
    """The parts of an HTML text, in document order.

    ``verdicts``: ``(class, text)`` per verdict line (class ``pass``, ``fail`` or ``info``, the
    text without its badge); ``tables``: per table its caption, header and rows of cell texts;
    ``images``: ``(src, alt)``; ``sections``: the ids of ``<section>`` elements; ``order``: the
    first tag of each kind seen (``verdicts``, ``table``, ``img``) in the order they came.
    """

    def __init__(self, text: str) -> None:
        super().__init__()
        self.verdicts: list[tuple[str, str]] = []
        self.tables: list[dict] = []
        self.images: list[tuple[str, str]] = []
        self.sections: list[str] = []
        self.order: list[str] = []
        self._li: list | None = None
        self._badge = False
        self._cell: list[str] | None = None
        self._caption: list[str] | None = None
        self._in_verdicts = False
        self.feed(text)
        self.close()

    def _first(self, kind: str) -> None:
        if kind not in self.order:
            self.order.append(kind)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "ul" and a.get("class") == "verdicts":
            self._in_verdicts = True
            self._first("verdicts")
        elif tag == "li" and self._in_verdicts:
            self._li = [a.get("class", ""), []]
        elif tag == "span" and a.get("class") == "badge":
            self._badge = True
        elif tag == "table":
            self._first("table")
            self.tables.append({"caption": "", "header": [], "rows": []})
        elif tag == "caption":
            self._caption = []
        elif tag == "tr" and self.tables:
            self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "img":
            self._first("img")
            self.images.append((a.get("src", ""), a.get("alt", "")))
        elif tag == "section":
            self.sections.append(a.get("id", ""))

    def handle_endtag(self, tag):
        if tag == "ul" and self._in_verdicts:
            self._in_verdicts = False
        elif tag == "li" and self._li is not None:
            self.verdicts.append((self._li[0], "".join(self._li[1]).strip()))
            self._li = None
        elif tag == "span":
            self._badge = False
        elif tag == "caption" and self._caption is not None:
            self.tables[-1]["caption"] = "".join(self._caption).strip()
            self._caption = None
        elif tag in ("td", "th") and self._cell is not None:
            row = self.tables[-1]["rows"][-1]
            row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "thead" and self.tables and self.tables[-1]["rows"]:
            self.tables[-1]["header"] = self.tables[-1]["rows"].pop()

    def handle_data(self, data):
        if self._li is not None and not self._badge:
            self._li[1].append(data)
        if self._cell is not None:
            self._cell.append(data)
        if self._caption is not None:
            self._caption.append(data)

    def table(self, caption: str = "", *, column: str | None = None) -> dict:
        """The first table whose caption starts with ``caption`` (or that has ``column``)."""
        for t in self.tables:
            if t["caption"].startswith(caption) and (column is None or column in t["header"]):
                return t
        raise AssertionError(f"no table captioned {caption!r} with column {column!r}: "
                             f"{[(t['caption'], t['header']) for t in self.tables]}")

    def records(self, caption: str = "", *, column: str | None = None) -> list[dict[str, str]]:
        """The rows of :meth:`table` as dicts by column name."""
        t = self.table(caption, column=column)
        return [dict(zip(t["header"], row, strict=True)) for row in t["rows"]]
