"""Drawing of the LLSF field, the reference path and the robot (matplotlib, ``render`` extra).

The static part (walls, zones, machines, the path) is drawn once per episode; each frame only
moves the robot, its heading mark, the reference point, the driven trail and the status line.

A frame is laid out so that nothing covers the field: the title and the status line above it,
the legend in a row below the axis label, the machine and zone labels on the field at a size
that stays readable in a 480 px frame (:data:`LABEL_PT`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from robotino_gym._optional import require
from robotino_gym.field.llsf import MACHINE_SIZE

#: Fill colour and label of each zone of :attr:`robotino_gym.field.LLSFField.zones` (the
#: factory area, the rest of the field, is left white).
ZONES = {
    "delivery_zone": ("#8fd18f", "delivery"),
    "input_storage": ("#8fb4e8", "input\nstorage"),
    "insertion_1": ("#f3e1a0", "insertion"),
    "insertion_2": ("#f3e1a0", "insertion"),
    "express_area": ("#f0c8c8", "express"),
    "express_slot": ("#e07070", None),
}
#: Font sizes [pt] of the machine labels and of the zone labels; at the renderer's 100 dpi one
#: point is 100 / 72 px, so 8 pt is 11 px, the height of a small screen font.
LABEL_PT = 8.0
ZONE_PT = 7.0
#: How far behind a machine's centre its label must still be in the factory area to stand
#: there [m] (else it stands in front).
LABEL_OFFSET = 0.25


def draw_field(ax: Any, field: Any, label_pt: float = LABEL_PT, zone_pt: float = ZONE_PT) -> None:
    """Walls, labelled zones and labelled machines of ``field`` on a matplotlib axes (field
    frame, metres).

    Each machine's name stands beside it, behind its back (away from the side it faces, the
    orange mark), or in front when the back lies outside the factory area.
    """
    patches = require("matplotlib.patches")
    side = field.side
    ax.add_patch(patches.Rectangle((0, 0), side, side, fill=False, lw=2.0, ec="black"))
    zones = getattr(field, "zones", {})
    for name, zone in zones.items():
        colour, label = ZONES.get(name, (None, None))
        if colour is None:
            continue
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
        if label is not None:  # at the zone's lower edge, clear of the machines in it
            ax.text(
                0.5 * (zone.xmin + zone.xmax),
                zone.ymin + 0.03,
                label,
                fontsize=zone_pt,
                fontstyle="italic",
                ha="center",
                va="bottom",
                color="#333333",
                linespacing=0.9,
                zorder=1,
            )
    factory = zones.get("factory_area")
    for obstacle in field.obstacles:
        corners = obstacle.corners
        ax.add_patch(patches.Polygon(corners, closed=True, fc="#555555", ec="black", zorder=2))
        centre = np.asarray(obstacle.center, dtype=float)
        facing = np.array([np.cos(obstacle.facing), np.sin(obstacle.facing)])
        front = centre + 0.12 * facing
        ax.plot(*zip(centre, front, strict=True), color="#d08000", lw=1.5, zorder=2)
        direction = -facing
        place = centre + LABEL_OFFSET * direction
        if factory is not None and not (
            factory.xmin <= place[0] <= factory.xmax and factory.ymin <= place[1] <= factory.ymax
        ):
            direction = facing
        # next to the machine's edge, the text's near side towards it
        edge = centre + 0.5 * max(MACHINE_SIZE) * direction
        dx, dy = direction
        ax.annotate(
            obstacle.name,
            xy=edge,
            xytext=(3.0 * dx, 3.0 * dy),
            textcoords="offset points",
            fontsize=label_pt,
            fontweight="bold",
            ha="left" if dx > 0.5 else "right" if dx < -0.5 else "center",
            va="bottom" if dy > 0.5 else "top" if dy < -0.5 else "center",
            color="black",
            bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7},
            zorder=3,
        )
    ax.set_xlim(-0.05, side + 0.05)
    ax.set_ylim(-0.05, side + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


class FieldRenderer:
    """Renders frames for ``render_mode="rgb_array"`` or ``"human"``.

    Parameters
    ----------
    mode:
        ``"rgb_array"`` (:meth:`draw` returns the frame) or ``"human"`` (a pyplot window).
    fps:
        Frames per second of ``"human"`` mode: each frame is shown for ``1 / fps`` s (the env
        passes its ``metadata["render_fps"]``, ``1 / dt``).
    size_px:
        Width and height of a frame [px], at least 240.
    """

    def __init__(self, mode: str, fps: float = 50.0, size_px: int = 480) -> None:
        if not (isinstance(size_px, int) and size_px >= 240):
            raise ValueError(f"size_px must be an int >= 240, got {size_px!r}")
        if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
        require("matplotlib")
        import matplotlib

        if mode == "rgb_array":
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size_px / 100, size_px / 100), dpi=100)
            self._agg: Any = FigureCanvasAgg(self.fig)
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
            self._agg = None
        self.mode = mode
        self.fps = float(fps)
        # fixed margins in pixels: y label and ticks on the left; title and status line on
        # top; ticks, x label and the legend's row below
        left, right, top, bottom = 46, 8, 40, 62
        self.ax = self.fig.add_axes(
            (
                left / size_px,
                bottom / size_px,
                1 - (left + right) / size_px,
                1 - (top + bottom) / size_px,
            )
        )
        self._title = self.fig.text(0.5, 1 - 4 / size_px, "", ha="center", va="top", fontsize=9)
        self._status = self.fig.text(0.5, 1 - 20 / size_px, "", ha="center", va="top", fontsize=8)
        self._key: tuple[int, int] | None = None
        self._artists: dict[str, Any] = {}
        self._background: Any = None

    def _setup(self, frame: dict[str, Any]) -> None:
        patches = require("matplotlib.patches")
        ax = self.ax
        ax.clear()
        for legend in list(self.fig.legends):
            legend.remove()
        draw_field(ax, frame["field"])
        ax.tick_params(labelsize=8)
        ax.xaxis.label.set_fontsize(9)
        ax.yaxis.label.set_fontsize(9)
        ax.xaxis.labelpad = 1
        path = frame["path"]
        s = np.linspace(0.0, path.length, 400)
        xy = path.position(s)
        ax.plot(xy[:, 0], xy[:, 1], color="red", lw=1.2, label="reference path", zorder=4)
        (trail,) = ax.plot([], [], color="blue", lw=1.2, label="driven path", zorder=5)
        robot = patches.Circle(
            (0, 0),
            frame["radius"],
            fc="#4080ff",
            ec="navy",
            alpha=0.35,
            zorder=6,
            label="robot",
        )
        ax.add_patch(robot)
        (heading,) = ax.plot([], [], color="navy", lw=2.0, zorder=7)
        (ref,) = ax.plot(
            [], [], "x", color="red", ms=6, zorder=7, label="reference point", linestyle="none"
        )
        self.fig.legend(
            *ax.get_legend_handles_labels(),
            loc="lower center",
            bbox_to_anchor=(0.5, 0.0),
            ncol=4,
            fontsize=8,
            frameon=False,
            handlelength=1.5,
            columnspacing=1.0,
            borderaxespad=0.2,
        )
        self._title.set_text(frame["title"])
        self._artists = {"trail": trail, "robot": robot, "heading": heading, "ref": ref}
        if self.mode == "rgb_array":
            # blitting: the static picture is drawn once per episode and kept as pixels; a
            # frame restores it and draws only the moving artists, which lie above every
            # static one (zorder 5 to 7), so the result is the full redraw's
            for artist in self.moving:
                artist.set_animated(True)
            self._agg.draw()
            self._background = self._agg.copy_from_bbox(self.fig.bbox)

    @property
    def moving(self) -> list[Any]:
        """The artists that change from frame to frame."""
        return [*self._artists.values(), self._status]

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
        self._status.set_text(
            f"t = {frame['time']:.2f} s    tracking error {1e3 * frame['tracking_error']:.1f} mm"
            f"    path deviation {1e3 * frame['path_deviation']:.1f} mm"
        )
        if self.mode == "rgb_array":
            self._agg.restore_region(self._background)
            for artist in self.moving:
                (artist.axes or self.fig).draw_artist(artist)
            return np.asarray(self._agg.buffer_rgba())[..., :3].copy()
        assert self._plt is not None  # "human": pyplot's window
        self.fig.canvas.draw_idle()
        self._plt.pause(1.0 / self.fps)
        return None

    def close(self) -> None:
        if self._plt is not None:
            self._plt.close(self.fig)
