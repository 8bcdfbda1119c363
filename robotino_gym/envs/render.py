"""Drawing of the LLSF field, the reference path and the robot (matplotlib, ``render`` extra).

The static part (walls, zones, machines, the path) is drawn once per episode; each frame only
moves the robot, its heading mark, the reference point and the driven trail.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from robotino_gym._optional import require

ZONE_COLOURS = {
    "delivery_zone": "#8fd18f",
    "input_storage": "#8fb4e8",
    "insertion_area": "#f3e1a0",
    "insertion_left": "#f3e1a0",
    "insertion_right": "#f3e1a0",
    "express_slot": "#f0b0b0",
}


def draw_field(ax: Any, field: Any) -> None:
    """Walls, zones and machine bodies of ``field`` on a matplotlib axes (field frame, metres)."""
    patches = require("matplotlib.patches")
    side = field.side
    ax.add_patch(patches.Rectangle((0, 0), side, side, fill=False, lw=2.0, ec="black"))
    for name, zone in getattr(field, "zones", {}).items():
        if name == "factory_area":
            continue
        colour = ZONE_COLOURS.get(name, "#e6e6e6")
        ax.add_patch(
            patches.Rectangle(
                (zone.xmin, zone.ymin),
                zone.xmax - zone.xmin,
                zone.ymax - zone.ymin,
                fc=colour,
                ec="none",
                alpha=0.6,
                zorder=0,
            )
        )
    for obstacle in field.obstacles:
        corners = obstacle.corners
        ax.add_patch(patches.Polygon(corners, closed=True, fc="#555555", ec="black", zorder=2))
        front = np.asarray(obstacle.center) + 0.12 * np.array(
            [np.cos(obstacle.facing), np.sin(obstacle.facing)]
        )
        ax.plot(*zip(obstacle.center, front, strict=False), color="#d08000", lw=1.0, zorder=2)
        ax.text(
            *obstacle.center,
            obstacle.name,
            fontsize=6,
            ha="center",
            va="center",
            color="white",
            zorder=3,
        )
    ax.set_xlim(-0.05, side + 0.05)
    ax.set_ylim(-0.05, side + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


class FieldRenderer:
    """Renders frames for ``render_mode="rgb_array"`` or ``"human"``."""

    def __init__(self, mode: str, fps: float = 25.0, size_px: int = 480) -> None:
        require("matplotlib")
        import matplotlib

        if mode == "rgb_array":
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size_px / 100, size_px / 100), dpi=100)
            self._canvas = FigureCanvasAgg(self.fig)
            self._plt = None
        else:
            import matplotlib.pyplot as plt

            if matplotlib.get_backend().lower() == "agg":
                raise RuntimeError(
                    "render_mode='human' needs an interactive matplotlib backend; use "
                    "render_mode='rgb_array' on a machine without a display"
                )
            self._plt = plt
            self.fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
        self.mode = mode
        self.fps = fps
        self.ax = self.fig.add_axes((0.1, 0.08, 0.88, 0.86))
        self._key: tuple[int, int] | None = None
        self._artists: dict[str, Any] = {}

    def _setup(self, frame: dict[str, Any]) -> None:
        patches = require("matplotlib.patches")
        ax = self.ax
        ax.clear()
        draw_field(ax, frame["field"])
        path = frame["path"]
        s = np.linspace(0.0, path.length, 400)
        xy = path.position(s)
        ax.plot(xy[:, 0], xy[:, 1], color="red", lw=1.2, label="reference path", zorder=4)
        (trail,) = ax.plot([], [], color="blue", lw=1.2, label="driven path", zorder=5)
        robot = patches.Circle(
            (0, 0), frame["radius"], fc="#4080ff", ec="navy", alpha=0.35, zorder=6
        )
        ax.add_patch(robot)
        (heading,) = ax.plot([], [], color="navy", lw=2.0, zorder=7)
        (ref,) = ax.plot([], [], "x", color="red", ms=6, zorder=7)
        text = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=7, zorder=8)
        ax.legend(loc="lower right", fontsize=6)
        title = ax.set_title(frame["title"], fontsize=8)
        self._artists = {
            "trail": trail,
            "robot": robot,
            "heading": heading,
            "ref": ref,
            "text": text,
            "title": title,
        }

    def draw(self, frame: dict[str, Any]) -> NDArray[np.uint8] | None:
        key = (id(frame["path"]), id(frame["field"]))
        if key != self._key:
            self._setup(frame)
            self._key = key
        a = self._artists
        x, y, phi = frame["pose"]
        trail = frame["trail"]
        a["trail"].set_data(trail[:, 0], trail[:, 1])
        a["robot"].center = (x, y)
        r = frame["radius"]
        a["heading"].set_data([x, x + r * np.cos(phi)], [y, y + r * np.sin(phi)])
        a["ref"].set_data([frame["reference"][0]], [frame["reference"][1]])
        a["text"].set_text(
            f"t = {frame['time']:.2f} s\ntracking error = {1e3 * frame['tracking_error']:.1f} mm\n"
            f"path deviation = {1e3 * frame['path_deviation']:.1f} mm"
        )
        if self._plt is None:  # rgb_array
            self._canvas.draw()
            return np.asarray(self._canvas.buffer_rgba())[..., :3].copy()
        self.fig.canvas.draw_idle()
        self._plt.pause(1.0 / self.fps)
        return None

    def close(self) -> None:
        if self._plt is not None:
            self._plt.close(self.fig)
