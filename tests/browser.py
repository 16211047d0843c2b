"""Start the explorer as a background `streamlit run` server on a free local port and open it in
headless Debian Chromium through Playwright: shared by the browser tests and the app benchmark."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

from aa_viz.commands.app import streamlit_command

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_healthy(url: str, server: subprocess.Popen, timeout: float = 60.0) -> None:
    """Block until Streamlit's health endpoint answers "ok" (or fail if the server died)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(
                f"streamlit exited with code {server.returncode} before serving {url}"
            )
        with contextlib.suppress(OSError):
            with urllib.request.urlopen(f"{url}/_stcore/health", timeout=2) as reply:
                if reply.read().strip() == b"ok":
                    return
        time.sleep(0.2)
    raise TimeoutError(f"streamlit did not answer at {url} within {timeout:.0f} s")


@contextlib.contextmanager
def explorer_server(run: str | Path | None, log: Path) -> Iterator[str]:
    """Serve the explorer on `run` at a free port; yield its URL; stop the server on exit."""
    port = free_port()
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    with open(log, "wb") as out:
        server = subprocess.Popen(
            streamlit_command(str(run) if run else None, port, "127.0.0.1"),
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
        try:
            url = f"http://127.0.0.1:{port}"
            wait_healthy(url, server)
            yield url
        finally:
            server.terminate()
            try:
                server.wait(timeout=15)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()


@contextlib.contextmanager
def chromium_page(width: int = 1400, height: int = 1000) -> Iterator[object]:
    """A Playwright page in Debian's headless Chromium (never a downloaded browser)."""
    from playwright.sync_api import sync_playwright

    executable = shutil.which("chromium")
    if executable is None:
        raise RuntimeError("Debian's chromium is not installed: apt-get install chromium")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        try:
            yield browser.new_page(viewport={"width": width, "height": height})
        finally:
            browser.close()


def wait_idle(page, timeout_ms: float = 30_000) -> None:
    """Wait until the app's script is not running and no element is stale (a rerun has finished
    drawing), then two animation frames so the charts' asynchronous redraw is on screen."""
    page.wait_for_function(
        """() => document.querySelector("""
        """'[data-testid="stApp"][data-test-script-state="notRunning"]')
                 && !document.querySelector('[data-stale="true"]')""",
        timeout=timeout_ms,
    )
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def wait_charts(page, count: int, timeout_ms: float = 30_000) -> None:
    """Wait until at least `count` charts have drawn: Vega-Lite ones (a canvas or svg inside
    vega-embed) or the Styles page's inline SVG ones (apps.svg_charts)."""
    page.wait_for_function(
        "() => document.querySelectorAll('.vega-embed canvas, .vega-embed svg.marks, svg.aa-chart')"
        f".length >= {count}",
        timeout=timeout_ms,
    )
