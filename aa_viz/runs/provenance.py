"""Where a run's artefacts came from: the versions and commit of the code that wrote them, and
each file's fingerprint ({sha256, size, mtime_ns}), which the manifest records per step
(aa_viz.runs)."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from aa_viz import __version__
from data_adapters.io import file_sha256


def versions() -> dict[str, str]:
    """Versions of Python, aa-viz and the main libraries, for the manifest (read from package
    metadata, so nothing heavy is imported)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "aa_viz": __version__}
    for name in ("polars", "numpy", "torch", "rerun-sdk", "streamlit", "viser"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


def git_commit() -> str | None:
    """The repository's HEAD commit, or None outside a git checkout."""
    try:
        res = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() or None if res.returncode == 0 else None


_SHA_CACHE: dict[tuple[str, int, int, int], str] = {}


def _sha(path: Path, st: os.stat_result) -> str:
    """SHA-256 of `path`, computed once per (file, size, mtime) in this process."""
    key = (str(path), st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _SHA_CACHE:
        _SHA_CACHE[key] = file_sha256(path)
    return _SHA_CACHE[key]


def fingerprint(path: str | Path, known: dict[str, Any] | None = None) -> dict[str, Any]:
    """{sha256, size, mtime_ns} of a file; the hash is taken from `known` (a record of the same
    file) when size and mtime agree, else computed."""
    path = Path(path)
    st = path.stat()
    same = known and known.get("size") == st.st_size and known.get("mtime_ns") == st.st_mtime_ns
    if same and known.get("sha256"):
        sha = str(known["sha256"])
    else:
        sha = _sha(path, st)
    return {"sha256": sha, "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def matches(path: str | Path, record: dict[str, Any]) -> bool:
    """Whether the file at `path` is the one `record` describes (same size and mtime, or, after a
    copy that changed the mtime, the same SHA-256)."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        return False
    if st.st_size != record.get("size"):
        return False
    if st.st_mtime_ns == record.get("mtime_ns"):
        return True
    return _sha(path, st) == record.get("sha256")
