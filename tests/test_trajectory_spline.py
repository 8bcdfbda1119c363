"""SplinePath against independent oracles: scipy's natural spline over the index, quadrature,
finite differences, brute-force nearest points, and the thesis' figure 3.5."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.integrate import quad
from scipy.interpolate import CubicSpline, PPoly
from scipy.optimize import minimize_scalar

from robotino_gym.trajectory import SplinePath
from robotino_gym.trajectory import spline as spline_module
from robotino_gym.trajectory.spline import natural_index_spline

# The example tracks of robotino_gym/field/data/examples.json [m].
EXAMPLES = {
    "lane_change": [[0.6, 1.12], [1.8, 1.0], [2.4, 1.6], [3.0, 2.24], [4.4, 2.24]],
    "around_m9": [[3.36, 3.1], [3.5, 4.5], [4.4, 4.6], [4.5, 3.4], [3.36, 3.36]],
    "insertion_to_delivery": [
        [1.0, 5.25],
        [1.12, 4.48],
        [2.24, 4.48],
        [2.24, 3.36],
        [2.24, 1.12],
        [2.8, 0.75],
    ],
}

# Thesis re-parametrisation against the exact curve on the examples, measured with this code
# (figure 3.5): largest distance of the re-fitted curve from the index curve [mm] with 0, 1, 2
# intermediate points per piece, and the range of |dr/ds| with 0, 1, 2. SPEC 6.6 quotes
# 0.88-1.13 (none) and 0.96-1.03 (one) on the thesis' own test path.
FIGURE_3_5_MM = {
    "lane_change": (54.78, 6.34, 1.38),
    "around_m9": (64.47, 14.53, 5.17),
    "insertion_to_delivery": (174.94, 31.14, 13.43),
}
SPEED_RANGE = {
    "lane_change": ((0.889, 1.122), (0.981, 1.019), (0.994, 1.006)),
    "around_m9": ((0.812, 1.179), (0.901, 1.087), (0.965, 1.031)),
    "insertion_to_delivery": ((0.679, 1.289), (0.814, 1.173), (0.924, 1.069)),
}


# libm's atan2 and pow, which the kernels call: NumPy's own may differ by an ulp on some CPUs
ATAN2, POW = np.vectorize(math.atan2), np.vectorize(math.pow)


def index_spline(wp):
    wp = np.asarray(wp, dtype=float)
    return CubicSpline(np.arange(len(wp)), wp, bc_type="natural")


def arc_length(spline, k0, k1):
    """Arc length of the index spline from k0 to k1 by adaptive quadrature (3.34)."""
    speed = spline.derivative()

    def f(k):
        return np.linalg.norm(speed(k))

    breaks = np.arange(np.ceil(k0), np.floor(k1) + 1)
    pts = np.unique(np.concatenate([[k0], breaks, [k1]]))
    return sum(quad(f, a, b, epsabs=1e-13, epsrel=1e-13)[0] for a, b in itertools.pairwise(pts))


@pytest.mark.parametrize("name", EXAMPLES)
def test_knots_are_quadrature_arc_lengths(name):
    wp = EXAMPLES[name]
    path = SplinePath(wp)
    cs = index_spline(wp)
    expected = [arc_length(cs, 0.0, k) for k in range(len(wp))]
    np.testing.assert_allclose(path.knots, expected, rtol=0, atol=1e-10)
    assert path.length == pytest.approx(expected[-1], abs=1e-10)


@pytest.mark.parametrize("name", EXAMPLES)
def test_exact_path_is_the_index_spline(name):
    wp = EXAMPLES[name]
    path = SplinePath(wp)
    cs = index_spline(wp)
    for k in np.linspace(0.0, len(wp) - 1.0, 23):
        s = arc_length(cs, 0.0, k)
        np.testing.assert_allclose(path.position(s), cs(k), atol=1e-6)
        # the tangent is the index spline's direction there
        d = cs(k, 1)
        np.testing.assert_allclose(path.tangent(s), d / np.linalg.norm(d), atol=1e-6)


@pytest.mark.parametrize("reparam", ["exact", "thesis"])
@pytest.mark.parametrize("name", EXAMPLES)
def test_passes_every_waypoint(name, reparam):
    path = SplinePath(EXAMPLES[name], reparam=reparam)
    np.testing.assert_allclose(path.position(path.knots), EXAMPLES[name], atol=1e-12)


@pytest.mark.parametrize("name", EXAMPLES)
def test_exact_mode_has_unit_speed(name):
    path = SplinePath(EXAMPLES[name])
    s = np.linspace(0.0, path.length, 20001)
    step = np.linalg.norm(np.diff(path.position(s), axis=0), axis=-1) / np.diff(s)
    assert np.max(np.abs(step - 1.0)) < 1e-3
    np.testing.assert_allclose(np.linalg.norm(path.tangent(s), axis=-1), 1.0, atol=1e-12)


@pytest.mark.parametrize("reparam", ["exact", "thesis"])
@pytest.mark.parametrize("name", EXAMPLES)
def test_derivatives_match_finite_differences(name, reparam):
    path = SplinePath(EXAMPLES[name], reparam=reparam)
    s = np.linspace(0.0, path.length, 40001)
    r, r1, r2 = path.derivatives(s)
    np.testing.assert_allclose(r, path.position(s), atol=1e-15)
    inner = slice(2, -2)
    np.testing.assert_allclose(np.gradient(r, s, axis=0)[inner], r1[inner], atol=1e-5)
    np.testing.assert_allclose(np.gradient(r1, s, axis=0)[inner], r2[inner], atol=1e-3)
    np.testing.assert_allclose(path.tangent(s), r1, atol=1e-12)
    heading = path.heading(s)
    np.testing.assert_allclose(
        np.gradient(heading, s)[inner], path.heading_rate(s)[inner], atol=1e-3
    )
    speed = np.linalg.norm(r1, axis=-1)
    np.testing.assert_allclose(path.heading_rate(s), path.curvature(s) * speed, rtol=1e-9)
    if reparam == "exact":
        np.testing.assert_allclose(path.heading_rate(s), path.curvature(s), rtol=1e-12)


@pytest.mark.parametrize("name", EXAMPLES)
def test_natural_ends_have_zero_curvature(name):
    # S'' = 0 at both ends (3.21, SPEC erratum 3.20)
    path = SplinePath(EXAMPLES[name])
    assert path.curvature([0.0, path.length]) == pytest.approx([0.0, 0.0], abs=1e-9)


def test_straight_and_vertical_paths():
    line = SplinePath([[0.0, 0.0], [3.0, 4.0]])
    assert line.length == pytest.approx(5.0, abs=1e-12)
    np.testing.assert_allclose(line.position(2.5), [1.5, 2.0], atol=1e-12)
    np.testing.assert_allclose(line.heading([0.0, 5.0]), np.arctan2(4.0, 3.0), atol=1e-12)

    vertical = SplinePath([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0], [1.0, 2.7]])
    s = np.linspace(0.0, vertical.length, 501)
    assert vertical.length == pytest.approx(2.7, abs=1e-9)
    np.testing.assert_allclose(vertical.position(s)[:, 0], 1.0, atol=1e-12)
    np.testing.assert_allclose(vertical.position(s)[:, 1], s, atol=1e-6)
    np.testing.assert_allclose(vertical.heading(s), np.pi / 2, atol=1e-12)
    np.testing.assert_allclose(vertical.curvature(s), 0.0, atol=1e-9)

    down = SplinePath([[2.0, 3.0], [2.0, 1.0], [2.0, 0.0]])
    np.testing.assert_allclose(down.heading(s[s <= down.length]), -np.pi / 2, atol=1e-12)


def test_heading_is_continuous_on_a_double_loop():
    radius = 0.8
    angle = np.linspace(0.0, 4.0 * np.pi, 33)  # round twice, 16 points per turn
    wp = np.c_[2.0 + radius * np.cos(angle), 2.0 + radius * np.sin(angle)]
    for reparam in ("exact", "thesis"):
        path = SplinePath(wp, reparam=reparam)
        s = np.linspace(0.0, path.length, 20001)
        heading = path.heading(s)
        assert np.max(np.abs(np.diff(heading))) < 1e-2
        assert heading[-1] - heading[0] == pytest.approx(4.0 * np.pi, abs=0.3)
        # pointwise queries see the same unwrapped branch as a whole sweep
        np.testing.assert_allclose([path.heading(x) for x in s[::1000]], heading[::1000])
        # away from the ends the loop is nearly a circle: kappa close to 1/R
        middle = (s > 0.2 * path.length) & (s < 0.8 * path.length)
        np.testing.assert_allclose(path.curvature(s[middle]), 1.0 / radius, rtol=0.02)
        assert path.length == pytest.approx(4.0 * np.pi * radius, rel=0.01)


def test_out_of_range_arc_length_is_clamped_and_non_finite_raises():
    path = SplinePath(EXAMPLES["lane_change"])
    np.testing.assert_allclose(path.position(-1.0), EXAMPLES["lane_change"][0], atol=1e-12)
    np.testing.assert_allclose(path.position(path.length + 5.0), [4.4, 2.24], atol=1e-12)
    assert path.heading(1e3) == path.heading(path.length)
    for bad in (np.nan, np.inf, -np.inf, [0.0, np.nan]):
        for method in (path.position, path.tangent, path.heading, path.curvature):
            with pytest.raises(ValueError, match="s must be finite"):
                method(bad)


def test_vectorised_shapes():
    path = SplinePath(EXAMPLES["around_m9"])
    s = np.linspace(0.0, path.length, 12).reshape(3, 4)
    assert path.position(s).shape == (3, 4, 2)
    assert path.tangent(s).shape == (3, 4, 2)
    assert path.heading(s).shape == (3, 4)
    assert path.curvature(s).shape == (3, 4)
    assert path.heading_rate(s).shape == (3, 4)
    assert path.position(1.0).shape == (2,)
    assert np.shape(path.heading(1.0)) == ()
    np.testing.assert_allclose(path.position(s)[1, 2], path.position(s[1, 2]))


@pytest.mark.parametrize("name", EXAMPLES)
def test_thesis_reparam_deviation_shrinks_with_intermediate_points(name):
    exact = SplinePath(EXAMPLES[name])
    deviations, speed_ranges = [], []
    for m in (0, 1, 2):
        refit = SplinePath(EXAMPLES[name], reparam="thesis", intermediate_points=m)
        assert refit.length == pytest.approx(exact.length, abs=1e-12)
        s = np.linspace(0.0, refit.length, 4001)
        distance, _ = exact.deviation(refit.position(s), s, 0.3)
        deviations.append(1e3 * distance.max())
        speed = np.linalg.norm(refit.tangent(s), axis=-1)
        speed_ranges.append((speed.min(), speed.max()))
    np.testing.assert_allclose(deviations, FIGURE_3_5_MM[name], rtol=0.01)
    assert deviations[0] > 4 * deviations[1] > 8 * deviations[2]
    np.testing.assert_allclose(speed_ranges, SPEED_RANGE[name], atol=0.002)
    # |dr/ds| = 1 at no intermediate point count, but closer to it with each
    widths = [hi - lo for lo, hi in speed_ranges]
    assert widths[0] > widths[1] > widths[2] > 0.01


def test_thesis_yaw_rate_is_not_the_curvature():
    # with |r'| != 1 the feed-forward needs heading_rate, kappa is off by |r'| (SPEC 6.6)
    refit = SplinePath(EXAMPLES["lane_change"], reparam="thesis", intermediate_points=0)
    s = np.linspace(0.0, refit.length, 2001)
    ratio = refit.heading_rate(s) / refit.curvature(s)
    assert ratio.min() < 0.9 and ratio.max() > 1.1


def brute_force_nearest(path, point, lo, hi):
    s = np.linspace(lo, hi, 20001)
    d = np.linalg.norm(path.position(s) - point, axis=-1)
    i = int(np.argmin(d))
    a, b = s[max(i - 1, 0)], s[min(i + 1, len(s) - 1)]
    res = minimize_scalar(
        lambda x: np.linalg.norm(path.position(x) - point),
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-12},
    )
    return res.x, res.fun


def test_project_matches_brute_force():
    path = SplinePath(EXAMPLES["insertion_to_delivery"])
    rng = np.random.default_rng(1)
    s_true = rng.uniform(0.0, path.length, 40)
    normal = path.tangent(s_true) @ np.array([[0.0, 1.0], [-1.0, 0.0]])
    # off the path by less than a third of the tightest radius (0.15 m): a well-posed minimum
    points = path.position(s_true) + rng.uniform(-0.05, 0.05, (40, 1)) * normal
    guess = s_true + rng.uniform(-0.2, 0.2, 40)
    s = path.project(points, guess, 0.5)
    distance, s2 = path.deviation(points, guess, 0.5)
    np.testing.assert_array_equal(s, s2)
    for p, g, s_i, d_i in zip(points, guess, s, distance, strict=True):
        lo, hi = max(g - 0.5, 0.0), min(g + 0.5, path.length)
        s_ref, d_ref = brute_force_nearest(path, p, lo, hi)
        assert s_i == pytest.approx(s_ref, abs=1e-6)  # well under 0.1 mm
        assert d_i <= d_ref + 1e-12


def test_project_far_points_find_the_nearest_distance():
    # far off the path the nearest point can be ill-conditioned in s, never in distance
    path = SplinePath(EXAMPLES["around_m9"])
    rng = np.random.default_rng(2)
    points = rng.uniform(3.0, 5.0, (30, 2))
    guess = rng.uniform(0.0, path.length, 30)
    distance, s = path.deviation(points, guess, 1.0)
    for p, g, s_i, d_i in zip(points, guess, s, distance, strict=True):
        lo, hi = max(g - 1.0, 0.0), min(g + 1.0, path.length)
        assert lo <= s_i <= hi
        _, d_ref = brute_force_nearest(path, p, lo, hi)
        assert d_i <= d_ref + 1e-12
        # and it is a foot point (normal to the path) unless at the end of the window
        r, tangent, _ = path.derivatives(s_i)
        assert abs(np.dot(r - p, tangent)) < 1e-12 or s_i in (lo, hi)


def test_project_batches_and_clamps_to_the_ends():
    path = SplinePath(EXAMPLES["lane_change"])
    points = np.array([[[0.0, 1.0], [5.0, 2.3]], [[2.4, 1.6], [3.0, 2.24]]])
    guess = np.array([[0.0, path.length], [path.knots[2], path.knots[3]]])
    s = path.project(points, guess, 0.4)
    assert s.shape == (2, 2)
    assert s[0, 0] == 0.0 and s[0, 1] == path.length  # beyond the ends: the end points
    np.testing.assert_allclose(s[1], path.knots[2:4], atol=1e-9)
    # one guess for all points broadcasts
    assert path.project(points[1], 2.5, 2.0).shape == (2,)


def test_project_picks_the_branch_of_a_self_crossing_path():
    # right, up, back left and down across the first leg
    path = SplinePath([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, -1.0]])
    s = np.linspace(0.0, path.length, 200001)
    r = path.position(s)
    first_leg = s <= path.knots[1]
    # where the last leg crosses the first one
    late_leg = np.flatnonzero(s > path.knots[3])
    y_first = np.interp(r[late_leg, 0], r[first_leg, 0], r[first_leg, 1])
    gap = r[late_leg, 1] - y_first
    late = s[late_leg[np.flatnonzero(np.sign(gap[:-1]) != np.sign(gap[1:]))[0]]]
    point = path.position(late)
    d_first = np.linalg.norm(r[first_leg] - point, axis=-1)
    early = s[first_leg][np.argmin(d_first)]
    assert d_first.min() < 1e-3
    s_a = path.project(point, early, 0.3)
    s_b = path.project(point, late, 0.3)
    assert s_a == pytest.approx(early, abs=1e-4)
    assert s_b == pytest.approx(late, abs=1e-4)
    d_a, _ = path.deviation(point, early, 0.3)
    d_b, _ = path.deviation(point, late, 0.3)
    assert d_a <= d_first.min() < 1e-3  # the nearest point of the first leg
    assert d_b < 1e-6
    # with a window around the whole path, the truly nearest branch wins
    assert path.project(point, 0.5 * path.length, path.length) == pytest.approx(late, abs=1e-4)


BAD_WAYPOINTS = [
    ([[0.0, 0.0]], "at least two"),
    ([], "shape"),
    ([1.0, 2.0, 3.0], "shape"),
    ([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], "shape"),
    ([[0.0, 0.0], [1.0, np.nan]], r"waypoints\[1\]"),
    ([[np.inf, 0.0], [1.0, 1.0]], r"waypoints\[0\]"),
    ([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [2.0, 0.0]], r"waypoints\[1\].*waypoints\[2\]"),
    ([["a", "b"], [1.0, 1.0]], "waypoints"),
    ([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]], "cusp"),
]


@pytest.mark.parametrize(("waypoints", "match"), BAD_WAYPOINTS)
def test_bad_waypoints_raise(waypoints, match):
    with pytest.raises(ValueError, match=match):
        SplinePath(waypoints)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reparam": "linear"}, "reparam"),
        ({"reparam": None}, "reparam"),
        ({"intermediate_points": -1}, "intermediate_points"),
        ({"intermediate_points": 1.5}, "intermediate_points"),
        ({"intermediate_points": True}, "intermediate_points"),
    ],
)
def test_bad_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SplinePath(EXAMPLES["lane_change"], **kwargs)


def test_bad_project_arguments_raise():
    path = SplinePath(EXAMPLES["lane_change"])
    with pytest.raises(ValueError, match="points"):
        path.project([1.0, 2.0, 3.0], 0.0, 1.0)
    with pytest.raises(ValueError, match="points"):
        path.project([np.nan, 2.0], 0.0, 1.0)
    with pytest.raises(ValueError, match="s_guess"):
        path.project([1.0, 2.0], np.nan, 1.0)
    for window in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="window"):
            path.project([1.0, 2.0], 0.0, window)


def test_waypoints_are_read_only():
    wp = np.array(EXAMPLES["lane_change"])
    path = SplinePath(wp)
    wp[0] = [9.0, 9.0]  # the caller's array is copied
    assert path.waypoints[0].tolist() == [0.6, 1.12]
    with pytest.raises(ValueError):
        path.waypoints[0, 0] = 1.0
    with pytest.raises(ValueError):
        path.knots[0] = 1.0


# Random waypoints on the field, consecutive ones at least 0.2 m apart.
field_points = arrays(
    float, st.tuples(st.integers(2, 10), st.just(2)), elements=st.floats(0.0, 5.6)
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wp=field_points, reparam=st.sampled_from(["exact", "thesis"]))
def test_random_waypoints_keep_the_invariants(wp, reparam):
    assume(np.all(np.linalg.norm(np.diff(wp, axis=0), axis=-1) > 0.2))
    try:
        path = SplinePath(wp, reparam=reparam)
    except ValueError as exc:  # only a spline that turns back on itself may be refused
        assert "cusp" in str(exc)
        assume(False)
    chord = np.linalg.norm(np.diff(wp, axis=0), axis=-1)
    assert np.all(np.diff(path.knots) >= chord * (1 - 1e-9))  # a piece is no shorter than its chord
    np.testing.assert_allclose(path.position(path.knots), wp, atol=1e-9)
    s = np.linspace(-0.5, path.length + 0.5, 501)
    for value in (path.position(s), path.heading(s), path.curvature(s), path.heading_rate(s)):
        assert np.isfinite(value).all()
    if reparam == "exact":
        np.testing.assert_allclose(np.linalg.norm(path.tangent(s), axis=-1), 1.0, atol=1e-12)
    heading = path.heading(np.linspace(0.0, path.length, 4001))
    assert np.max(np.abs(np.diff(heading))) < np.pi  # unwrapped: no 2 pi jumps


@settings(max_examples=60, deadline=None)
@given(
    wp=field_points,
    row=st.integers(0, 9),
    col=st.integers(0, 1),
    bad=st.sampled_from([np.nan, np.inf, -np.inf, "dup"]),
)
def test_random_invalid_waypoints_raise(wp, row, col, bad):
    wp = wp.copy()
    row = row % len(wp)
    if bad == "dup":
        if len(wp) < 2:
            return
        row = min(row, len(wp) - 2)
        wp[row + 1] = wp[row]
    else:
        wp[row, col] = bad
    with pytest.raises(ValueError, match="waypoints"):
        SplinePath(wp)


@pytest.mark.slow
def test_timings():
    # against scipy's CubicSpline on the same waypoints, timed in the same run (best of 25):
    # absolute times vary threefold between machines and loads, the ratios much less (here a
    # build costs about 2.6 CubicSpline constructions, 100 headings about 6 CubicSpline
    # derivative evaluations at 100 points)
    import timeit

    from scipy.interpolate import CubicSpline

    def best(fn, number):
        return min(timeit.repeat(fn, number=number, repeat=25)) / number

    rng = np.random.default_rng(0)
    wp = np.cumsum(rng.uniform(0.3, 0.8, (8, 2)), axis=0)
    knots = np.arange(len(wp), dtype=float)
    build = best(lambda: SplinePath(wp), 20)
    build_ref = best(lambda: CubicSpline(knots, wp, bc_type="natural"), 20)
    path = SplinePath(wp)
    s = np.linspace(0.0, path.length, 100)
    spline = CubicSpline(knots, wp, bc_type="natural")
    t = np.linspace(0.0, knots[-1], 100)
    evaluate = best(lambda: path.heading(s), 200)
    evaluate_ref = best(lambda: spline(t, 1), 200)
    assert build < 6 * build_ref, (build, build_ref)
    assert evaluate < 15 * evaluate_ref, (evaluate, evaluate_ref)


def test_reversal_whose_stop_falls_on_a_table_sample_is_a_cusp():
    # up and straight back down: the spline stops at k = 1, exactly on a table sample, with a
    # speed of 1e-161 rather than 0 (found by the property test above)
    with pytest.raises(ValueError, match="cusp"):
        SplinePath(np.array([[4.50752287e-161, 0.0], [0.0, 1.0], [0.0, 0.0]]))


@pytest.mark.parametrize("points", [2, 3, 4, 7, 30])
def test_index_spline_is_scipys_natural_cubic_spline_bit_for_bit(points):
    # natural_index_spline solves the banded system itself (no input checks): the oracle is
    # scipy's CubicSpline on the same waypoints, coefficients and values equal exactly
    rng = np.random.default_rng(points)
    for scale in (1e-3, 1.0, 40.0):
        wp = np.cumsum(rng.normal(0.0, scale, (points, 2)), axis=0)
        ours, oracle = natural_index_spline(wp), index_spline(wp)
        assert np.array_equal(ours.c, oracle.c)
        assert np.array_equal(ours.x, oracle.x)
        k = np.linspace(-0.5, points - 0.5, 101)  # extrapolates past both ends like CubicSpline
        for nu in (0, 1, 2):
            assert np.array_equal(ours(k, nu), oracle(k, nu))


@pytest.mark.parametrize("reparam", ["exact", "thesis"])
def test_frame_equals_the_single_evaluations(reparam):
    path = SplinePath(np.array([[0.0, 0.0], [1.0, 0.4], [1.2, 1.5], [0.3, 2.0]]), reparam)
    s = np.linspace(-0.1, path.length + 0.1, 57).reshape(3, 19)
    frame = path.frame(s)
    assert np.array_equal(frame.position, path.position(s))
    assert np.array_equal(frame.tangent, path.tangent(s))
    assert np.array_equal(frame.heading, path.heading(s))
    assert np.array_equal(frame.heading_rate, path.heading_rate(s))
    with pytest.raises(ValueError, match="finite"):
        path.frame([0.0, np.nan])


@pytest.mark.parametrize("points", [2, 3, 5, 9])
def test_compiled_evaluation_is_scipys_ppoly_bit_for_bit(points):
    # the path's kernels evaluate its piecewise polynomials themselves; the oracle is scipy's
    # PPoly on the same coefficients, inside, on and beyond the breakpoints
    rng = np.random.default_rng(points)
    wp = np.cumsum(rng.normal(0.0, 1.0, (points, 2)), axis=0)
    cubic = index_spline(wp)
    n = points - 1
    x = np.concatenate([np.linspace(-0.7, n + 0.7, 301), np.arange(points, dtype=float)])
    quintic = PPoly(rng.normal(0.0, 1.0, (6, n, 3)), np.cumsum(rng.uniform(0.1, 2.0, n + 1)))
    xq = np.concatenate([np.linspace(quintic.x[0] - 1, quintic.x[-1] + 1, 301), quintic.x])
    for poly, at in ((cubic, x), (spline_module._jet(cubic), x), (quintic, xq)):
        assert np.array_equal(spline_module._at(poly, at), poly(at))
    assert np.array_equal(spline_module._at(cubic, 0.5), cubic(0.5))  # a scalar query
    with pytest.raises(ValueError, match="cubic and quintic"):
        spline_module._at(cubic.derivative(), x)


@pytest.mark.parametrize("reparam", ["exact", "thesis"])
def test_compiled_frame_is_the_numpy_formulas_bit_for_bit(reparam):
    # the frame kernel against the formulas written in NumPy on scipy's evaluation of the same
    # spline: r(k(s)), the unit tangent r'/|r'| ("exact") or r' ("thesis"), the tangent's
    # direction on the unwrapped branch, and the heading rate (x'y'' - y'x'') / |r'|^3 ("exact",
    # the curvature) or / |r'|^2 ("thesis"); double loop, so the heading passes 2 pi
    t = np.linspace(0.0, 4.0 * np.pi, 17)
    wp = np.stack([np.cos(t) + 0.1 * t, np.sin(t)], axis=-1)
    path = SplinePath(wp, reparam)
    s = np.concatenate([np.linspace(0.0, path.length, 997), path.arc_table, path.knots])
    if reparam == "exact":
        k_of_s = PPoly(path._k_c[..., 0], path.arc_table)
        k = np.minimum(np.maximum(k_of_s(s), 0.0), len(wp) - 1.0)
    else:
        k = s
    jet = PPoly(path._jet_c, path._jet_breaks)(k)
    r, r1, r2 = jet[:, 0:2], jet[:, 2:4], jet[:, 4:6]
    speed = np.sqrt(r1[:, 0] ** 2 + r1[:, 1] ** 2)
    cross = r1[:, 0] * r2[:, 1] - r1[:, 1] * r2[:, 0]
    raw = ATAN2(r1[:, 1], r1[:, 0])
    ref = np.interp(s, path.arc_table, path._heading_tab)
    frame = path.frame(s)
    assert np.array_equal(frame.position, r)
    assert np.array_equal(frame.heading, raw + 2.0 * np.pi * np.round((ref - raw) / (2.0 * np.pi)))
    assert frame.heading[-1] - frame.heading[0] > 3.0 * np.pi  # unwrapped over the two loops
    if reparam == "exact":
        assert np.array_equal(frame.tangent, r1 / speed[:, None])
        assert np.array_equal(frame.heading_rate, cross / POW(speed, 3.0))
    else:
        assert np.array_equal(frame.tangent, r1)
        assert np.array_equal(frame.heading_rate, cross / (r1[:, 0] ** 2 + r1[:, 1] ** 2))
    assert np.array_equal(path.derivatives(s)[0], r)


def test_compiled_slope_is_scipys_derivative_bit_for_bit():
    # the planner's turn-back test takes the index spline's tangents from ppoly_slope
    from numba import njit

    @njit
    def slopes(c, k, out):
        for m in range(k.shape[0]):
            p = min(int(k[m]), c.shape[1] - 1)
            out[m, 0] = spline_module.ppoly_slope(c, p, 0, k[m] - p)
            out[m, 1] = spline_module.ppoly_slope(c, p, 1, k[m] - p)

    rng = np.random.default_rng(5)
    wp = np.cumsum(rng.normal(0.0, 1.0, (8, 2)), axis=0)
    spline = index_spline(wp)
    k = np.concatenate([np.linspace(0.0, 7.0, 1001), np.arange(8.0)])
    out = np.empty((k.size, 2))
    slopes(np.ascontiguousarray(spline.c), k, out)
    assert np.array_equal(out, spline(k, 1))


@pytest.mark.parametrize(
    "waypoints",
    [
        [[0.0, 0.0], [1.0, 0.0], [1.2, 0.3], [0.9, 0.5], [2.0, 0.6]],
        [[0.0, 0.0], [3.0, 0.0], [3.05, 0.1], [3.0, 0.2], [0.0, 0.3]],  # refined at its tight turn
        [[0.0, 0.0], [1.0, 0.4], [1.2, 1.5], [0.3, 2.0]],
    ],
)
def test_arc_length_table_is_the_numpy_algorithm_bit_for_bit(waypoints):
    # the table's kernels against the algorithm in NumPy and scipy's PPoly: Gauss-Legendre
    # quadrature per half step, the quintic Hermite k(s), steps whose k(s) misses its middle by
    # more than 1e-7 m split in four, and the unwrapped heading of the tangents
    wp = np.array(waypoints)
    n = len(wp) - 1
    jet = spline_module._jet(natural_index_spline(wp))
    nodes, weights = np.polynomial.legendre.leggauss(5)
    k_tab = np.linspace(0.0, n, 16 * n + 1)
    jet_tab = jet(k_tab)
    for level in range(7):
        step = np.diff(k_tab)
        quarter = 0.25 * step
        centres = k_tab[:-1, None] + quarter[:, None] * np.array([1.0, 3.0])
        r1 = jet(centres[..., None] + quarter[:, None, None] * nodes)[..., 2:4]
        halves = quarter[:, None] * (np.sqrt(r1[..., 0] ** 2 + r1[..., 1] ** 2) @ weights)
        s_tab = np.concatenate([[0.0], np.cumsum(halves.sum(axis=1))])
        t1, t2 = jet_tab[:, 2:4], jet_tab[:, 4:6]
        speed = np.sqrt(t1[:, 0] ** 2 + t1[:, 1] ** 2)
        dk = 1.0 / speed
        ddk = -(t1[:, 0] * t2[:, 0] + t1[:, 1] * t2[:, 1]) / POW(speed, 4.0)
        h = np.diff(s_tab)
        d0 = k_tab[1:] - k_tab[:-1] - dk[:-1] * h - 0.5 * ddk[:-1] * h**2
        d1 = (dk[1:] - dk[:-1] - ddk[:-1] * h) * h
        d2 = (ddk[1:] - ddk[:-1]) * h**2
        c = np.stack([
            (6.0 * d0 - 3.0 * d1 + 0.5 * d2) / POW(h, 5.0),
            (-15.0 * d0 + 7.0 * d1 - d2) / POW(h, 4.0),
            (10.0 * d0 - 4.0 * d1 + 0.5 * d2) / POW(h, 3.0),
            0.5 * ddk[:-1], dk[:-1], k_tab[:-1],
        ])  # fmt: skip
        k_of_s = PPoly(c, s_tab)
        if level == 6:
            break
        middle = k_tab[:-1] + 0.5 * step
        r1 = jet(middle)[:, 2:4]
        miss = np.abs(k_of_s(s_tab[:-1] + halves[:, 0]) - middle)
        bad = np.flatnonzero(miss * np.sqrt(r1[:, 0] ** 2 + r1[:, 1] ** 2) > 1e-7)
        if not bad.size:
            break
        new = (k_tab[bad, None] + step[bad, None] * np.array([0.25, 0.5, 0.75])).ravel()
        k_tab = np.sort(np.concatenate([k_tab, new]), kind="stable")
        jet_tab = jet(k_tab)
    path = SplinePath(wp)
    assert np.array_equal(path.arc_table, s_tab) and path.length == s_tab[-1]
    assert np.array_equal(path._k_c[..., 0], c)
    raw = ATAN2(jet_tab[:, 3], jet_tab[:, 2])
    turn = np.diff(raw)
    turn -= (2.0 * np.pi) * np.round(turn / (2.0 * np.pi))
    assert np.array_equal(path._heading_tab, np.concatenate([raw[:1], raw[0] + np.cumsum(turn)]))


def test_scalar_queries_give_scalars():
    path = SplinePath(np.array(EXAMPLES["lane_change"]))
    for value in (path.heading(0.3), path.heading_rate(0.3), path.curvature(0.3)):
        assert isinstance(value, np.floating)
    frame = path.frame(0.3)
    assert isinstance(frame.heading, np.floating) and frame.position.shape == (2,)
