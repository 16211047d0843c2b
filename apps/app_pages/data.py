"""Data page: which run and source are loaded, the tables and their rows, the per-filter counts
from ingest, the run's command history and the data attribution that must travel with results."""

from __future__ import annotations

import streamlit as st

from aa_viz.sinks import explorer
from apps import cached

path = cached.current_run()
step = explorer.ingest_step(path)

st.title("Data")
left, right = st.columns(2)
left.metric("source", explorer.data_source(step))
right.metric("run", path.rsplit("/", 1)[-1])
st.caption(f"run folder `{path}`")

left, right = st.columns(2)
with left:
    st.subheader("Tables")
    st.dataframe(explorer.table_rows(path), hide_index=True, width="stretch")
with right:
    st.subheader("Ingest filters")
    counts = explorer.ingest_counts(step)
    if counts.is_empty():
        st.info("This run's manifest has no ingest counts.")
    else:
        st.dataframe(counts, hide_index=True, width="stretch")

st.subheader("Attribution")
text = explorer.attribution(step)
with st.container(border=True):
    st.markdown(text or "No attribution recorded by ingest; see the source data's licence.")

st.subheader("History")
st.dataframe(explorer.run_steps(path), hide_index=True, width="stretch")
