"""Read the tables of an HTML page back (cell text, class and data-v), for the report tests."""

from __future__ import annotations

from html.parser import HTMLParser


class _Tables(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tables: list[dict] = []
        self._stack: list[dict] = []
        self._cell: dict | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self._stack.append({"id": a.get("id"), "class": a.get("class") or "", "rows": []})
        elif tag == "tr" and self._stack:
            self._stack[-1]["rows"].append([])
        elif tag in ("td", "th") and self._stack:
            self._cell = {"text": "", "class": a.get("class") or "", "v": a.get("data-v"), "title": a.get("title")}

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None and self._stack:
            self._cell["text"] = self._cell["text"].strip()
            self._stack[-1]["rows"][-1].append(self._cell)
            self._cell = None
        elif tag == "table" and self._stack:
            self.tables.append(self._stack.pop())

    def handle_data(self, data):
        if self._cell is not None:
            self._cell["text"] += data


def tables_of(page: str) -> list[dict]:
    """Every table: ``{"id", "class", "rows": [[{"text", "class", "v", "title"}, ...], ...]}``."""
    p = _Tables()
    p.feed(page)
    return p.tables


def table_by_header(page: str, first: str) -> dict:
    """The one table whose first header cell reads ``first``."""
    hits = [t for t in tables_of(page) if t["rows"] and t["rows"][0] and t["rows"][0][0]["text"] == first]
    assert len(hits) == 1, f"{len(hits)} tables start with {first!r}"
    return hits[0]


def row(table: dict, label: str) -> list[dict]:
    hits = [r for r in table["rows"] if r and r[0]["text"] == label]
    assert len(hits) == 1, f"{len(hits)} rows labelled {label!r}"
    return hits[0]
