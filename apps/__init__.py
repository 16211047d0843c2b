"""The interactive sinks of aa-viz: the Streamlit style explorer and the viser 3D replay.

The explorer is `explorer.py` with its pages in `app_pages/`, served by `serve.py`; the replay is
`replay.py`. UI only; the logic lives in `aa_viz`."""
