"""The interactive sinks of aa-viz: the Streamlit style explorer (`explorer.py`, pages in
`app_pages/`) and the viser 3D replay. UI only; the data logic lives in `aa_viz`."""
