"""Building a run folder beside its final path and sweeping what dead processes left: hidden
staging folders (`.NAME.<random>.partial/`), each flock-ed while its process lives, and the
temporary files of atomic writes (data_adapters.io.atomic_path) no living writer holds."""

from __future__ import annotations

import contextlib
import fcntl
import glob
import os
import secrets
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

STAGING_SUFFIX = ".partial"
"""suffix of the hidden staging folders (`.NAME.<random>.partial/`) that ingest builds beside its
--out and renames in; each holds STAGING_LOCK, flock-ed while its process lives."""
STAGING_LOCK = ".staging.lock"
DEBRIS_AGE_S = 1.0
"""[s] a temporary file no process holds locked is removed once it is this old. Our choice: a
writer locks its file microseconds after creating it."""
UNLOCKED_STAGING_AGE_S = 60.0
"""[s] a staging folder without its lock file (an older aa-viz, or one being created this
instant) is removed once it is this old. Our choice."""


def lock_is_free(path: Path) -> bool:
    """True when no living process holds an flock on `path` (so its owner is gone)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    finally:
        os.close(fd)
    return True


def _age_s(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return 0.0


def sweep_staging(out: str | Path) -> list[Path]:
    """Remove the staging folders (`.NAME.*.partial/`) beside `out` whose process is gone; returns
    them. A living process's folder (its lock held) is left alone."""
    out = Path(out)
    removed = []
    pattern = f".{glob.escape(out.name)}.*{STAGING_SUFFIX}"
    for folder in out.parent.glob(pattern) if out.parent.is_dir() else ():
        if not folder.is_dir():
            continue
        lock = folder / STAGING_LOCK
        dead = lock_is_free(lock) if lock.exists() else _age_s(folder) > UNLOCKED_STAGING_AGE_S
        if dead:
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


@contextlib.contextmanager
def staging_folder(out: str | Path) -> Iterator[Path]:
    """A new hidden `.NAME.<random>.partial/` beside `out`, locked while this process lives and
    removed on exit (one left by a killed process is removed by the next sweep_staging)."""
    out = Path(out)
    sweep_staging(out)
    # The name is chosen here, not by mkdtemp, so that a Ctrl+C or SIGTERM raised at any point
    # after the folder exists (the handler runs between any two bytecodes) is cleaned up below.
    fd = None
    while True:
        staging = out.parent / f".{out.name}.{secrets.token_hex(6)}{STAGING_SUFFIX}"
        if not staging.exists():
            break
    owned: Path | None = staging
    try:
        try:
            staging.mkdir(mode=0o700)
        except FileExistsError:  # another process drew the same name this instant: not ours
            owned = None
            raise
        fd = os.open(staging / STAGING_LOCK, os.O_RDWR | os.O_CREAT, 0o600)
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield staging
    finally:
        if fd is not None:
            os.close(fd)
        if owned is not None:
            shutil.rmtree(owned, ignore_errors=True)


def remove_debris(folder: Path) -> list[Path]:
    """Remove the temporary files (`.NAME.*.tmp`, data_adapters.io.atomic_path) under `folder`
    that no living writer holds locked."""
    removed = []
    stray = folder / STAGING_LOCK  # a staging folder renamed into a run keeps its lock a moment
    if stray.is_file() and lock_is_free(stray):
        with contextlib.suppress(OSError):
            stray.unlink()
    for path in folder.rglob(".*.tmp"):
        if path.is_file() and _age_s(path) > DEBRIS_AGE_S and lock_is_free(path):
            with contextlib.suppress(OSError):
                path.unlink()
                removed.append(path)
    return removed
