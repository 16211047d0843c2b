"""The explorer in a real browser: `streamlit run` on a free port with the tiny run, driven by
Playwright in Debian's headless Chromium: change a filter, pick a trace, read the rendered text."""

from __future__ import annotations

import pytest
from browser import chromium_page, explorer_server, wait_charts, wait_idle
from explorer_run import ATTRIBUTION, write_tiny_run
from playwright.sync_api import expect

pytestmark = pytest.mark.browser


def pick(page, widget: str, label: str, option: str) -> None:
    """Open the Streamlit select/multiselect labelled `label` and click `option`."""
    page.get_by_test_id(widget).filter(has_text=label).locator("input").click()
    page.get_by_role("option", name=option).click()
    page.keyboard.press("Escape")


def test_filter_and_trace_pick_in_chromium(tmp_path):
    run = write_tiny_run(tmp_path / "tiny")
    with explorer_server(run, tmp_path / "streamlit.log") as url, chromium_page() as page:
        page.goto(url)
        page.get_by_text("10 tagged actions in 3 traces").wait_for(timeout=60_000)
        wait_charts(page, 3)
        expect(page.get_by_test_id("stMetricValue")).to_have_text(["3", "5", "3"])

        pick(page, "stMultiSelect", "Recording", "02")
        page.get_by_text("3 tagged actions in 1 traces").wait_for()
        wait_idle(page)
        wait_charts(page, 3)
        expect(page.get_by_test_id("stMetricValue")).to_have_text(["0", "2", "1"])
        page.screenshot(path=tmp_path / "styles.png", full_page=True)

        page.get_by_role("link", name="Traces").click()
        page.get_by_text("3 matching").wait_for()
        pick(page, "stSelectbox", "Trace", "tiny:01:2:0  ·  conservative")
        page.get_by_test_id("stMetricValue").filter(has_text="conservative").wait_for()
        wait_idle(page)
        wait_charts(page, 1)
        values = page.get_by_test_id("stMetricValue").all_inner_texts()
        assert values == ["conservative", "3", "0%", "33%", "67%"]
        page.screenshot(path=tmp_path / "traces.png", full_page=True)

        page.get_by_role("link", name="Data").click()
        page.get_by_text(ATTRIBUTION).wait_for()
        expect(page.get_by_test_id("stDataFrame")).to_have_count(
            3
        )  # tables, ingest counts, history
        page.screenshot(path=tmp_path / "data.png", full_page=True)
    assert (tmp_path / "traces.png").stat().st_size > 10_000
