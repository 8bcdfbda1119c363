"""Distance queries and the LLSF layout, against hand-computed values and a polygon oracle."""

import math

import numpy as np
import pytest

from robotino_gym.field import (
    APPROACH_DISTANCE,
    ROBOT_RADIUS,
    Boxes,
    Field,
    LLSFField,
    Obstacle,
    box_signed_distance,
    segment_box_distance,
    wall_distance,
)


def polygon_signed_distance(point, corners):
    """Independent oracle: distance to the closest edge, negative inside (corners CCW)."""
    p = np.asarray(point, dtype=float)
    best = math.inf
    inside = True
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        ab, ap = b - a, p - a
        t = np.clip(ap @ ab / (ab @ ab), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(ap - t * ab)))
        inside &= ab[0] * ap[1] - ab[1] * ap[0] >= 0.0
    return -best if inside else best


def rect_corners(center, size, facing):
    """Corners written out independently of the library: front-left, back-left, ..."""
    u = np.array([math.cos(facing), math.sin(facing)])  # facing direction (depth axis)
    v = np.array([-u[1], u[0]])  # left of it (width axis)
    hd, hw = 0.5 * size[0], 0.5 * size[1]
    c = np.asarray(center, dtype=float)
    return np.array(
        [c + hd * u + hw * v, c - hd * u + hw * v, c - hd * u - hw * v, c + hd * u - hw * v]
    )


# A machine body at (1, 1) facing +y: 0.05 deep along y, 0.08 half-width along x.
UP = Obstacle("up", (1.0, 1.0), (0.10, 0.16), math.pi / 2)


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((1.0, 1.30), 0.25),  # in front: 0.30 - 0.05
        ((1.0, 0.60), 0.35),  # behind
        ((1.30, 1.0), 0.22),  # beside: 0.30 - 0.08
        ((1.08 + 0.3, 1.05 + 0.4), 0.5),  # beyond the front-right corner, a 3-4-5 triangle
        ((1.0, 1.0), -0.05),  # centre: nearest face is the front/back at 0.05
        ((1.0, 1.05), 0.0),  # on the front face
        ((1.07, 1.0), -0.01),  # inside, 0.01 from the side face
    ],
)
def test_signed_distance_rotated_rectangle(point, expected):
    d = Boxes.from_obstacles((UP,)).signed_distance(point)
    assert d.shape == (1,)
    assert d[0] == pytest.approx(expected, abs=1e-12)


def test_signed_distance_at_45_degrees():
    ob = Obstacle("r", (0.2, 0.2), (0.10, 0.16), math.pi / 4)
    u = np.array([1.0, 1.0]) / math.sqrt(2.0)
    v = np.array([-1.0, 1.0]) / math.sqrt(2.0)
    boxes = Boxes.from_obstacles((ob,))
    assert boxes.signed_distance(np.array([0.2, 0.2]) + 0.35 * u)[0] == pytest.approx(0.30)
    corner = np.array([0.2, 0.2]) + 0.05 * u + 0.08 * v
    assert boxes.signed_distance(corner + 0.3 * u + 0.4 * v)[0] == pytest.approx(0.5)
    np.testing.assert_allclose(ob.corners, rect_corners(ob.center, ob.size, ob.facing), atol=1e-15)


def test_signed_distance_matches_polygon_oracle_in_batches():
    rng = np.random.default_rng(0)
    obstacles = tuple(
        Obstacle(f"b{i}", tuple(rng.uniform(0, 3, 2)), tuple(rng.uniform(0.05, 0.8, 2)), a)
        for i, a in enumerate(rng.uniform(-np.pi, np.pi, 7))
    )
    points = rng.uniform(-0.5, 3.5, (4, 50, 2))
    d = Boxes.from_obstacles(obstacles).signed_distance(points)
    assert d.shape == (4, 50, 7)
    oracle = np.array(
        [
            [
                polygon_signed_distance(p, rect_corners(o.center, o.size, o.facing))
                for o in obstacles
            ]
            for p in points.reshape(-1, 2)
        ]
    ).reshape(4, 50, 7)
    np.testing.assert_allclose(d, oracle, atol=1e-12)
    # The functional form agrees with the precomputed frames.
    d2 = box_signed_distance(
        points,
        [o.center for o in obstacles],
        [np.multiply(o.size, 0.5) for o in obstacles],
        [o.facing for o in obstacles],
    )
    np.testing.assert_allclose(d2, d, atol=1e-12)


def test_wall_distance():
    d = wall_distance([[0.5, 1.0], [5.7, 2.0]], 5.6)
    np.testing.assert_allclose(d, [[1.0, 5.1, 4.6, 0.5], [2.0, -0.1, 3.6, 5.7]], atol=1e-12)


def test_segment_box_distance_against_dense_sampling():
    rng = np.random.default_rng(1)
    obstacles = tuple(
        Obstacle(f"b{i}", tuple(rng.uniform(0, 2, 2)), tuple(rng.uniform(0.05, 0.5, 2)), a)
        for i, a in enumerate(rng.uniform(-np.pi, np.pi, 5))
    )
    boxes = Boxes.from_obstacles(obstacles)
    a = rng.uniform(-0.5, 2.5, (200, 2))
    b = rng.uniform(-0.5, 2.5, (200, 2))
    b[:5] = a[:5]  # zero-length segments are points
    d = segment_box_distance(a, b, boxes)
    t = np.linspace(0.0, 1.0, 2001)
    samples = a[:, None, :] + t[:, None] * (b - a)[:, None, :]
    oracle = np.maximum(boxes.signed_distance(samples).min(axis=1), 0.0)
    # Sampling overestimates by at most half a sample step (distance is 1-Lipschitz).
    step = np.linalg.norm(b - a, axis=-1)[:, None] / 2000
    assert np.all(d <= oracle + 1e-12)
    assert np.all(d >= oracle - step / 2 - 1e-12)
    assert np.any(d == 0.0) and np.any(d > 0.0)


def test_clearance_names_the_nearest_obstacle():
    field = LLSFField()
    m1 = field.locations["M1"]  # in front of M1, which faces -x
    d, k = field.clearance([m1.x, m1.y])
    assert field.obstacle_names[int(k)] == "M1"
    assert float(d) == pytest.approx(APPROACH_DISTANCE - 0.05)
    d, k = field.clearance(np.array([[5.7, 3.0], [0.05, 3.0], [2.8, 2.8]]))
    assert [field.obstacle_names[i] for i in k] == ["wall_right", "wall_left", "M5"]
    np.testing.assert_allclose(d, [-0.1, 0.05, -0.05], atol=1e-12)
    assert field.nearest_obstacle((2.8, 2.8)) == ("M5", pytest.approx(-0.05))


def test_collides_uses_the_robot_radius():
    field = LLSFField()
    # M5 faces +x, its front face is at x = 2.85.
    pts = np.array([[2.85 + ROBOT_RADIUS - 1e-6, 2.8], [2.85 + ROBOT_RADIUS + 1e-6, 2.8]])
    assert field.collides(pts).tolist() == [True, False]
    assert field.collides(pts, radius=0.1).tolist() == [False, False]
    assert field.collides(np.zeros((3, 4, 2))).shape == (3, 4)
    with pytest.raises(ValueError, match="radius"):
        field.collides(pts, radius=-1.0)


def test_batch_clearance_shapes():
    field = LLSFField()
    d, k = field.clearance(np.full((7, 3, 2), 1.0))
    assert d.shape == k.shape == (7, 3)


def test_llsf_layout_matches_the_rulebook_table():
    field = LLSFField()
    obs = {o.name: o for o in field.obstacles}
    assert sorted(obs) == sorted(
        [f"M{i}" for i in range(1, 11)] + ["R1", "R2", "T", "D1", "D2", "D3"]
    )
    assert obs["M3"].center == (0.56, 2.80) and obs["D3"].center == (2.45, 0.26)
    assert math.degrees(obs["M5"].facing) == pytest.approx(0.0)
    assert math.degrees(obs["M8"].facing) == pytest.approx(-90.0)
    assert all(o.size == (0.10, 0.16) for o in field.obstacles)
    # Corner units face the centre of the field.
    for name in ("R1", "R2", "T"):
        o = obs[name]
        to_centre = np.subtract((2.8, 2.8), o.center)
        angle = math.atan2(to_centre[1], to_centre[0])
        assert math.remainder(angle - o.facing, math.tau) == pytest.approx(0.0, abs=1e-12)
    zones = field.zones
    assert (zones["delivery_zone"].xmin, zones["delivery_zone"].xmax) == (2.3, 3.3)
    assert zones["input_storage"].contains((2.8, 5.4))
    assert zones["factory_area"].contains([[1.0, 0.5], [1.0, 5.3]]).tolist() == [True, False]
    assert zones["express_slot"].center == pytest.approx((3.60, 5.40))


@pytest.mark.parametrize("seed", range(20))
def test_locations_are_free_for_random_facings(seed):
    field = LLSFField.random(np.random.default_rng(seed))
    assert all(f % 90 == 0 for f in field.facings_deg)
    for name, loc in field.locations.items():
        d, k = field.clearance([loc.x, loc.y])
        assert d >= ROBOT_RADIUS + 0.05, (name, field.obstacle_names[int(k)], float(d))
        if name in field.boxes.names:
            # In front of its own unit, heading at it.
            o = next(o for o in field.obstacles if o.name == name)
            back = np.array([loc.x, loc.y]) + 0.2 * np.array(
                [math.cos(loc.heading), math.sin(loc.heading)]
            )
            assert np.linalg.norm(back - o.center) < np.linalg.norm(np.subtract(o.center, loc[:2]))


def test_random_facings_cover_all_four_directions():
    rng = np.random.default_rng(3)
    seen = {f for _ in range(20) for f in LLSFField.random(rng).facings_deg}
    assert seen == {-90, 0, 90, 180}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"side": 5.0}, "side"),
        ({"side": float("nan")}, "side"),
        ({"facings_deg": (0,) * 9}, "10 angles"),
        ({"facings_deg": (0,) * 9 + (45,)}, "M10 facing must be a multiple of 90"),
    ],
)
def test_llsf_field_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LLSFField(**kwargs)


def test_custom_field_and_obstacle_bad_input():
    with pytest.raises(ValueError, match="unique"):
        Field(2.0, (UP, UP))
    with pytest.raises(ValueError, match="size must be positive"):
        Obstacle("x", (0.0, 0.0), (0.0, 1.0))
    with pytest.raises(ValueError, match="finite"):
        Obstacle("x", (float("nan"), 0.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="rng"):
        LLSFField.random(np.random.RandomState(0))  # type: ignore[arg-type]


def test_field_is_hashable_and_picklable():
    import pickle

    field = LLSFField.random(np.random.default_rng(0))
    field.clearance([1.0, 1.0])  # fills the cached arrays
    again = pickle.loads(pickle.dumps(field))
    assert again == field and hash(again) == hash(field)
    assert again.clearance([1.0, 1.0])[0] == field.clearance([1.0, 1.0])[0]
