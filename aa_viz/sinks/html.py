"""Self-contained HTML for the report: tables from DataFrames, figures embedded as base64 PNG,
sections with notes. Pure string building; `gallery/build_report.py` decides what goes in."""

from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

CSS = (
    "\n"
    "body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;"
    "margin:2rem auto;\n"
    "padding:0 1rem;color:#222;line-height:1.45}\n"
    "h1{font-size:1.6rem}h2{border-bottom:1px solid #ddd;padding-bottom:.2rem;margin-top:2.2rem}\n"
    "table{border-collapse:collapse;margin:.6rem 0 1rem;font-size:.85rem}\n"
    "th,td{border:1px solid #ddd;padding:.25rem .5rem;text-align:right}th{background:#f4f4f4}\n"
    "td.s,th.s{text-align:left}.paper{background:#fff8e6}figure{margin:1rem 0}\n"
    "figcaption{font-size:.85rem;color:#555}img{max-width:100%}.note{font-size:.85rem;color:#555}\n"
    ".missing{color:#a33}pre{background:#f6f6f6;padding:.6rem;overflow:auto;font-size:.75rem;"
    "max-height:30rem}\n"
    "nav a{margin-right:.8rem}\n"
)


def _cell(value: Any) -> tuple[str, str]:
    if value is None:
        return "–", ""
    if isinstance(value, float):
        text = f"{value:.4g}" if abs(value) < 1e5 else f"{value:,.0f}"
        return text, ""
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}", ""
    return html.escape(str(value)), "s"


def table_html(frame: pl.DataFrame, max_rows: int = 60) -> str:
    """An HTML table of `frame` (first max_rows rows); columns named paper_* are highlighted."""
    head = "".join(
        f'<th class="{"paper" if c.startswith("paper") else ""}">{html.escape(c)}</th>'
        for c in frame.columns
    )
    rows = []
    for row in frame.head(max_rows).iter_rows():
        cells = []
        for name, value in zip(frame.columns, row, strict=True):
            text, cls = _cell(value)
            cls = f"{cls} paper".strip() if name.startswith("paper") else cls
            cells.append(f'<td class="{cls}">{text}</td>')
        rows.append("<tr>" + "".join(cells) + "</tr>")
    more = (
        f'<p class="note">{frame.height - max_rows} more rows in the Parquet file.</p>'
        if frame.height > max_rows
        else ""
    )
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>{more}"


def image_html(path: Path, caption: str) -> str:
    """A figure with the PNG at `path` embedded as base64."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


@dataclass
class Section:
    """One report section: an id, a title, and HTML parts in order."""

    id: str
    title: str
    parts: list[str] = field(default_factory=list)

    def text(self, text: str, cls: str = "note") -> None:
        self.parts.append(f'<p class="{cls}">{html.escape(text)}</p>')

    def table(self, frame: pl.DataFrame, caption: str | None = None) -> None:
        if caption:
            self.parts.append(f"<h3>{html.escape(caption)}</h3>")
        self.parts.append(table_html(frame))

    def image(self, path: Path, caption: str) -> None:
        self.parts.append(image_html(path, caption))

    def missing(self, what: str, how: str) -> None:
        self.parts.append(
            f'<p class="missing">{html.escape(what)} not available: {html.escape(how)}</p>'
        )

    def json(self, data: Any) -> None:
        self.parts.append(f"<pre>{html.escape(json.dumps(data, indent=2, default=str))}</pre>")


def render(title: str, sections: list[Section], footer: str = "") -> str:
    """The whole HTML document."""
    nav = "".join(f'<a href="#{s.id}">{html.escape(s.title)}</a>' for s in sections)
    body = "".join(
        f'<section id="{s.id}"><h2>{html.escape(s.title)}</h2>{"".join(s.parts)}</section>'
        for s in sections
    )
    return (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title>"
        f"<style>{CSS}</style></head><body><h1>{html.escape(title)}</h1><nav>{nav}</nav>{body}"
        f'<footer class="note">{html.escape(footer)}</footer></body></html>'
    )
