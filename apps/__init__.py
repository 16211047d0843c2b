"""The interactive sinks of aa-viz: the Streamlit style explorer (`explorer.py`, pages in
`app_pages/`, served by `serve.py`) and the viser 3D replay. UI only; the logic lives in `aa_viz`."""
