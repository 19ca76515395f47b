"""The figures a report page shows, read back from its HTML without a browser.

The rows table's cells carry the key of the record they show (``data-key``), so a test can
compare them with the JSON the page was made from.
"""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path


class _Rows(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict[str, str]] = []
        self.options: list[str] = []
        self.survival: dict[str, dict[str, str]] = {}
        self._survival_row: dict[str, str] | None = None
        self._key: str | None = None
        self._in_option = False

    def handle_starttag(self, tag: str, attrs) -> None:
        a = dict(attrs)
        if tag == "tr" and "data-survival" in a:
            self.survival[a["data-survival"]] = self._survival_row = {}
        elif tag == "td" and self._survival_row is not None and "data-key" in a:
            self._key = a["data-key"]
            self._survival_row[self._key] = ""
        elif tag == "tr" and "data-row" in a:
            self.rows.append({})
        elif tag == "td" and self.rows and "data-key" in a and "data-estimate" not in a:
            self._key = a["data-key"]
            self.rows[-1][self._key] = ""
        elif tag == "option":
            self._in_option = True
            self.options.append("")

    def handle_endtag(self, tag: str) -> None:
        if tag == "td":
            self._key = None
        elif tag == "tr":
            self._survival_row = None
        elif tag == "option":
            self._in_option = False

    def handle_data(self, data: str) -> None:
        if self._key is not None and self._survival_row is not None:
            self._survival_row[self._key] += data
        elif self._key is not None:
            self.rows[-1][self._key] += data
        elif self._in_option:
            self.options[-1] += data


def page_rows(page: Path) -> tuple[list[dict[str, str]], list[str]]:
    """(the rows table: per row, key -> text shown; the titles of the scenes to choose)."""
    parser = _Rows()
    parser.feed(page.read_text())
    return parser.rows, parser.options


def page_survival(page: Path) -> dict[str, dict[str, str]]:
    """A robustness page's survival table: row name -> key -> text shown."""
    parser = _Rows()
    parser.feed(page.read_text())
    return parser.survival
