"""Rendering: the frame rate follows the control period, and a frame's layout keeps every label
inside the frame, readable, and off the field."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

import robotino_gym
from robotino_gym.envs import SplineTrackingEnv
from robotino_gym.envs.render import ZONES
from robotino_gym.field import LLSFField

matplotlib_transforms = pytest.importorskip("matplotlib.transforms")
Bbox = matplotlib_transforms.Bbox

#: A frame's text must be at least this tall to be read in a 480 px frame [px].
READABLE_PX = 10.0


@pytest.mark.parametrize("env_id", robotino_gym.ENV_IDS)
@pytest.mark.parametrize(("dt", "fps"), [(0.02, 50.0), (0.01, 100.0), (0.1, 10.0), (0.04, 25.0)])
def test_render_fps_is_one_over_dt_per_instance(env_id, dt, fps):
    env = gym.make(env_id, dt=dt, render_mode="rgb_array")
    assert env.metadata["render_fps"] == pytest.approx(fps, rel=1e-12)
    assert env.unwrapped.metadata["render_fps"] == pytest.approx(fps, rel=1e-12)
    # the class keeps the default config's rate: another env's dt does not leak into it
    assert type(env.unwrapped).metadata["render_fps"] == 50.0
    assert env.metadata["render_modes"] == ["human", "rgb_array"]


@pytest.mark.parametrize("dt", [0.02, 0.04])
def test_a_recorded_video_plays_in_real_time(tmp_path, dt):
    """The video of an episode lasts as long as the episode: one frame per step at 1 / dt."""
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo
    from moviepy import VideoFileClip

    env = gym.make(
        "robotino_gym/SplineTracking-v1", tasks="examples", dt=dt, render_mode="rgb_array"
    )
    env = RecordVideo(
        env, str(tmp_path / "videos"), episode_trigger=lambda e: True, disable_logger=True
    )
    assert env.frames_per_sec == pytest.approx(1.0 / dt)
    env.reset(seed=0)
    steps = 20
    for _ in range(steps):
        _, _, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
        assert not (term or trunc)
    simulated = info["time"]
    assert simulated == pytest.approx(steps * dt)
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    with VideoFileClip(str(video)) as clip:
        assert clip.fps == pytest.approx(1.0 / dt, rel=1e-3)
        # steps + 1 frames (the reset's and one per step), each shown for dt
        assert clip.duration == pytest.approx(simulated + dt, abs=1.5 * dt)


@pytest.fixture(scope="module", params=[("examples", 0), ("llsf", 1), ("llsf", 2), ("llsf", 3)])
def frame_figure(request):
    """A frame after 50 steps: on the example track, and on planned tasks with random
    machine facings."""
    tasks, seed = request.param
    env = SplineTrackingEnv(tasks=tasks, render_mode="rgb_array")
    options = {"track": "insertion_to_delivery"} if tasks == "examples" else None
    env.reset(seed=seed, options=options)
    for _ in range(50):
        _, _, term, trunc, _ = env.step(np.zeros(3, dtype=np.float32))
        assert not (term or trunc)
    frame = env.render()
    renderer = env._renderer
    yield frame, renderer.fig, renderer.ax, env.episode.field
    env.close()


def _extent(artist, fig):
    return artist.get_window_extent(fig.canvas.get_renderer())


def _inside(inner, outer, tol=0.5):
    return (
        inner.x0 >= outer.x0 - tol
        and inner.y0 >= outer.y0 - tol
        and inner.x1 <= outer.x1 + tol
        and inner.y1 <= outer.y1 + tol
    )


def _field_box(ax, field):
    corners = ax.transData.transform([(0.0, 0.0), (field.side, field.side)])
    return Bbox(corners)


def test_the_frame_is_480_px_square(frame_figure):
    frame, _fig, _ax, _field = frame_figure
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    assert frame.std() > 5


def test_the_axes_and_its_labels_lie_inside_the_frame(frame_figure):
    _frame, fig, ax, _field = frame_figure
    renderer = fig.canvas.get_renderer()
    whole = fig.bbox
    assert _inside(ax.get_tightbbox(renderer), whole)  # ticks, tick labels, "x [m]", "y [m]"
    for label in (ax.xaxis.label, ax.yaxis.label):
        box = _extent(label, fig)
        assert _inside(box, whole) and box.height >= READABLE_PX
    assert ax.xaxis.label.get_text() == "x [m]"


def test_the_legend_title_and_status_do_not_cover_the_field(frame_figure):
    _frame, fig, ax, field = frame_figure
    area = _field_box(ax, field)
    (legend,) = fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts == ["reference path", "driven path", "robot", "reference point"]
    others = [t for t in fig.texts if t.get_text()]
    assert len(others) == 2  # title and status line
    for artist in [legend, *others]:
        box = _extent(artist, fig)
        assert _inside(box, fig.bbox)
        assert not box.overlaps(area), artist
    assert any("tracking error" in t.get_text() for t in others)


def test_machine_labels_are_readable_beside_their_machine_and_apart(frame_figure):
    _frame, fig, ax, field = frame_figure
    names = {o.name for o in field.obstacles}
    labels = {t.get_text(): t for t in ax.texts if t.get_text() in names}
    assert set(labels) == names
    area = _field_box(ax, field)
    boxes = {}
    for obstacle in field.obstacles:
        text = labels[obstacle.name]
        box = _extent(text, fig)
        assert box.height >= READABLE_PX, obstacle.name  # the glyphs' line height in px
        assert text.get_fontsize() * fig.dpi / 72 >= READABLE_PX
        assert _inside(box, area), obstacle.name
        # beside the machine, not on it: the label box misses the machine's corners
        corners = ax.transData.transform(obstacle.corners)
        assert not box.contains(*corners.mean(axis=0)), obstacle.name
        assert box.count_contains(corners) == 0, obstacle.name
        # and next to it: within 30 px of the machine's centre
        centre = ax.transData.transform([obstacle.center])[0]
        nearest = np.clip(centre, [box.x0, box.y0], [box.x1, box.y1])
        assert np.hypot(*(nearest - centre)) <= 30.0, obstacle.name
        boxes[obstacle.name] = box
    for (a, box_a), (b, box_b) in itertools.combinations(boxes.items(), 2):
        assert not box_a.overlaps(box_b), (a, b)


def test_every_zone_is_labelled_inside_itself(frame_figure):
    _frame, fig, ax, field = frame_figure
    for name, zone in field.zones.items():
        label = ZONES.get(name, (None, None))[1]
        if label is None:
            continue
        (text,) = [
            t
            for t in ax.texts
            if t.get_text() == label
            and zone.xmin <= t.get_position()[0] <= zone.xmax
            and zone.ymin <= t.get_position()[1] <= zone.ymax
        ]
        box = _extent(text, fig)
        zone_box = ax.transData.transform([(zone.xmin, zone.ymin), (zone.xmax, zone.ymax)])
        assert _inside(box, Bbox(zone_box)), name
        assert text.get_fontsize() * fig.dpi / 72 >= 0.9 * READABLE_PX, name  # 7 pt
    # the zones of the LLSF field: delivery, input storage, two insertion areas, express
    labelled = {n for n in LLSFField().zones if ZONES.get(n, (None, None))[1]}
    assert labelled == {
        "delivery_zone",
        "input_storage",
        "insertion_1",
        "insertion_2",
        "express_area",
    }


def test_a_new_episode_redraws_without_piling_up_legends():
    env = SplineTrackingEnv(tasks="examples", render_mode="rgb_array")
    for track in ("lane_change", "around_m9"):
        env.reset(seed=0, options={"track": track})
        env.step(np.zeros(3, dtype=np.float32))
        env.render()
    fig = env._renderer.fig
    assert len(fig.legends) == 1
    assert fig.texts[0].get_text() == "SplineTrackingEnv: around_m9"
    assert len(fig.texts) == 2
    env.close()


def test_a_blitted_frame_is_the_full_redraw():
    """Frames redraw only the moving artists over the episode's static picture; the pixels
    are those of drawing everything anew."""
    env = SplineTrackingEnv(tasks="examples", render_mode="rgb_array")
    env.reset(seed=0, options={"track": "around_m9"})
    for _ in range(30):
        env.step(np.zeros(3, dtype=np.float32))
        frame = env.render()
    renderer = env._renderer
    for artist in renderer.moving:
        artist.set_animated(False)
    renderer.fig.canvas.draw()
    full = np.asarray(renderer.fig.canvas.buffer_rgba())[..., :3]
    assert np.array_equal(frame, full)
    # and the moving part did move: the robot is drawn where the env says it is
    x, y, _ = env.core.pose[0]
    px, py = renderer.ax.transData.transform([(x, y)])[0]
    assert tuple(frame[480 - int(py), int(px)]) != (255, 255, 255)
    env.close()
