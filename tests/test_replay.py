"""The viser replay: scene nodes, frame placement, selector and play/pause on a free port, the page
loaded in headless Chromium, and a clean stop that frees the port."""

from __future__ import annotations

import shutil
import socket
import time

import numpy as np
import pytest
import recording_tables as tables
from browser import CHROMIUM_ARGS

from aa_viz.sinks.scene import scene_from_rollouts, scene_from_tracks
from apps.replay import HOST, Replay

CHROMIUM_FLAGS = [*CHROMIUM_ARGS, "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def port_is_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex((HOST, port)) == 0


@pytest.fixture
def replay():
    app = Replay(scene_from_rollouts(tables.rollouts(), tables.lengths(), tables.TRACE_A), port=0)
    yield app
    app.stop()


def test_scene_nodes_and_frame_placement(replay):
    scene = replay.server.scene
    for name in (
        "/road/surface",
        "/road/lanes",
        "/vehicles/human/ego",
        "/vehicles/dnn/lead",
        "/vehicles/cdrl/ego",
    ):
        assert scene.get_handle_by_name(name) is not None, name
    replay.show(2)
    dnn = scene.get_handle_by_name("/vehicles/dnn/ego")
    # leader frame x = -(gap + 4.5) = -4.0 for the dnn's -0.5 m gap; row 1 -> y = -3.5;
    # z = height / 2
    np.testing.assert_allclose(dnn.position, [-4.0, -3.5, 0.75])
    assert replay.slider.value == 2
    replay.show(5)  # cdrl has only 5 steps: hidden at the last one
    assert not scene.get_handle_by_name("/vehicles/cdrl/ego").visible
    assert scene.get_handle_by_name("/vehicles/human/ego").visible


def test_selector_shows_one_controller_row(replay):
    replay.selector.value = "dnn"
    scene = replay.server.scene
    assert scene.get_handle_by_name("/vehicles/dnn/ego").visible
    assert scene.get_handle_by_name("/vehicles/dnn/lead").visible
    assert not scene.get_handle_by_name("/vehicles/human/ego").visible


def test_play_advances_and_pause_holds(replay):
    replay.toggle()
    assert replay.play_button.label == "Pause"
    deadline = time.monotonic() + 30
    while replay.slider.value == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    replay.toggle()
    assert replay.play_button.label == "Play" and replay.slider.value != 0


def test_dataset_scene_camera_starts_on_the_vehicles():
    app = Replay(
        scene_from_tracks(tables.tracks().lazy(), tables.tags().lazy(), "01", 0, 1), port=0
    )
    try:
        look = app.server.initial_camera.look_at
        np.testing.assert_allclose(
            look, [20.0, -1.75, 0.0]
        )  # vehicles 1 and 2 at x 0 and 40, y 1.75
        assert not app.server.scene.get_handle_by_name("/vehicles/3").visible  # not yet in frame 0
    finally:
        app.stop()


@pytest.mark.browser
def test_page_loads_in_headless_chromium_and_stops_cleanly(replay, tmp_path):
    from playwright.sync_api import sync_playwright

    port = replay.port
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=CHROMIUM_FLAGS)
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(f"http://{HOST}:{port}", wait_until="domcontentloaded")
        page.wait_for_selector("canvas", timeout=60_000)
        page.get_by_text("trace highd:01:0001:0").first.wait_for(timeout=60_000)
        deadline = time.monotonic() + 60
        while not replay.server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert replay.server.get_clients(), "the page did not connect to the viser server"
        browser.close()
    replay.stop()
    assert not port_is_open(port)
