"""The Styles page's charts as inline SVG built from its small binned tables, so that the browser
fetches and compiles no chart library for the page's first render."""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape

import polars as pl

from aa_viz.config import STYLES
from aa_viz.sinks.palette import STYLE_COLORS
from aa_viz.styles.statistics import pdf_support

CHART_CLASS = "aa-chart"  # every chart's <svg> carries it (the browser tests count them)


@dataclass(frozen=True)
class Frame:
    """Pixel layout of one chart: the SVG size and the plot area's margins [px]."""

    width: int = 460
    height: int = 270
    left: int = 56
    right: int = 110  # room for the legend
    top: int = 12
    bottom: int = 44

    def x(self, value: float, lo: float, hi: float) -> float:
        return self.left + (value - lo) / (hi - lo) * (self.width - self.left - self.right)

    def y(self, value: float, lo: float, hi: float) -> float:
        return (
            self.height
            - self.bottom
            - (value - lo) / (hi - lo) * (self.height - self.top - self.bottom)
        )


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """About `count` round tick values within [lo, hi], 1, 2 or 5 times a power of ten apart (the
    spacing nearest to an even split into count - 1 steps)."""
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / max(count - 1, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = min((m * power for m in (1.0, 2.0, 5.0, 10.0)), key=lambda c: abs(c - raw))
    first = math.ceil(lo / step - 1e-9) * step
    return [round(first + i * step, 10) for i in range(int((hi - first) / step + 1e-9) + 1)]


def _label(value: float, fmt: str) -> str:
    return escape(format(value, fmt).replace("-", "−"))


def _axes(
    frame: Frame,
    x_ticks: list[tuple[float, str]],
    y_ticks: list[tuple[float, str]],
    x_title: str,
    y_title: str,
) -> list[str]:
    """Grid lines, tick labels and axis titles; ticks as (pixel position, label)."""
    bottom, right = frame.height - frame.bottom, frame.width - frame.right
    parts = [
        f'<rect x="{frame.left}" y="{frame.top}" width="{right - frame.left}" '
        f'height="{bottom - frame.top}" fill="none" stroke="#ccc"/>'
    ]
    for px, text in x_ticks:
        parts.append(
            f'<line x1="{px:.1f}" y1="{frame.top}" x2="{px:.1f}" y2="{bottom}" stroke="#eee"/>'
        )
        parts.append(f'<text x="{px:.1f}" y="{bottom + 15}" text-anchor="middle">{text}</text>')
    for py, text in y_ticks:
        parts.append(
            f'<line x1="{frame.left}" y1="{py:.1f}" x2="{right}" y2="{py:.1f}" stroke="#eee"/>'
        )
        parts.append(f'<text x="{frame.left - 6}" y="{py + 4:.1f}" text-anchor="end">{text}</text>')
    parts.append(
        f'<text x="{(frame.left + right) / 2:.1f}" y="{frame.height - 8}" '
        f'text-anchor="middle">{escape(x_title)}</text>'
    )
    middle = (frame.top + bottom) / 2
    parts.append(
        f'<text transform="translate(14 {middle:.1f}) rotate(-90)" text-anchor="middle">'
        f"{escape(y_title)}</text>"
    )
    return parts


def _legend(frame: Frame, styles: list[str]) -> list[str]:
    x = frame.width - frame.right + 14
    parts = []
    for i, style in enumerate(styles):
        y = frame.top + 10 + 18 * i
        parts.append(
            f'<rect x="{x}" y="{y - 8}" width="12" height="10" fill="{STYLE_COLORS[style]}"/>'
        )
        parts.append(f'<text x="{x + 18}" y="{y + 1}">{escape(style)}</text>')
    return parts


def _svg(frame: Frame, parts: list[str], title: str) -> str:
    return (
        f'<svg class="{CHART_CLASS}" role="img" viewBox="0 0 {frame.width} {frame.height}" '
        f'width="100%" font-family="inherit" font-size="12" fill="#333" '
        f'xmlns="http://www.w3.org/2000/svg"><title>{escape(title)}</title>{"".join(parts)}</svg>'
    )


def pdf_svg(
    pdf: pl.DataFrame, modes: dict[str, float], x_title: str, frame: Frame = Frame()
) -> str:
    """Overlaid per-style PDFs (style, bin_left, bin_right, density) as steps, dotted at each
    style's mode, x limited to aa_viz.styles.statistics.pdf_support (as the report's figure)."""
    limits = pdf_support(pdf)
    if limits is None:
        return _svg(frame, _axes(frame, [], [], x_title, "PDF"), f"{x_title}: no data")
    lo, hi = limits
    top = float(pdf["density"].max()) * 1.05
    parts = _axes(
        frame,
        [(frame.x(v, lo, hi), _label(v, "g")) for v in nice_ticks(lo, hi)],
        [(frame.y(v, 0.0, top), _label(v, "g")) for v in nice_ticks(0.0, top)],
        x_title,
        "PDF",
    )
    shown = [s for s in STYLES if s in set(pdf["style"].to_list())]
    for style in shown:
        rows = pdf.filter(
            (pl.col("style") == style) & pl.col("bin_right").gt(lo) & pl.col("bin_left").lt(hi)
        )
        points = []
        for left, right, density in rows.select("bin_left", "bin_right", "density").iter_rows():
            y = frame.y(density, 0.0, top)
            points += [
                f"{frame.x(max(left, lo), lo, hi):.1f},{y:.1f}",
                f"{frame.x(min(right, hi), lo, hi):.1f},{y:.1f}",
            ]
        color = STYLE_COLORS[style]
        parts.append(
            f'<polyline points="{" ".join(points)}" fill="none" stroke="{color}" '
            'stroke-width="1.8"/>'
        )
        if (mode := modes.get(style)) is not None and lo <= mode <= hi:
            px = frame.x(mode, lo, hi)
            parts.append(
                f'<line x1="{px:.1f}" y1="{frame.top}" '
                f'x2="{px:.1f}" y2="{frame.height - frame.bottom}" '
                f'stroke="{color}" stroke-dasharray="2 3"/>'
            )
    return _svg(frame, parts + _legend(frame, shown), f"{x_title}: PDF per style")


def shares_svg(summary: pl.DataFrame, frame: Frame = Frame(width=420, height=240)) -> str:
    """Grouped bars: the share of each style's actions that brake (a < 0) and that accelerate (no
    bar for a style without actions, whose shares are null)."""
    rows = {r["style"]: r for r in summary.iter_rows(named=True)}
    shown = [s for s in STYLES if s in rows]
    values = [
        v
        for s in shown
        for v in (rows[s]["share_braking"], rows[s]["share_accelerating"])
        if v is not None
    ]
    top = max([*values, 0.01]) * 1.1
    groups = (("braking", "share_braking"), ("accelerating", "share_accelerating"))
    slot = (frame.width - frame.left - frame.right) / len(groups)
    bar = slot * 0.8 / max(len(shown), 1)
    x_ticks = [(frame.left + slot * (g + 0.5), name) for g, (name, _) in enumerate(groups)]
    y_ticks = [(frame.y(v, 0.0, top), f"{v:.0%}") for v in nice_ticks(0.0, top)]
    parts = _axes(frame, x_ticks, y_ticks, "", "share of the style's actions")
    for g, (_, column) in enumerate(groups):
        for i, style in enumerate(shown):
            value = rows[style][column]
            if value is None:  # a style without actions under the filters
                continue
            x = frame.left + slot * (g + 0.1) + bar * i
            y = frame.y(value, 0.0, top)
            parts.append(
                f'<rect x="{x:.1f}" y="{y:.1f}" width="{bar - 1:.1f}" '
                f'height="{frame.height - frame.bottom - y:.1f}" fill="{STYLE_COLORS[style]}">'
                f"<title>{escape(style)}: {value:.1%}</title></rect>"
            )
    return _svg(frame, parts + _legend(frame, shown), "braking and accelerating shares per style")
