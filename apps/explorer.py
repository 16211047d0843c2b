"""Streamlit entry point of the style explorer (`aa-viz app [RUN]`): picks the run folder (the
`--run` argument, the sidebar, or the bundled sample) and routes to the Styles, Traces and Data pages."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import streamlit as st

from aa_viz import explore
from apps import cached
from data_adapters.errors import InputError

PAGES = Path(__file__).parent / "app_pages"


def run_argument(argv: list[str]) -> str:
    """The `--run RUN` given after `streamlit run explorer.py --`, or "" for the bundled sample."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--run", default="")
    return parser.parse_known_args(argv)[0].run


def resolve_run(text: str) -> str:
    """The run folder to show: `text`, or the bundled sample when it is empty."""
    path = text.strip() or cached.sample_run_path()
    explore.open_run(path)
    return str(Path(path).resolve())


st.set_page_config(page_title="aa-viz style explorer", page_icon=":material/directions_car:", layout="wide")
pages = st.navigation([
    st.Page(PAGES / "styles.py", title="Styles", icon=":material/bar_chart:", default=True),
    st.Page(PAGES / "traces.py", title="Traces", icon=":material/timeline:"),
    st.Page(PAGES / "data.py", title="Data", icon=":material/dataset:"),
])
with st.sidebar:
    chosen = st.text_input(
        "Run folder", value=run_argument(sys.argv[1:]), key="run_path",
        placeholder="empty: the bundled sample", help="a folder written by `aa-viz ingest` + `aa-viz classify`",
    )
try:
    st.session_state[cached.RUN_KEY] = resolve_run(chosen)
except InputError as err:
    st.error(f"Cannot open this run. {err.where}: {err.problem}.")
    st.info(f"Fix: {err.fix}.")
else:
    pages.run()
