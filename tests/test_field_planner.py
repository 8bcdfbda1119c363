"""The planner: collision-free, near-shortest against independent oracles, bad input."""

import itertools
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from robotino_gym.field import ROBOT_RADIUS, Field, LLSFField, Obstacle, plan, random_task

CLEARANCE = 0.05
R = ROBOT_RADIUS + CLEARANCE


def dense_polyline(polyline, step=0.002):
    pts = [polyline[:1]]
    for a, b in itertools.pairwise(polyline):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        pts.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.vstack(pts)


def dense_spline(waypoints, per_piece=2000):
    k = np.linspace(0.0, len(waypoints) - 1, (len(waypoints) - 1) * per_piece + 1)
    return CubicSpline(np.arange(len(waypoints)), waypoints, bc_type="natural")(k)


def check_path(field, path, clearance=CLEARANCE):
    poly = path.polyline
    assert np.linalg.norm(np.diff(poly, axis=0), axis=1).sum() == pytest.approx(path.length)
    # The polyline keeps the full clearance, the spline at least half of it.
    d_poly = field.clearance(dense_polyline(poly))[0].min()
    assert d_poly >= ROBOT_RADIUS + clearance - 1e-9
    d_spline = field.clearance(dense_spline(path.waypoints))[0].min()
    assert d_spline >= ROBOT_RADIUS + 0.5 * clearance - 1e-4
    assert d_spline == pytest.approx(path.min_clearance, abs=1e-3)
    # Waypoints lie on the polyline, ends included.
    np.testing.assert_array_equal(path.waypoints[0], poly[0])
    np.testing.assert_array_equal(path.waypoints[-1], poly[-1])


@pytest.mark.parametrize("seed", range(12))
def test_random_tasks_are_collision_free(seed):
    rng = np.random.default_rng(seed)
    field = LLSFField.random(rng) if seed else LLSFField()
    for _ in range(15):
        task = random_task(field, rng)
        assert task.start != task.goal
        assert task.start_pose == field.locations[task.start]
        np.testing.assert_allclose(task.waypoints[0], task.start_pose[:2])
        np.testing.assert_allclose(task.waypoints[-1], task.goal_pose[:2])
        check_path(field, task.path)


def test_waypoints_make_a_valid_spline_path():
    # SplinePath rejects splines whose tangent reverses; the planner grades the waypoint spacing
    # so that none does.
    trajectory = pytest.importorskip("robotino_gym.trajectory")
    rng = np.random.default_rng(11)
    for _ in range(10):
        field = LLSFField.random(rng)
        for _ in range(20):
            task = random_task(field, rng)
            path = trajectory.SplinePath(task.waypoints)
            assert path.length >= task.path.length - 1e-9


def test_random_task_is_deterministic_per_seed():
    field = LLSFField()
    a = random_task(field, np.random.default_rng(7))
    b = random_task(field, np.random.default_rng(7))
    assert (a.start, a.goal) == (b.start, b.goal)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)


def test_random_task_restricted_names_and_bad_input():
    field = LLSFField()
    task = random_task(field, np.random.default_rng(0), names=("D1", "input_storage"))
    assert {task.start, task.goal} == {"D1", "input_storage"}
    with pytest.raises(ValueError, match="names"):
        random_task(field, np.random.default_rng(0), names=("D1", "nowhere"))
    with pytest.raises(ValueError, match="rng"):
        random_task(field, 0)  # type: ignore[arg-type]


def test_direct_line_when_nothing_is_in_the_way():
    path = plan(LLSFField(), (1.0, 1.0), (1.0, 1.5))
    assert path.polyline.shape == (2, 2)
    assert path.length == pytest.approx(0.5)


def test_larger_clearance_is_kept():
    field = LLSFField()
    path = plan(field, field.locations["M1"], field.locations["M9"], clearance=0.1)
    check_path(field, path, clearance=0.1)


def test_length_around_one_box_matches_the_closed_form():
    # Rectangle half sizes (a, b) at the origin of a big field; start and goal level with its
    # centre on either side. Shortest path: tangent to the grown corner (circle of radius R
    # about (-a, b)), along the top, and back down symmetrically.
    a, b, x = 0.4, 0.3, 1.5
    c = 3.0
    box = Obstacle("box", (c, c), (2 * a, 2 * b), 0.0)
    field = Field(6.0, (box,))
    path = plan(field, (c - x, c), (c + x, c), clearance=CLEARANCE)
    d = math.hypot(x - a, b)
    tangent = math.sqrt(d * d - R * R)
    arc = R * (math.atan2(b, x - a) + math.asin(R / d))
    exact = 2 * (tangent + arc) + 2 * a
    # Longer only by the circumscribed octagon at the two grown corners (0.4 % here).
    assert exact <= path.length <= exact * 1.01
    check_path(field, path)


def grid_shortest(field, start, goal, h, inflate):
    """Brute force: Dijkstra on a grid with 32 move directions (|dx|, |dy| <= 3)."""
    n = round(field.side / h) + 1
    xs = np.arange(n) * h
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    nodes = np.stack((gx.ravel(), gy.ravel()), axis=-1)

    def clear(points):
        return field.clearance(points)[0] >= inflate

    free = clear(nodes).reshape(n, n)
    moves = [
        (dx, dy)
        for dx in range(-3, 4)
        for dy in range(-3, 4)
        if (dx or dy) and math.gcd(abs(dx), abs(dy)) == 1
    ]
    assert len(moves) == 32
    rows, cols, weights = [], [], []
    ii, jj = np.nonzero(free)
    for dx, dy in moves:
        i2, j2 = ii + dx, jj + dy
        ok = (i2 >= 0) & (i2 < n) & (j2 >= 0) & (j2 < n)
        i1, j1, i2, j2 = ii[ok], jj[ok], i2[ok], j2[ok]
        ok = free[i2, j2]
        i1, j1, i2, j2 = i1[ok], j1[ok], i2[ok], j2[ok]
        steps = 4 * max(abs(dx), abs(dy))
        t = np.arange(1, steps) / steps
        mid = np.stack(
            ((i1[:, None] + t * dx) * h, (j1[:, None] + t * dy) * h), axis=-1
        )  # (E, steps - 1, 2)
        ok = np.all(clear(mid), axis=1)
        rows.append(i1[ok] * n + j1[ok])
        cols.append(i2[ok] * n + j2[ok])
        weights.append(np.full(ok.sum(), h * math.hypot(dx, dy)))
    graph = coo_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(n * n, n * n),
    ).tocsr()
    s = round(start[0] / h) * n + round(start[1] / h)
    g = round(goal[0] / h) * n + round(goal[1] / h)
    return dijkstra(graph, indices=s)[g]


@pytest.mark.parametrize("seed", range(4))
def test_length_within_two_percent_of_a_brute_force_grid(seed):
    rng = np.random.default_rng(100 + seed)
    obstacles = tuple(
        Obstacle(f"b{i}", tuple(rng.uniform(0.6, 1.4, 2)), tuple(rng.uniform(0.05, 0.4, 2)), f)
        for i, f in enumerate(rng.uniform(-np.pi, np.pi, 3))
    )
    field = Field(2.0, obstacles)
    h = 0.01
    # Start and goal on grid nodes, free, on opposite sides.
    start, goal = np.array([0.25, 0.25]), np.array([1.75, 1.75])
    if seed % 2:
        start, goal = np.array([0.25, 1.75]), np.array([1.75, 0.25])
    path = plan(field, start, goal, clearance=CLEARANCE)
    check_path(field, path)
    brute = grid_shortest(field, start, goal, h, R)
    assert path.length > np.linalg.norm(goal - start) + 1e-3  # the obstacles are in the way
    assert abs(path.length - brute) <= 0.02 * brute, (path.length, brute)


def test_narrow_gap_is_taken_only_when_wide_enough():
    # A wall across the field with one gap; the robot needs a gap of 2 R.
    def field_with_gap(gap):
        half = 0.5 * (2.0 - gap)
        left = Obstacle("left", (0.5 * half, 1.0), (half, 0.04), 0.0)
        right = Obstacle("right", (2.0 - 0.5 * half, 1.0), (half, 0.04), 0.0)
        return Field(2.0, (left, right))

    path = plan(field_with_gap(2 * R + 0.01), (0.5, 0.4), (1.5, 1.6))
    check_path(field_with_gap(2 * R + 0.01), path)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="unreachable"):
        plan(field_with_gap(2 * R - 0.01), (0.5, 0.4), (1.5, 1.6))
    assert time.perf_counter() - t0 < 1.0


def test_goal_boxed_in_is_unreachable_in_bounded_time():
    bars = (
        Obstacle("bottom", (1.0, 0.5), (1.05, 0.05), 0.0),
        Obstacle("top", (1.0, 1.5), (1.05, 0.05), 0.0),
        Obstacle("left", (0.5, 1.0), (1.05, 0.05), math.pi / 2),
        Obstacle("right", (1.5, 1.0), (1.05, 0.05), math.pi / 2),
    )
    field = Field(2.0, bars)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="unreachable"):
        plan(field, (0.25, 0.25), (1.0, 1.0))
    with pytest.raises(ValueError, match="unreachable"):
        plan(field, (1.0, 1.0), (1.75, 1.75))
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize(
    ("start", "goal", "match"),
    [
        ((2.8, 2.8), (1.0, 1.0), r"start .* inside obstacle M5"),
        ((1.0, 1.0), (2.8 + 0.05 + 0.2, 2.8), r"goal .* inside obstacle M5 .* 0\.200 m"),
        ((1.0, 1.0), (6.0, 1.0), "goal .* outside the field"),
        ((-0.1, 1.0), (1.0, 1.0), "start .* outside the field"),
        ((0.1, 1.0), (1.0, 1.0), "start .* inside obstacle wall_left"),
        ((float("nan"), 1.0), (1.0, 1.0), "start must be a finite"),
        ((1.0, 1.0, 0.0, 0.0), (2.0, 1.0), "start must be a finite"),
        ((1.0, 1.0), (1.0, 1.0), "goal must differ"),
    ],
)
def test_bad_endpoints(start, goal, match):
    with pytest.raises(ValueError, match=match):
        plan(LLSFField(), start, goal)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"clearance": -0.01}, "clearance"),
        ({"clearance": float("inf")}, "clearance"),
        ({"robot_radius": 0.0}, "robot_radius"),
        ({"spline_margin": 1.5}, "spline_margin"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        plan(LLSFField(), (1.0, 1.0), (4.0, 4.0), **kwargs)


def test_benchmark_script_smoke():
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.plan_task", "--tasks", "20", "--warmup", "2"],
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    medians = [float(m) for m in re.findall(r"median ([0-9.]+) ms", out)]
    assert len(medians) == 2 and 0.0 < medians[0] <= medians[1] < 100.0, out


def _grade_oracle(wp):
    # the grading rule in NumPy, round by round: halve each segment longer than CHORD_RATIO
    # times a neighbouring one
    from robotino_gym.field.planner import CHORD_RATIO

    for _ in range(64):
        chord = np.linalg.norm(np.diff(wp, axis=0), axis=-1)
        neighbour = np.minimum(np.append(np.inf, chord[:-1]), np.append(chord[1:], np.inf))
        long = np.flatnonzero(chord > CHORD_RATIO * neighbour)
        if not long.size:
            return wp
        wp = np.insert(wp, long + 1, 0.5 * (wp[long] + wp[long + 1]), axis=0)
    return wp


def test_grading_matches_its_numpy_statement_bit_for_bit():
    from robotino_gym.field.planner import CHORD_RATIO, _grade

    rng = np.random.default_rng(5)
    graded = 0
    for _ in range(500):
        m = int(rng.integers(2, 12))
        wp = np.cumsum(rng.normal(size=(m, 2)) * rng.uniform(0.01, 3.0, (m, 1)), axis=0)
        ours = _grade(wp)
        assert np.array_equal(ours, _grade_oracle(wp))
        chord = np.linalg.norm(np.diff(ours, axis=0), axis=-1)
        assert np.all(chord[1:] <= CHORD_RATIO * chord[:-1] * (1 + 1e-12))
        assert np.all(chord[:-1] <= CHORD_RATIO * chord[1:] * (1 + 1e-12))
        graded += len(ours) > m
    assert graded > 300  # most random polylines need grading


@pytest.mark.parametrize("points", [2, 3, 6])
def test_spline_check_is_the_numpy_oracle(points):
    # the planner's compiled check of a spline against scipy's natural spline over the index,
    # sampled as spline_points documents it (ceil(1.5 chord / spacing), at least 8 per piece,
    # then the end), the field's clearance, and the tangents at 16 steps per piece
    from robotino_gym.field import planner

    field = LLSFField()
    rng = np.random.default_rng(points)
    for _ in range(20):
        wp = rng.uniform(0.3, 5.3, (points, 2))
        n = points - 1
        chord = np.linalg.norm(np.diff(wp, axis=0), axis=-1)
        count = np.maximum(np.ceil(1.5 * chord / planner.SAMPLE_SPACING).astype(int), 8)
        k = np.append(np.concatenate([i + np.arange(c) / c for i, c in enumerate(count)]), n)
        piece = np.append(np.repeat(np.arange(n), count), n - 1)
        spline = CubicSpline(np.arange(points), wp, bc_type="natural")
        samples = wp[0] + k[:, None] * (wp[1] - wp[0]) if n == 1 else spline(k)
        piece_of, ours = planner.spline_samples(wp)
        assert np.array_equal(ours, samples) and np.array_equal(piece_of, piece)
        d, index = field.clearance(samples)
        bound = ROBOT_RADIUS + 0.1
        faults = set(piece[d < bound - planner.GEOMETRY_TOLERANCE].tolist())
        if n > 1:
            k_tab = np.linspace(0.0, n, 16 * n + 1)
            tangent = spline(k_tab, 1)
            turn = np.sum(tangent[1:] * tangent[:-1], axis=-1)
            speed = np.hypot(tangent[1:, 0], tangent[1:, 1])
            bad = k_tab[1:][(turn <= 0.0) | (speed <= 0.0)]
            faults |= set(np.minimum(bad.astype(int), n - 1).tolist())
        got, least, nearest = planner._spline_faults(field, wp, bound)
        assert got.tolist() == sorted(faults)
        assert least == d.min() and nearest == field.obstacle_names[int(index[np.argmin(d)])]


@pytest.mark.parametrize(
    ("waypoints", "spacing", "match"),
    [
        ([[1.0, 1.0]], 0.01, "shape"),
        ([[1.0, 1.0, 0.0], [2.0, 1.0, 0.0]], 0.01, "shape"),
        ([[1.0, 1.0], [np.nan, 1.0]], 0.01, "finite"),
        ([[1.0, 1.0], [2.0, 1.0]], 0.0, "spacing"),
        ([[1.0, 1.0], [2.0, 1.0]], np.nan, "spacing"),
    ],
)
def test_spline_points_rejects_bad_input(waypoints, spacing, match):
    from robotino_gym.field import spline_points

    with pytest.raises(ValueError, match=match):
        spline_points(waypoints, spacing)
