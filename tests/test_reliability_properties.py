"""Property tests: random valid inputs keep their invariants, random invalid inputs are refused.

Valid inputs: splines (waypoints on the path, monotone arc length, |dr/ds| = 1 by finite
differences, projection no farther than brute force), velocity profiles (s(duration) = length,
monotone s, v >= 0, the short-path speed reduction, v integrates to s), kinematics round trips
with batch axes and per-robot parameters, plants (finite, first-order steps compose, energy decays
without input), the planner (collision-free paths between random free points on random layouts)
and the track files (save/load round trip).

Invalid inputs (NaN or inf anywhere, wrong shapes, non-positive limits, points out of the field,
malformed track files, bad env settings) must raise ValueError naming the argument, in bounded
time. Where the library does not yet do so, the test is marked ``xfail(strict=True)`` with the
observed behaviour as its reason.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import re
import signal
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from robotino_gym.envs import EnvConfig
from robotino_gym.field import (
    ROBOT_RADIUS,
    LLSFField,
    Track,
    check_track,
    load_tracks,
    plan,
    save_tracks,
)
from robotino_gym.field.tracks import A_MAX_RANGE, V_MAX_RANGE
from robotino_gym.model import (
    RobotinoParams,
    body_to_world,
    body_twist,
    make_plant,
    motor_speeds,
    twist_from_motor_speeds,
    wheel_speeds,
    world_to_body,
)
from robotino_gym.trajectory import (
    CurvatureLimitedProfile,
    RampProfile,
    SinoidProfile,
    SplinePath,
)

FIELD = LLSFField()
#: Seconds any single call on bad input may take before it counts as a hang.
HANG_LIMIT = 10.0
#: Robot limits used to draw states and commands [m/s, m/s, rad/s].
TWIST_LIMITS = np.array([1.0, 1.0, 7.0])
NOMINAL = RobotinoParams()


@contextlib.contextmanager
def bounded(seconds: float = HANG_LIMIT):
    """Fail (instead of hanging) if the block runs longer than ``seconds`` of wall time."""

    def expire(signum, frame):
        raise TimeoutError(f"call did not return within {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def refused(call, name: str) -> str:
    """Run ``call`` in bounded time; it must raise ValueError whose message names ``name``."""
    with bounded(), pytest.raises(ValueError) as info:
        call()
    message = str(info.value)
    assert name in message, f"message does not name {name!r}: {message}"
    return message


# ------------------------------------------------------------------------------ strategies
@st.composite
def walks(draw, min_points=2, max_points=9, step=(0.2, 1.0), turn=2.0):
    """Random waypoints: a walk with steps of ``step`` metres turning at most ``turn`` rad."""
    n = draw(st.integers(min_points, max_points))
    start = np.array([draw(st.floats(0.5, 5.1)), draw(st.floats(0.5, 5.1))])
    heading = draw(st.floats(-math.pi, math.pi))
    points = [start]
    for _ in range(n - 1):
        heading += draw(st.floats(-turn, turn))
        length = draw(st.floats(*step))
        points.append(points[-1] + length * np.array([math.cos(heading), math.sin(heading)]))
    return np.array(points)


def spline_or_skip(waypoints: np.ndarray, reparam: str = "exact") -> SplinePath:
    try:
        return SplinePath(waypoints, reparam=reparam)
    except ValueError as exc:  # the only refusal allowed for finite, distinct waypoints
        assert "cusp" in str(exc)
        assume(False)
        raise


FAST = settings(max_examples=50, deadline=5000, suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------------------------------------ splines
@FAST
@given(wp=walks(), reparam=st.sampled_from(["exact", "thesis"]))
def test_spline_passes_its_waypoints_with_monotone_arc_length(wp, reparam):
    path = spline_or_skip(wp, reparam)
    np.testing.assert_allclose(path.position(path.knots), wp, atol=1e-9)
    assert path.knots[0] == 0.0 and path.knots[-1] == path.length
    assert np.all(np.diff(path.knots) > 0.0)
    assert np.all(np.diff(path.arc_table) > 0.0)
    # s runs forward along the curve, and the chords of a fine grid add up to the length
    s = np.linspace(0.0, path.length, 4001)
    step = np.diff(path.position(s), axis=0)
    forward = np.sum(step * path.tangent(0.5 * (s[1:] + s[:-1])), axis=-1)
    assert np.all(forward > 0.0)
    if reparam == "exact":  # an arc is no shorter than its chord (|dr/ds| = 1 within 1e-3)
        chords = np.linalg.norm(step, axis=-1)
        assert np.all(chords <= np.diff(s) * (1.0 + 1e-3))
        assert path.length * (1.0 - 1e-3) <= chords.sum() <= path.length * (1.0 + 1e-9)


@FAST
@given(wp=walks())
def test_exact_spline_has_unit_speed_by_finite_differences(wp):
    # |d position / ds| of the arc-length table itself, not the tangent() formula; within the
    # 1e-3 of the specification (measured: at most 3.2e-4 on 400 random walks, where the
    # quintic k(s) table is coarse at tight turns)
    path = spline_or_skip(wp)
    h = 1e-6
    s = np.linspace(h, path.length - h, 997)
    fd = (path.position(s + h) - path.position(s - h)) / (2.0 * h)
    np.testing.assert_allclose(np.linalg.norm(fd, axis=-1), 1.0, atol=1e-3)
    np.testing.assert_allclose(path.tangent(s), fd, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(path.tangent(s), axis=-1), 1.0, atol=1e-12)


@FAST
@given(
    wp=walks(),
    fraction=st.floats(0.0, 1.0),
    offset=st.floats(-0.4, 0.4),
    along=st.floats(-0.3, 0.3),
    guess=st.floats(0.0, 1.0),
    window=st.floats(0.05, 3.0),
)
def test_project_is_no_farther_than_brute_force(wp, fraction, offset, along, guess, window):
    path = spline_or_skip(wp)
    s0 = fraction * path.length
    normal = np.array([[0.0, -1.0], [1.0, 0.0]]) @ path.tangent(s0)
    point = path.position(s0) + offset * normal + along * path.tangent(s0)
    g = guess * path.length
    s = float(path.project(point, g, window))
    lo, hi = max(g - window, 0.0), min(g + window, path.length)
    assert lo - 1e-12 <= s <= hi + 1e-12
    dense = np.concatenate([np.linspace(lo, hi, 20001), path.arc_table])
    dense = dense[(dense >= lo) & (dense <= hi)]
    brute = np.min(np.linalg.norm(path.position(dense) - point, axis=-1))
    assert np.linalg.norm(path.position(s) - point) <= brute + 1e-9


# ------------------------------------------------------------------------------ profiles
@settings(max_examples=40, deadline=5000)
@given(
    length=st.floats(1e-3, 30.0),
    v_max=st.floats(0.01, 2.0),
    a_max=st.floats(0.01, 5.0),
    cls=st.sampled_from([SinoidProfile, RampProfile]),
)
def test_profiles_reduce_the_peak_speed_and_integrate_to_the_length(length, v_max, a_max, cls):
    p = cls(length, v_max, a_max)
    # (3.52) for the sinoid (mean acceleration a/2), the ramp's analogue with a
    reachable = (
        math.sqrt(length * a_max / 2.0) if cls is SinoidProfile else math.sqrt(length * a_max)
    )
    assert p.v_peak == pytest.approx(min(v_max, reachable), rel=1e-12)
    assert p.v(0.5 * p.duration) == pytest.approx(p.v_peak, rel=1e-9)  # cruise or the peak
    assert p.s(p.duration) == length
    t_b, t_e = p.accel_time, p.duration
    phases = ((0.0, t_b), (t_b, t_e - t_b), (t_e - t_b, t_e))  # a grid resolving each phase
    t = np.unique(np.concatenate([np.linspace(a, b, 4001) for a, b in phases]))
    s, v = p.s(t), p.v(t)
    # monotone up to the rounding of the closed forms, which are evaluated in absolute time
    assert np.all(np.diff(s) >= -1e-14 * (length + a_max * t_e**2)) and np.all(v >= 0.0)
    # s is the integral of v (an independent quadrature, not the closed form of s)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    np.testing.assert_allclose(integral, s, atol=1e-6 * length)


@settings(max_examples=20, deadline=10000, suppress_health_check=[HealthCheck.too_slow])
@given(wp=walks(max_points=6, step=(0.3, 1.0)), v_max=st.floats(0.1, 1.0), a_max=st.floats(0.1, 2))
def test_curvature_profile_ends_exactly_and_integrates_to_the_length(wp, v_max, a_max):
    path = spline_or_skip(wp)
    p = CurvatureLimitedProfile(path, v_max, a_max)
    assert p.s(p.duration) == path.length
    assert p.v_peak <= v_max * (1 + 1e-12)
    t = np.linspace(0.0, p.duration, 20001)
    s, v = p.s(t), p.v(t)
    assert np.all(np.diff(s) >= -1e-12) and np.all(v >= 0.0)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    np.testing.assert_allclose(integral, s, atol=1e-6 * path.length)


# ------------------------------------------------------------------------------ kinematics
batch_shapes = st.sampled_from([(), (1,), (5,), (3, 4)])


@settings(max_examples=40, deadline=2000)
@given(data=st.data(), shape=batch_shapes)
def test_kinematics_round_trip_with_batch_axes_and_per_robot_parameters(data, shape):
    twist = data.draw(arrays(float, (*shape, 3), elements=st.floats(-5.0, 5.0)))
    ll = data.draw(arrays(float, shape, elements=st.floats(0.05, 0.3)))
    radius = data.draw(arrays(float, shape, elements=st.floats(0.02, 0.1)))
    p = RobotinoParams(wheel_distance=ll, wheel_radius=radius)
    np.testing.assert_allclose(body_twist(wheel_speeds(twist, p), p), twist, atol=1e-12)
    np.testing.assert_allclose(
        twist_from_motor_speeds(motor_speeds(twist, p), p), twist, atol=1e-11
    )
    # row i of a batch equals robot i alone
    for index in np.ndindex(*shape):
        alone = RobotinoParams(wheel_distance=float(ll[index]), wheel_radius=float(radius[index]))
        np.testing.assert_allclose(
            wheel_speeds(twist, p)[index], wheel_speeds(twist[index], alone), atol=1e-14
        )
    phi = data.draw(arrays(float, shape, elements=st.floats(-10.0, 10.0)))
    np.testing.assert_allclose(world_to_body(body_to_world(twist, phi), phi), twist, atol=1e-12)


# ------------------------------------------------------------------------------ plants
PLANT_OPTIONS = [
    ("kinematic", {}),
    ("first_order", {}),
    ("motor", {}),
    ("motor", {"coulomb": True}),
    ("motor", {"slip": True}),
]
twists = arrays(float, 3, elements=st.floats(-1.0, 1.0)).map(lambda a: a * TWIST_LIMITS)


@settings(max_examples=40, deadline=5000)
@given(
    plant=st.sampled_from(PLANT_OPTIONS),
    pose=arrays(float, 3, elements=st.floats(-10.0, 10.0)),
    twist=twists,
    command=arrays(float, 3, elements=st.floats(-1.5, 1.5)).map(lambda a: a * TWIST_LIMITS),
    dt=st.floats(1e-3, 0.1),
    batch=st.booleans(),
)
def test_plants_give_finite_states_for_any_valid_input(plant, pose, twist, command, dt, batch):
    name, options = plant
    model = make_plant(name, **options)
    state = model.initial_state(pose, twist)
    if batch:
        state, command = np.stack([state, state]), np.stack([command, -command])
    for _ in range(3):
        state = model.step(state, command, dt)
        assert state.shape[-1] == model.state_size and np.isfinite(state).all()


@settings(max_examples=40, deadline=2000)
@given(
    twist=twists,
    command=twists,
    dt=st.floats(1e-3, 0.5),
    cuts=st.lists(st.floats(0.05, 1.0), min_size=1, max_size=4),
)
def test_first_order_steps_compose_for_any_split(twist, command, dt, cuts):
    plant = make_plant("first_order")
    s0 = plant.initial_state([1.0, 2.0, 0.3], twist)
    parts = np.array([1.0, *cuts])
    parts = dt * parts / parts.sum()
    state = s0
    for h in parts:
        state = plant.step(state, command, float(h))
    np.testing.assert_allclose(state, plant.step(s0, command, dt), atol=1e-10)


def kinetic_energy(state: np.ndarray) -> float:
    """Energy of the rigid body with the motors' inertia reflected (m_t, J_t of SPEC 3)."""
    p = NOMINAL
    u, v, w = state[3], state[4], state[5]
    return float(0.5 * p.m_t * (u**2 + v**2) + 0.5 * p.J_t * w**2)


@settings(max_examples=25, deadline=5000)
@given(
    twist=twists,
    coulomb=st.booleans(),
    dts=st.lists(st.floats(1e-3, 0.05), min_size=5, max_size=20),
)
def test_energy_decays_without_input(twist, coulomb, dts):
    assume(np.linalg.norm(twist) > 1e-3)
    motor = make_plant("motor", coulomb=coulomb)
    s = motor.initial_state(np.zeros(3), twist)
    energies = [kinetic_energy(s)]
    for dt in dts:
        s = motor.step_voltage(s, np.zeros(3), dt)
        energies.append(kinetic_energy(s))
    assert np.all(np.diff(energies) <= 1e-15)
    # the first-order plant with a zero command: each axis decays by exp(-dt / T) exactly
    first = make_plant("first_order")
    s = first.initial_state(np.zeros(3), twist)
    for dt in dts:
        before = s[3:6].copy()
        s = first.step(s, np.zeros(3), dt)
        np.testing.assert_allclose(s[3:6], before * math.exp(-dt / 0.05), rtol=1e-12)


# ------------------------------------------------------------------------------ planner
def dense_polyline(poly: np.ndarray, spacing: float = 0.005) -> np.ndarray:
    pieces = []
    for a, b in itertools.pairwise(poly):
        n = max(2, math.ceil(np.linalg.norm(b - a) / spacing) + 1)
        pieces.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    return np.concatenate(pieces)


def free_point(field: LLSFField, inflate: float, seed: int) -> tuple[float, float]:
    """A uniformly random point at least ``inflate`` (plus a margin) from every obstacle."""
    candidates = np.random.default_rng(seed).uniform(0.0, field.side, (256, 2))
    room = field.clearance(candidates)[0] - inflate
    return tuple(float(c) for c in candidates[np.argmax(room > 1e-6)])


# an endpoint is a free point (by seed) or any point of the field (mostly too close to a machine)
endpoints = st.one_of(st.integers(0, 2**32 - 1), st.tuples(st.floats(0, 5.6), st.floats(0, 5.6)))


@settings(max_examples=300, deadline=5000, suppress_health_check=[HealthCheck.too_slow])
@given(
    layout=st.integers(0, 2**32 - 1),
    start=endpoints,
    goal=endpoints,
    clearance=st.sampled_from([0.02, 0.05, 0.1]),
)
def test_planned_paths_are_collision_free_on_random_layouts(layout, start, goal, clearance):
    field = LLSFField.random(np.random.default_rng(layout))
    inflate = ROBOT_RADIUS + clearance
    start, goal = (
        free_point(field, inflate, p) if isinstance(p, int) else p for p in (start, goal)
    )
    for name, point in (("start", start), ("goal", goal)):
        room = float(field.clearance(np.array(point))[0]) - inflate
        assume(abs(room) > 1e-6)  # the planner's own tolerance is 1e-9
        if room < 0.0:
            event(f"{name} too close to an obstacle")
            refused(lambda: plan(field, start, goal, clearance), name)
            return
    assume(math.dist(start, goal) > 1e-6)
    try:
        with bounded():
            path = plan(field, start, goal, clearance)
    except ValueError as exc:
        # boxed in, or an endpoint in the lee of a corner (the shortest path reverses there):
        # clear refusals are the only other outcomes, and a reversal must be real
        reversal = re.search(r"reverses by (\d+) deg", str(exc))
        assert "unreachable" in str(exc) or reversal, str(exc)
        if reversal:
            assert int(reversal.group(1)) > 150, str(exc)
        event("unreachable" if reversal is None else "reverses")
        return
    event("planned")
    poly = path.polyline
    np.testing.assert_array_equal(poly[0], start)
    np.testing.assert_array_equal(poly[-1], goal)
    assert field.clearance(dense_polyline(poly))[0].min() >= inflate - 1e-9
    spline = SplinePath(path.waypoints)  # no cusp: the planner checked it
    s = np.concatenate([np.arange(0.0, spline.length, 0.005), spline.arc_table])
    least = field.clearance(spline.position(s))[0].min()
    assert least >= ROBOT_RADIUS + 0.5 * clearance - 1e-4
    assert least == pytest.approx(path.min_clearance, abs=2e-3)


def test_planner_does_not_refuse_for_rounding():
    # with clearance 0 this pair's spline comes within 1e-10 m of the robot radius from M10: a
    # rounding difference, not a violation, so it is planned (it was once refused with a message
    # that showed 0.185 m against an allowed 0.185 m)
    field = LLSFField(facings_deg=(0, 0, 180, 180, 90, 90, -90, 0, 180, 90))
    start, goal = (4.836431715932681, 3.072430852866787), (4.784413051699768, 4.126213751160519)
    path = plan(field, start, goal, 0.0)
    assert path.min_clearance >= ROBOT_RADIUS - 1e-9


# ------------------------------------------------------------------------------ track files
names = st.text(min_size=1, max_size=12)
field_points = st.tuples(st.floats(0.0, 5.6), st.floats(0.0, 5.6))
speeds = st.floats(*V_MAX_RANGE)
accelerations = st.floats(*A_MAX_RANGE)


@st.composite
def tracks(draw):
    count = draw(st.integers(1, 4))
    labels = draw(st.lists(names, min_size=count, max_size=count, unique=True))
    out = []
    for label in labels:
        points = draw(st.lists(field_points, min_size=2, max_size=8))
        assume(all(math.dist(a, b) >= 1e-6 for a, b in itertools.pairwise(points)))
        out.append(Track(label, points, draw(speeds), draw(accelerations)))
    return out


@settings(
    max_examples=40, deadline=5000, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(tracks=tracks())
def test_track_files_round_trip(tmp_path, tracks):
    path = tmp_path / "tracks.json"
    save_tracks(tracks, path)
    assert load_tracks(path) == tracks  # floats survive JSON exactly
    assert load_tracks(json.loads(path.read_text())) == tracks
    assert [p.name for p in tmp_path.iterdir()] == ["tracks.json"]  # no temporary left


# ------------------------------------------------------------------------------ bad input
PATH = SplinePath([[1.0, 1.0], [2.0, 1.2], [3.0, 1.0]])
SINOID = SinoidProfile(2.0, 0.5, 0.35)
RAMP = RampProfile(2.0, 0.5, 0.35)
CURVED = CurvatureLimitedProfile(PATH, 0.5, 0.35)
PLANTS = {name: make_plant(name) for name in ("kinematic", "first_order", "motor")}
STATES = {name: plant.initial_state([1.0, 1.0, 0.0]) for name, plant in PLANTS.items()}
START, GOAL = (0.6, 1.12), (4.4, 2.24)
WAYPOINTS = [[1.0, 1.0], [2.0, 1.5], [3.0, 1.0]]

#: Calls that take a value that must be positive and finite: (argument name, call).
POSITIVE = [
    ("length", lambda b: SinoidProfile(b, 0.5, 0.35)),
    ("v_max", lambda b: SinoidProfile(1.0, b, 0.35)),
    ("a_max", lambda b: SinoidProfile(1.0, 0.5, b)),
    ("length", lambda b: RampProfile(b, 0.5, 0.35)),
    ("v_max", lambda b: RampProfile(1.0, b, 0.35)),
    ("a_max", lambda b: RampProfile(1.0, 0.5, b)),
    ("v_max", lambda b: CurvatureLimitedProfile(PATH, b, 0.35)),
    ("a_max", lambda b: CurvatureLimitedProfile(PATH, 0.5, b)),
    ("a_lat_max", lambda b: CurvatureLimitedProfile(PATH, 0.5, 0.35, a_lat_max=b)),
    ("wheel_speed_max", lambda b: CurvatureLimitedProfile(PATH, 0.5, 0.35, wheel_speed_max=b)),
    ("yaw_rate_max", lambda b: CurvatureLimitedProfile(PATH, 0.5, 0.35, yaw_rate_max=b)),
    ("grid_step", lambda b: CurvatureLimitedProfile(PATH, 0.5, 0.35, grid_step=b)),
    ("speed_resolution", lambda b: CurvatureLimitedProfile(PATH, 0.5, 0.35, speed_resolution=b)),
    ("wheel_distance", lambda b: CurvatureLimitedProfile(PATH, 0.5, 0.35, wheel_distance=b)),
    *[
        ("dt", lambda b, n=n: PLANTS[n].step(STATES[n], [0.1, 0.0, 0.0], b))
        for n in ("kinematic", "first_order", "motor")
    ],
    ("time_constant", lambda b: make_plant("first_order", time_constant=b)),
    ("gain", lambda b: make_plant("first_order", gain=[0.9, b, 0.9])),
    ("inner_rate", lambda b: make_plant("motor", inner_rate=b)),
    ("coulomb_smoothing", lambda b: make_plant("motor", coulomb_smoothing=b)),
    ("window", lambda b: PATH.project([1.5, 1.2], 0.5, b)),
    ("robot_radius", lambda b: plan(FIELD, START, GOAL, robot_radius=b)),
    ("v_max", lambda b: Track("t", WAYPOINTS, b, 0.35)),
    ("a_max", lambda b: Track("t", WAYPOINTS, 0.5, b)),
    ("wheel_distance", lambda b: RobotinoParams(wheel_distance=b)),
    ("mass", lambda b: RobotinoParams(mass=np.array([11.0, b]))),
]
#: Calls that take any finite number (NaN or inf is the fault): (argument name, call).
FINITE = [
    *[
        ("t", lambda b, p=p, f=f: getattr(p, f)([0.0, 1.0, b]))
        for p in (SINOID, RAMP, CURVED)
        for f in ("s", "v", "a")
    ],
    *[
        ("s", lambda b, f=f: getattr(PATH, f)([[0.1, b], [0.2, 0.3]]))
        for f in ("position", "tangent", "heading", "curvature", "heading_rate", "derivatives")
    ],
    ("points", lambda b: PATH.project([[1.5, b]], 0.5, 0.5)),
    ("s_guess", lambda b: PATH.project([[1.5, 1.1]], b, 0.5)),
    ("waypoints", lambda b: SplinePath([[0.0, 0.0], [1.0, 0.5], [b, 2.0]])),
    *[
        ("command", lambda b, n=n: PLANTS[n].step(STATES[n], [0.1, b, 0.0], 0.02))
        for n in ("kinematic", "first_order", "motor")
    ],
    ("pose", lambda b: PLANTS["motor"].initial_state([1.0, b, 0.0])),
    ("twist", lambda b: PLANTS["first_order"].initial_state([1.0, 1.0, 0.0], [b, 0.0, 0.0])),
    ("start", lambda b: plan(FIELD, (b, 1.12), GOAL)),
    ("goal", lambda b: plan(FIELD, START, (4.4, b))),
    ("clearance", lambda b: plan(FIELD, START, GOAL, clearance=b)),
    ("spline_margin", lambda b: plan(FIELD, START, GOAL, spline_margin=b)),
    ("waypoints", lambda b: Track("t", [[1.0, 1.0], [b, 2.0]], 0.5, 0.35)),
    ("robot_radius", lambda b: check_track(Track("t", WAYPOINTS, 0.5, 0.35), robot_radius=b)),
]
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
NON_POSITIVE = st.one_of(NON_FINITE, st.just(0.0), st.just(-0.0), st.floats(max_value=-1e-300))


@settings(max_examples=150, deadline=None)
@given(case=st.sampled_from(POSITIVE), bad=NON_POSITIVE)
def test_non_positive_or_non_finite_limits_are_refused(case, bad):
    name, call = case
    refused(lambda: call(bad), name)


@settings(max_examples=150, deadline=None)
@given(case=st.sampled_from(FINITE), bad=NON_FINITE)
def test_non_finite_values_are_refused(case, bad):
    name, call = case
    refused(lambda: call(bad), name)


@settings(max_examples=60, deadline=None)
@given(
    shape=st.lists(st.integers(0, 4), max_size=3)
    .map(tuple)
    .filter(lambda s: not (len(s) == 2 and s[0] >= 2 and s[1] == 2))
)
def test_waypoints_of_a_wrong_shape_are_refused(shape):
    refused(lambda: SplinePath(np.ones(shape)), "waypoints")


@settings(max_examples=40, deadline=None)
@given(
    call=st.sampled_from(
        [
            ("twist", lambda a: wheel_speeds(a)),
            ("wheel_speeds", lambda a: body_twist(a)),
            ("command", lambda a: PLANTS["first_order"].step(STATES["first_order"], a, 0.02)),
            ("points", lambda a: PATH.project(a, 0.5, 0.5)),
            ("start", lambda a: plan(FIELD, a, GOAL)),
        ]
    ),
    size=st.integers(0, 6).filter(lambda n: n not in (2, 3)),
)
def test_vectors_of_a_wrong_length_are_refused(call, size):
    name, fn = call
    refused(lambda: fn(np.ones(size)), name)


@settings(max_examples=60, deadline=None)
@given(wp=walks(min_points=3), index=st.integers(0, 7), how=st.sampled_from(["dup", "near"]))
def test_consecutive_duplicate_waypoints_are_refused(wp, index, how):
    j = index % (len(wp) - 1)
    wp = wp.copy()
    wp[j + 1] = wp[j] if how == "dup" else wp[j] + 1e-10
    refused(lambda: SplinePath(wp), "waypoints")
    if how == "dup":
        refused(lambda: Track("t", np.clip(wp, 0.0, 5.6), 0.5, 0.35), "waypoints")


@settings(max_examples=60, deadline=None)
@given(
    x=st.one_of(st.floats(-100.0, -1e-9), st.floats(5.6 + 1e-9, 100.0)),
    y=st.floats(0.0, 5.6),
    which=st.sampled_from(["start", "goal", "track"]),
    swap=st.booleans(),
)
def test_points_outside_the_field_are_refused(x, y, which, swap):
    point = (y, x) if swap else (x, y)
    if which == "start":
        refused(lambda: plan(FIELD, point, GOAL), "outside the field")
    elif which == "goal":
        refused(lambda: plan(FIELD, START, point), "outside the field")
    else:
        data = {"tracks": [{"name": "t", "waypoints": [[1, 1], point], "v_max": 1, "a_max": 1}]}
        message = refused(lambda: load_tracks(data), "outside the field")
        assert "waypoints[1]" in message


def test_points_inside_machines_and_unreachable_goals_are_refused():
    m5 = (2.80, 2.80)
    refused(lambda: plan(FIELD, m5, GOAL), "start")
    refused(lambda: plan(FIELD, START, m5), "goal")
    message = refused(lambda: plan(FIELD, START, (2.80, 2.70)), "M5")
    assert "inside obstacle" in message


# --- malformed track files --------------------------------------------------------------
VALID_TRACK = {"name": "ok", "waypoints": [[1.0, 1.0], [2.0, 1.5], [3.0, 1.0]], "v_max": 0.5,
               "a_max": 0.35}  # fmt: skip
BAD_VALUES = {
    "name": ["", 5, None, [], {"a": 1}, True],
    "waypoints": [
        "abc", 5, None, [], [[1, 1]], [[1, 1], [1, 1]], [[1, 1], [1]], [[1, 1], [1, 2, 3]],
        [[1, 1], [1, "a"]], [[1, 1], [True, 2]], [[1, 1], [-1, 2]], [[1, 1], [6, 2]],
        [[1, 1], [1e999, 2]], [[1, 1], None], {"x": 1},
    ],
    "v_max": [0, -1, "0.5", None, True, [], 1e999, -1e999, {}],
    "a_max": [0, -1e-9, "x", None, False, [0.3], 1e999],
}  # fmt: skip


@st.composite
def corrupted(draw):
    """A track file with one fault in track ``index``; returns (document, index, key)."""
    count = draw(st.integers(1, 3))
    doc = {"tracks": [{**VALID_TRACK, "name": f"track_{i}"} for i in range(count)]}
    index = draw(st.integers(0, count - 1))
    entry = doc["tracks"][index]
    kind = draw(st.sampled_from(["value", "missing", "unknown", "duplicate"]))
    key = draw(st.sampled_from(sorted(BAD_VALUES)))
    if kind == "value":
        entry[key] = draw(st.sampled_from(BAD_VALUES[key]))
    elif kind == "missing":
        del entry[key]
    elif kind == "unknown":
        key = draw(st.sampled_from(["speed", "Name", "v_min", "waypoint"]))
        entry[key] = 1.0
    else:
        assume(index > 0)
        entry["name"], key = "track_0", "name"
    return doc, index, key


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(case=corrupted())
def test_malformed_track_files_name_the_file_the_track_and_the_field(tmp_path, case):
    doc, index, key = case
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))  # 1e999 is written as Infinity ...
    path.write_text(path.read_text().replace("Infinity", "1e999"))  # ... JSON has only 1e999
    message = refused(lambda: load_tracks(path), key)
    assert str(path) in message and f"tracks[{index}]" in message, message
    message = refused(lambda: load_tracks(json.loads(path.read_text())), key)
    assert f"tracks[{index}]" in message, message


@pytest.mark.parametrize(
    ("text", "name"),
    [
        ("", "not valid JSON"),
        ("{", "not valid JSON"),
        ("[]", "tracks"),
        ('{"tracks": []}', "tracks"),
        ('{"tracks": {}}', "tracks"),
        ('{"tracks": [1]}', "tracks[0]"),
        ('{"track": []}', "tracks"),
        ('{"tracks": [], "extra": 1}', "extra"),
    ],
)
def test_malformed_track_file_structure_is_refused(tmp_path, text, name):
    path = tmp_path / "bad.json"
    path.write_text(text)
    message = refused(lambda: load_tracks(path), name)
    assert str(path) in message


@pytest.mark.parametrize("key", ["waypoints", "v_max"])
def test_overflowing_integers_in_track_files_are_refused(tmp_path, key):
    big = "1" + "0" * 400
    text = json.dumps({"tracks": [VALID_TRACK]})
    text = (
        text.replace('"v_max": 0.5', f'"v_max": {big}')
        if key == "v_max"
        else text.replace("[2.0, 1.5]", f"[{big}, 1.5]")
    )
    path = tmp_path / "big.json"
    path.write_text(text)
    message = refused(lambda: load_tracks(path), key)
    assert "tracks[0]" in message


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_nan_literals_in_track_files_name_the_track_and_the_field(tmp_path, literal):
    path = tmp_path / "nan.json"
    path.write_text(json.dumps({"tracks": [VALID_TRACK]}).replace("0.5", literal))
    message = refused(lambda: load_tracks(path), "v_max")
    assert "tracks[0]" in message


def test_undecodable_track_file_names_the_file(tmp_path):
    path = tmp_path / "binary.json"
    path.write_bytes(b"\xff\xfe{\x00")
    message = refused(lambda: load_tracks(path), "binary.json")
    assert "UTF-8" in message or "utf-8" in message


# --- states, kinematics and planner arguments that are not checked -----------------------
@pytest.mark.parametrize("name", ["kinematic", "first_order", "motor"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_plant_state_is_refused(name, bad):
    state = STATES[name].copy()
    state[0] = bad
    refused(lambda: PLANTS[name].step(state, [0.1, 0.0, 0.0], 0.02), "state")


def test_non_finite_voltage_is_named_voltage():
    refused(lambda: PLANTS["motor"].step_voltage(STATES["motor"], [math.nan, 0, 0], 0.02), "volt")


@pytest.mark.parametrize(("name", "fn"), [("twist", wheel_speeds), ("wheel_speeds", body_twist)])
def test_non_finite_kinematics_input_is_refused(name, fn):
    refused(lambda: fn([math.nan, 0.0, 0.0]), name)


@pytest.mark.parametrize("name", ["clearance", "robot_radius", "spline_margin"])
@pytest.mark.parametrize("bad", ["0.05", None])
def test_non_numeric_planner_arguments_are_refused(name, bad):
    kwargs = {name: bad}
    refused(lambda: plan(FIELD, START, GOAL, **kwargs), name)


# --- env settings -----------------------------------------------------------------------
#: EnvConfig numeric fields and their documented ranges.
RANGES = {
    "dt": (0.001, 0.1),
    "inner_rate": (100.0, 20000.0),
    "residual_scale": (1e-6, 1.0),
    "k_p": (1e-6, 100.0),
    "time_warp": (0.0, 1.0),
    "clearance": (0.0, 0.5),
    "preview_time": (1e-3, 10.0),
    "preview_distance": (1e-3, 10.0),
    "v_max": (1e-3, 1.0),
    "a_max": (1e-3, 5.0),
    "max_deviation": (1e-3, 10.0),
    "goal_tolerance": (1e-4, 1.0),
    "rest_speed": (1e-5, 1.0),
    "start_noise": (0.0, 1.0),
    "time_limit_factor": (1.0, 100.0),
    "settle_time": (0.0, 600.0),
    "param_spread": (0.0, 0.5),
    "odometry_scale_error": (0.0, 0.2),
}


@st.composite
def bad_settings(draw):
    name = draw(st.sampled_from(sorted(RANGES)))
    low, high = RANGES[name]
    value = draw(
        st.one_of(
            NON_FINITE,
            st.floats(max_value=low, exclude_max=True, allow_nan=False, allow_infinity=False),
            st.floats(min_value=high, exclude_min=True, allow_nan=False, allow_infinity=False),
            st.sampled_from(["0.02", [], {}, True, False, object()]),
        )
    )
    return name, value


@settings(max_examples=150, deadline=None)
@given(case=bad_settings())
def test_env_settings_out_of_range_are_refused(case):
    name, value = case
    assume(not (name in ("v_max", "a_max") and value is None))
    message = refused(lambda: EnvConfig(**{name: value}), name)
    low, high = RANGES[name]
    assert str(low) in message and str(high) in message, message


@settings(max_examples=40, deadline=None)
@given(
    name=st.sampled_from(["preview_points", "layout_episodes", "latency_steps"]),
    value=st.one_of(st.integers(max_value=-1), st.integers(min_value=10**6 + 1), st.floats(),
                    st.sampled_from(["3", None, [], 2.0])),
)  # fmt: skip
def test_env_integer_settings_are_refused(name, value):
    limit = {"preview_points": 50, "layout_episodes": 10**6, "latency_steps": 10}[name]
    assume(not (isinstance(value, int) and 0 <= value <= limit))
    assume(not (name == "latency_steps" and value is None))  # None: the preset's value
    refused(lambda: EnvConfig(**{name: value}), name)


@pytest.mark.parametrize("name", ["preview_points", "latency_steps", "layout_episodes"])
def test_env_integer_settings_refuse_bools(name):
    refused(lambda: EnvConfig(**{name: True}), name)


def test_env_reward_weights_must_be_numbers():
    refused(lambda: EnvConfig(reward_weights={"tracking": "a"}), "reward_weights")


def test_env_settings_accept_numpy_floats():
    assert EnvConfig(dt=np.float32(0.02), k_p=np.float64(8.0)).dt == pytest.approx(0.02)


def test_refusals_take_bounded_time():
    # the slowest refusals: a boxed-in goal (graph search) and a huge bad track file
    start = time.perf_counter()
    refused(lambda: plan(FIELD, START, (2.80, 2.70)), "goal")
    wp = [[1.0 + 1e-4 * i, 1.0] for i in range(20000)] + [[1.0 + 1e-4 * 19999, 1.0]]
    refused(lambda: Track("long", wp, 0.5, 0.35), "waypoints[20000]")
    assert time.perf_counter() - start < 2.0
