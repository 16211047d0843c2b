"""The Styles page's inline SVG charts: round tick values, polylines and mode lines per style, bar
heights proportional to the shares, and text escaped (the SVG goes into the page as HTML)."""

from __future__ import annotations

import itertools
import re
import xml.etree.ElementTree as ET

import polars as pl
import pytest
from hypothesis import given
from hypothesis import strategies as st

from apps.svg_charts import CHART_CLASS, Frame, nice_ticks, pdf_svg, shares_svg

SVG = "{http://www.w3.org/2000/svg}"


def parse(svg: str) -> ET.Element:
    root = ET.fromstring(svg)  # well-formed XML, or this raises
    assert root.get("class") == CHART_CLASS
    return root


def test_nice_ticks_by_hand():
    assert nice_ticks(0.0, 1.0) == [
        0.0,
        0.2,
        0.4,
        0.6,
        0.8,
        1.0,
    ]  # even split 0.25: nearest round 0.2
    assert nice_ticks(-2.3, 3.5) == [-2.0, -1.0, 0.0, 1.0, 2.0, 3.0]
    assert nice_ticks(0.0, 4.6) == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert nice_ticks(2.0, 2.0) == [2.0]


@given(lo=st.floats(-1e4, 1e4), span=st.floats(1e-3, 1e4))
def test_ticks_are_inside_the_range_evenly_spaced_and_few(lo, span):
    ticks = nice_ticks(lo, lo + span)
    assert 1 <= len(ticks) <= 11
    assert all(lo - 1e-6 * span <= t <= lo + span * (1 + 1e-6) for t in ticks)
    steps = {round(b - a, 6) for a, b in itertools.pairwise(ticks)}
    assert len(steps) <= 1


def pdf_table() -> pl.DataFrame:
    edges = [0.0, 0.5, 1.0, 1.5, 2.0]
    rows = []
    for style, densities in {
        "aggressive": [0.2, 1.2, 0.4, 0.2],
        "normal": [0.0, 0.4, 1.0, 0.6],
    }.items():
        for i, d in enumerate(densities):
            rows.append(
                {"style": style, "bin_left": edges[i], "bin_right": edges[i + 1], "density": d}
            )
    return pl.DataFrame(rows)


def test_pdf_has_one_step_line_and_one_mode_line_per_style():
    root = parse(pdf_svg(pdf_table(), {"aggressive": 0.75, "normal": 1.25}, "headway [s]"))
    lines = root.findall(f"{SVG}polyline")
    assert [line.get("stroke") for line in lines] == ["#D55E00", "#0072B2"]
    assert all(len(line.get("points").split()) == 8 for line in lines)  # 4 bins, 2 points each
    dashed = [e for e in root.findall(f"{SVG}line") if e.get("stroke-dasharray")]
    assert len(dashed) == 2
    frame = Frame()
    x_mode = float(dashed[0].get("x1"))  # 0.75 s on an axis from 0 to 2 s
    assert x_mode == pytest.approx(
        frame.left + 0.375 * (frame.width - frame.left - frame.right), abs=0.1
    )
    texts = [t.text for t in root.iter(f"{SVG}text")]
    assert "headway [s]" in texts and "PDF" in texts and "aggressive" in texts


def test_empty_pdf_draws_axes_only():
    empty = pdf_table().clear()
    root = parse(pdf_svg(empty, {}, "acceleration [m/s²]"))
    assert root.findall(f"{SVG}polyline") == []


def test_bar_heights_are_proportional_to_the_shares():
    summary = pl.DataFrame(
        {
            "style": ["aggressive", "normal", "conservative"],
            "share_braking": [0.4, 0.5, 0.6],
            "share_accelerating": [0.6, 0.5, 0.4],
        }
    )
    root = parse(shares_svg(summary))
    bars = [r for r in root.findall(f"{SVG}rect") if r.find(f"{SVG}title") is not None]
    assert len(bars) == 6
    heights = {r.find(f"{SVG}title").text: float(r.get("height")) for r in bars}
    assert heights["aggressive: 40.0%"] / heights["aggressive: 60.0%"] == pytest.approx(
        0.4 / 0.6, rel=1e-3
    )


def test_a_style_without_actions_gets_no_bars():
    summary = pl.DataFrame(
        {
            "style": ["aggressive", "normal"],
            "share_braking": [None, 0.5],
            "share_accelerating": [None, 0.5],
        },
        schema_overrides={"share_braking": pl.Float64, "share_accelerating": pl.Float64},
    )
    bars = [
        r
        for r in parse(shares_svg(summary)).findall(f"{SVG}rect")
        if r.find(f"{SVG}title") is not None
    ]
    assert [b.find(f"{SVG}title").text for b in bars] == ["normal: 50.0%", "normal: 50.0%"]


def test_text_is_escaped():
    svg = pdf_svg(pdf_table(), {}, "<b>gap</b> & more")
    parse(svg)
    assert "<b>" not in svg and re.search(r"&lt;b&gt;gap&lt;/b&gt; &amp; more", svg)
