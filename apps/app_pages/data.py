"""Data page: which run and source are loaded (and a line per cause when some of its tables are
stale), the tables and their rows, the per-filter counts from ingest, the run's command history
and the data attribution that must travel with results."""

from __future__ import annotations

import streamlit as st

from aa_viz.sinks import explorer
from apps import cached
from data_adapters.errors import InputError

path = cached.current_run()
try:  # a damaged manifest or table is a message here, as a bad run path is in the entry script
    step = explorer.ingest_step(path)
    stale = explorer.stale_lines(path)
    tables = explorer.table_rows(path)
    history = explorer.run_steps(path)
except InputError as err:
    st.error(f"Cannot read this run. {err.where}: {err.problem}.")
    st.info(f"Fix: {err.fix}.")
    st.stop()

st.title("Data")
left, right = st.columns(2)
left.metric("source", explorer.data_source(step))
right.metric("run", path.rsplit("/", 1)[-1])
st.caption(f"run folder `{path}`")
for line in stale:
    st.warning(line[0].upper() + line[1:], icon=":material/warning:")

left, right = st.columns(2)
with left:
    st.subheader("Tables")
    st.dataframe(tables, hide_index=True, width="stretch")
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
st.dataframe(history, hide_index=True, width="stretch")
