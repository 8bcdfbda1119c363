"""The env's per-episode tables against the spline and reference they are sampled from.

:class:`~robotino_gym.envs.tables.EpisodeTables` reads the path and the reference by cubic
Hermite interpolation of samples; here every packaged track is compared with
:class:`~robotino_gym.trajectory.SplinePath` and the
:class:`~robotino_gym.trajectory.ReferenceTrajectory` themselves (the oracles) at random
arc lengths and times, and the tables' nearest-point search with ``SplinePath.project``.
The bounds are the module docstring's.
"""

from __future__ import annotations

import numpy as np
import pytest

from robotino_gym.envs import kernels
from robotino_gym.envs.tables import EpisodeTables
from robotino_gym.envs.tasks import TaskSource

#: The documented interpolation bounds on the packaged tracks (measured worst: 1.4e-6 m,
#: 1.2e-4 rad on the path, 8.9e-8 m and 3.3e-5 rad on the reference).
PATH_BOUND, HEADING_BOUND = 2e-6, 2e-4  # [m], [rad]
REFERENCE_BOUND, REFERENCE_HEADING_BOUND = 1e-7, 5e-5  # [m], [rad]


def _episodes():
    for name in ("examples", "thesis", "validation"):
        source = TaskSource(
            name,
            v_max=None,
            a_max=None,
            profile="sinoid",
            a_lat_max=None,
            reparam="exact",
            randomize_facings=False,
            clearance=0.05,
        )
        for i in range(len(source.tracks)):
            yield source, source.sample(np.random.default_rng(i), track=i)


@pytest.fixture(scope="module")
def tables():
    out = []
    for source, episode in _episodes():
        table = EpisodeTables(1, 0.02, len(source.field.obstacles))
        table.write(0, episode)
        out.append((episode, table))
    return out


def test_path_table_against_the_spline(tables):
    rng = np.random.default_rng(0)
    for episode, table in tables:
        path = episode.path
        s = rng.uniform(0.0, path.length, 4000)
        xy, phi, tangent = table.path_at(np.zeros(s.size, dtype=np.int64), s)
        assert np.abs(xy - path.position(s)).max() < PATH_BOUND, episode.name
        assert np.abs(phi - path.heading(s)).max() < HEADING_BOUND, episode.name
        assert np.abs(tangent - path.tangent(s)).max() < 10 * HEADING_BOUND, episode.name
        # the grid points themselves are reproduced exactly
        grid = np.arange(table.n_path[0]) * table.spacing[0]
        xy, _, _ = table.path_at(np.zeros(grid.size, dtype=np.int64), grid)
        np.testing.assert_allclose(xy, path.position(grid), rtol=0, atol=1e-12)


def test_reference_table_against_the_reference(tables):
    rng = np.random.default_rng(1)
    for episode, table in tables:
        ref = episode.reference
        tau = rng.uniform(0.0, ref.duration, 4000)
        pose, _ = table.reference_at(np.zeros(tau.size, dtype=np.int64), tau)
        want = ref.pose(tau)
        assert np.abs(pose[:, :2] - want[:, :2]).max() < REFERENCE_BOUND, episode.name
        assert np.abs(pose[:, 2] - want[:, 2]).max() < REFERENCE_HEADING_BOUND, episode.name
        # on the control grid pose and velocity are the reference's samples
        grid = np.arange(table.n_ref[0]) * table.dt
        pose, vel = table.reference_at(np.zeros(grid.size, dtype=np.int64), grid)
        sample = ref.sample(table.dt)
        np.testing.assert_array_equal(pose, sample.pose)
        np.testing.assert_array_equal(vel, sample.velocity)


def test_projection_against_the_spline(tables):
    """Points up to 5 cm off the path, searched from guesses up to 3 cm off: the arc length and
    the distance agree with ``SplinePath.project`` (refined to machine precision)."""
    rng = np.random.default_rng(2)
    n = 2000
    for episode, table in tables:
        path = episode.path
        s_true = rng.uniform(0.1, path.length - 0.1, n)
        point, d1, _ = path.derivatives(s_true)
        normal = np.stack([-d1[:, 1], d1[:, 0]], axis=-1) / np.linalg.norm(d1, axis=-1)[:, None]
        points = point + rng.uniform(-0.05, 0.05, n)[:, None] * normal
        guess = s_true + rng.uniform(-0.03, 0.03, n)
        s, d = table.project(np.zeros(n, dtype=np.int64), points, guess, 0.15)
        s_oracle = path.project(points, guess, 0.15)
        d_oracle = np.linalg.norm(path.position(s_oracle) - points, axis=-1)
        assert np.abs(s - s_oracle).max() < 10 * PATH_BOUND, episode.name
        assert np.abs(d - d_oracle).max() < PATH_BOUND, episode.name


def test_collision_test_against_the_field_clearance(tables):
    """The step's collision test (``EpisodeTables.collides``, which skips the rectangles out of
    reach) equals the least clearance below the radius, exactly: against the compiled
    clearance of all rectangles and walls, and against ``LLSFField.clearance`` off the ties.
    Points are drawn over the field and, densely, around each rectangle and along the walls."""
    rng = np.random.default_rng(3)
    radius = 0.185
    source, _ = next(_episodes())
    field = source.field
    boxes = field.boxes
    around = [
        c + rng.uniform(-1, 1, (400, 2)) * (h.max() + radius + 0.05)
        for c, h in zip(boxes.centers, boxes.half, strict=True)
    ]
    points = np.concatenate([rng.uniform(-0.1, field.side + 0.1, (8000, 2)), *around])
    for _, table in tables[:3]:
        rows = np.zeros(len(points), dtype=np.int64)
        hit = table.collides(rows, points, np.full(len(points), np.inf), radius)
        least = np.array([kernels.clearance(table.boxes, 0, field.side, x, y) for x, y in points])
        np.testing.assert_array_equal(hit, least < radius)
        oracle = field.clearance(points)[0]
        clear = np.abs(oracle - radius) > 1e-9
        np.testing.assert_array_equal(hit[clear], oracle[clear] < radius)
        assert 0.05 < hit.mean() < 0.95
