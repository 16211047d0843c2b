"""viser 3D replay of a scene written by `aa-viz replay` (a rollout or a dataset window).

Road, lanes, a box per vehicle and controller, a timeline slider, play/pause, speed and a group
selector."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

import numpy as np
import polars as pl
import viser

from aa_viz.sinks.palette import hex_to_rgb
from aa_viz.sinks.scene import LEAD, Scene, group_color
from data_adapters.errors import InputError

HOST = "127.0.0.1"
"""the replay binds the loopback interface only."""


def world(x: np.ndarray, y: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Scene metres to viser world [.., 3]: x along the road, image y (down) flipped to +y left,
    z up."""
    return np.stack([x, -y, height / 2], axis=-1)


class Replay:
    """A running viser server showing `scene`; `show(k)` draws frame index k, `stop()` ends it."""

    def __init__(self, scene: Scene, port: int = 8080) -> None:
        self.scene = scene
        self.xy, self.group, self.frames = scene.positions()
        self.vehicles = scene.vehicles()
        self.times = (
            scene.boxes.group_by("frame").agg(pl.col("t").first()).sort("frame")["t"].to_numpy()
        )
        self.dt = float(np.median(np.diff(self.times))) if self.times.size > 1 else 0.1
        self.server = viser.ViserServer(host=HOST, port=port, verbose=False)
        self.server.scene.set_up_direction("+z")
        self._draw_road()
        self.boxes = self._draw_vehicles()
        self._build_gui()
        self._aim_camera()
        self._playing = threading.Event()
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._play_loop, daemon=True)
        self._thread.start()
        self.show(0)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def _draw_road(self) -> None:
        lanes = self.scene.lanes
        if lanes.height == 0:
            return
        y, x0, x1 = (lanes[c].to_numpy() for c in ("y", "x_min", "x_max"))
        lift = np.full_like(y, 0.04)  # lines 2 cm above the road surface
        points = np.stack([world(x0, y, lift), world(x1, y, lift)], axis=1)
        self.server.scene.add_line_segments(
            "/road/lanes", points, colors=(230, 230, 230), thickness=0.15
        )
        length, width = float(x1.max() - x0.min()), float(y.max() - y.min())
        centre = ((x0.min() + x1.max()) / 2, -(y.min() + y.max()) / 2, -0.05)
        self.server.scene.add_box(
            "/road/surface",
            color=(70, 70, 75),
            dimensions=(length, width, 0.1),
            position=centre,
            cast_shadow=False,
        )

    def _draw_vehicles(self) -> list[viser.BoxHandle]:
        """A hidden box per vehicle; in a rollout each ego also carries its controller's name."""
        handles = []
        for row in self.vehicles.iter_rows(named=True):
            color = hex_to_rgb(group_color(row["group"]))
            name = f"/vehicles/{row['vehicle']}"
            handles.append(
                self.server.scene.add_box(
                    name,
                    color=color,
                    dimensions=(row["length"], row["width"], row["height"]),
                    visible=False,
                )
            )
            if self.scene.kind == "rollout" and row["group"] != LEAD:
                self.server.scene.add_label(
                    f"{name}/label",
                    row["group"],
                    position=(0.0, 0.0, row["height"]),
                    anchor="bottom-center",
                )
        return handles

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown(
            f"**{self.scene.title}**"
            + (f"\n\n{self.scene.attribution}" if self.scene.attribution else "")
        )
        self.clock = gui.add_markdown("t = 0.00 s")
        self.slider = gui.add_slider("frame", 0, max(len(self.frames) - 1, 1), 1, 0)
        self.play_button = gui.add_button("Play")
        self.speed = gui.add_slider("speed ×", 0.25, 4.0, 0.25, 1.0)
        self.selector = gui.add_dropdown("show", ("all", *self.scene.groups), initial_value="all")
        self.slider.on_update(lambda _: self.show(int(self.slider.value)))
        self.selector.on_update(lambda _: self.show(int(self.slider.value)))
        self.play_button.on_click(lambda _: self.toggle())

    def _aim_camera(self) -> None:
        """Look at the vehicles of the first frame from behind and above."""
        present = ~np.isnan(self.xy[0, :, 0])
        cx, cy = np.nanmean(self.xy[0, present], axis=0) if present.any() else (0.0, 0.0)
        self.server.initial_camera.look_at = (float(cx), float(-cy), 0.0)
        self.server.initial_camera.position = (float(cx) - 35.0, float(-cy) - 25.0, 30.0)

    def visible_mask(self) -> np.ndarray:
        """Which vehicles the selector shows: all, or those of one group or one controller's row."""
        choice = self.selector.value
        if choice == "all":
            return np.ones(len(self.boxes), dtype=bool)
        names = self.vehicles["vehicle"].str.split("/").list.first()
        return ((self.vehicles["group"] == choice) | (names == choice)).to_numpy()

    def show(self, k: int) -> None:
        """Place every box at frame index k; hide absent and deselected vehicles."""
        k = int(np.clip(k, 0, len(self.frames) - 1))
        xy, heights = self.xy[k], self.vehicles["height"].to_numpy()
        shown = ~np.isnan(xy[:, 0]) & self.visible_mask()
        positions = world(xy[:, 0], xy[:, 1], heights)
        with self.server.atomic():
            for handle, pos, on in zip(self.boxes, positions, shown, strict=True):
                if on:
                    handle.position = pos
                handle.visible = bool(on)
            self.clock.content = f"t = {self.times[k]:.2f} s  (frame {int(self.frames[k])})"
        if int(self.slider.value) != k:
            self.slider.value = k

    def toggle(self) -> None:
        """Play or pause."""
        if self._playing.is_set():
            self._playing.clear()
            self.play_button.label = "Play"
        else:
            self._playing.set()
            self.play_button.label = "Pause"

    def _play_loop(self) -> None:
        while not self._stopped.wait(self.dt / float(self.speed.value)):
            if self._playing.is_set():
                self.slider.value = (int(self.slider.value) + 1) % len(self.frames)

    def stop(self) -> None:
        """Stop playback and the server (a second call does nothing)."""
        if self._stopped.is_set():
            return
        self._stopped.set()
        self._thread.join(timeout=5)
        self.server.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="apps.replay", description="viser 3D replay of a saved scene"
    )
    parser.add_argument(
        "scene", type=Path, help="folder written by `aa-viz replay` (boxes.parquet, ...)"
    )
    parser.add_argument("--port", type=int, default=8080)
    args = parser.parse_args(argv)
    try:
        scene = Scene.load(args.scene)
    except InputError as err:
        print(f"apps.replay: error: {err}", file=sys.stderr)
        return 2
    except (pl.exceptions.PolarsError, OSError, ValueError, KeyError, TypeError) as err:
        print(
            f"apps.replay: error: {args.scene}: the saved scene is damaged ({err}). "
            "Fix: write it again with `aa-viz replay RUN`",
            file=sys.stderr,
        )
        return 2
    replay = Replay(scene, port=args.port)
    for signum in (signal.SIGTERM, signal.SIGHUP):  # stop the server as Ctrl+C does
        signal.signal(signum, signal.default_int_handler)
    try:
        replay.server.sleep_forever()
    except KeyboardInterrupt:
        pass
    finally:
        replay.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
