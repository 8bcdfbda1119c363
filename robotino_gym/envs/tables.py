"""Per-episode lookup tables of the reference and the path, for a batch of episodes.

At reset an episode's reference is sampled once, exactly, on the control grid ``t_k = k dt``
(:meth:`ReferenceTrajectory.sample`) and its path on a uniform arc-length grid; every step then
reads these tables with cubic Hermite interpolation (values and derivatives are both stored, so
grid points are reproduced exactly and the interpolation error between them is of order
``h^4``: on the packaged tracks below 2e-6 m and 2e-4 rad for the path at its 2 cm spacing,
below 1e-7 m and 5e-5 rad for the reference pose between control steps; see
``tests/test_envs_tables.py``). The tables are padded arrays with one row per
episode (a row's metadata in ``meta``, its sample counts in ``counts``, its obstacles in
``boxes``), read by the compiled kernels of :mod:`robotino_gym.envs.kernels` for one robot at a
time, so one code path serves the single and the batch environment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from robotino_gym._jit import CONTRACT
from robotino_gym.envs import kernels
from robotino_gym.envs.tasks import Episode
from robotino_gym.field import Boxes

#: Arc-length spacing of the path table [m].
PATH_SPACING = 0.02
# the path table's columns of (x, y, phi) and of their derivatives d/ds
_VALUE_COLUMNS = (0, 1, 4)
_SLOPE_COLUMNS = (2, 3, 5)


@dataclass
class EpisodeTables:
    """Padded tables for ``rows`` episodes (tasks); grown on demand for longer episodes.

    Reference table ``ref`` ``(rows, K, 6)``: pose ``(x, y, phi)`` and world velocity
    ``(x_dot, y_dot, phi_dot)`` at ``t_k = k dt``, padded with the final rest pose.
    Path table ``path`` ``(rows, M, 6)``: ``(x, y, dx/ds, dy/ds, phi, dphi/ds)`` at
    ``s_j = j h_row`` (``dr/ds`` is a unit vector for the exact re-parametrisation only), and
    ``coef`` ``(rows, M - 1, 4, 3)``: the same Hermite cubics of ``(x, y, phi)`` in power form
    over ``u in [0, 1]`` per interval, so evaluating them is a Horner scheme.

    Queries take ``rows``: the table row of each robot (any shape that broadcasts with the
    query's other arguments). Several robots may share a row (a task pool).
    """

    rows: int
    dt: float
    n_boxes: int

    def __post_init__(self) -> None:
        r = self.rows
        self.ref = np.zeros((r, 2, 6))
        self.path = np.zeros((r, 2, 6))
        self.coef = np.zeros((r, 1, 4, 3))
        # valid reference and path samples per row (kernels.N_REF, N_PATH)
        self.counts = np.ones((r, 2), dtype=np.int64)
        self.counts[:, kernels.N_PATH] = 2
        self.meta = np.ones((r, len(kernels.META_FIELDS)))  # columns: kernels.META_FIELDS
        self.meta[:, kernels.M_SIDE] = 5.6
        self.meta[:, kernels.M_CLEARANCE] = 0.0
        self.meta[:, kernels.M_GOAL_X : kernels.M_GOAL_Y + 1] = 0.0
        # rectangles: centre, half sizes, cos and sin of the angle (kernels.B_CX, ...)
        self.boxes = np.zeros((r, self.n_boxes, 6))
        self.boxes[..., kernels.B_COS] = 1.0
        self.episodes: list[Episode | None] = [None] * r

    # views of the per-row columns
    @property
    def n_ref(self) -> NDArray[np.int64]:
        return self.counts[:, kernels.N_REF]

    @property
    def n_path(self) -> NDArray[np.int64]:
        return self.counts[:, kernels.N_PATH]

    @property
    def spacing(self) -> NDArray[np.float64]:
        """Arc-length spacing of each row's path table [m]."""
        return self.meta[:, kernels.M_SPACING]

    @property
    def length(self) -> NDArray[np.float64]:
        """Path length of each row [m]."""
        return self.meta[:, kernels.M_LENGTH]

    @property
    def duration(self) -> NDArray[np.float64]:
        """Planned duration of each row's reference [s]."""
        return self.meta[:, kernels.M_DURATION]

    @property
    def path_clearance(self) -> NDArray[np.float64]:
        """Least distance of each row's path to an obstacle [m]."""
        return self.meta[:, kernels.M_CLEARANCE]

    @property
    def goal(self) -> NDArray[np.float64]:
        return self.meta[:, kernels.M_GOAL_X : kernels.M_GOAL_Y + 1]

    # ------------------------------------------------------------------ writing
    def write(self, row: int, episode: Episode) -> None:
        """Sample ``episode``'s reference and path into ``row``, with its field's obstacles."""
        reference, field = episode.reference, episode.field
        sample = reference.sample(self.dt)
        k = sample.t.shape[0]
        path = reference.path
        m = max(2, math.ceil(path.length / PATH_SPACING) + 1)
        s = np.linspace(0.0, path.length, m)
        self._grow(k, m)
        self.ref[row, :k, :3] = sample.pose
        self.ref[row, :k, 3:] = sample.velocity
        self.ref[row, k:, :3] = sample.pose[-1]
        self.ref[row, k:, 3:] = 0.0
        self.n_ref[row] = k
        frame = path.frame(s)
        self.path[row, :m, :2] = frame.position
        self.path[row, :m, 2:4] = frame.tangent
        self.path[row, :m, 4] = frame.heading
        self.path[row, :m, 5] = frame.heading_rate
        self.path[row, m:] = self.path[row, m - 1]
        self.path[row, m:, 2:4] = 0.0
        self.path[row, m:, 5] = 0.0
        self.n_path[row] = m
        self.spacing[row] = path.length / (m - 1)
        _power_form(self.path, row, float(self.spacing[row]), self.coef)
        self.length[row] = path.length
        self.duration[row] = reference.duration
        self.goal[row] = frame.position[-1]  # s[-1] is the length
        boxes: Boxes = field.boxes
        self.boxes[row, :, kernels.B_CX : kernels.B_CY + 1] = boxes.centers
        self.boxes[row, :, kernels.B_HX : kernels.B_HY + 1] = boxes.half
        self.boxes[row, :, kernels.B_COS] = boxes.cos
        self.boxes[row, :, kernels.B_SIN] = boxes.sin
        self.meta[row, kernels.M_SIDE] = field.side
        # the distance to obstacles is 1-Lipschitz along the path: between samples h apart it
        # is at least the samples' minimum minus h / 2
        d = _least_clearance(self.boxes, row, field.side, self.path, m)
        self.path_clearance[row] = d - 0.6 * self.spacing[row]  # |dr/ds| <= 1.2
        self.episodes[row] = episode

    def _grow(self, k: int, m: int) -> None:
        if k > self.ref.shape[1]:
            pad = self.ref[:, -1:, :].repeat(k - self.ref.shape[1], axis=1)
            pad[..., 3:] = 0.0
            self.ref = np.concatenate([self.ref, pad], axis=1)
        if m > self.path.shape[1]:
            old = self.coef.shape[1]
            pad = self.path[:, -1:, :].repeat(m - self.path.shape[1], axis=1)
            pad[..., 2:4] = 0.0
            pad[..., 5] = 0.0
            self.path = np.concatenate([self.path, pad], axis=1)
            coef = np.zeros((self.rows, m - 1, 4, 3))
            coef[:, :old] = self.coef
            coef[:, old:, 0] = self.path[:, old : m - 1][..., [0, 1, 4]]
            self.coef = coef

    # ------------------------------------------------------------------ reading
    # The environments read the tables in their compiled step (robotino_gym.envs.kernels);
    # these are the same kernels over arrays of queries, for analysis and tests.
    def reference_at(self, rows: ArrayLike, tau: ArrayLike) -> tuple[NDArray, NDArray]:
        """Reference pose and world velocity ``(..., 3)`` at reference times ``tau``
        (:func:`robotino_gym.envs.kernels.reference_at`; ``rows`` and ``tau`` broadcast)."""
        r, t = np.broadcast_arrays(np.asarray(rows, dtype=np.int64), np.asarray(tau, dtype=float))
        out = np.empty((*r.shape, 6))
        _reference_rows(self.ref, self.n_ref, self.dt, r.ravel(), t.ravel(), out.reshape(-1, 6))
        return out[..., :3], out[..., 3:]

    def path_at(self, rows: ArrayLike, s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """Path position ``(..., 2)``, heading ``(...)`` and unit tangent ``(..., 2)`` at ``s``,
        clamped to ``[0, length]`` (:func:`robotino_gym.envs.kernels.path_at`)."""
        r, q = np.broadcast_arrays(np.asarray(rows, dtype=np.int64), np.asarray(s, dtype=float))
        out = np.empty((*r.shape, 5))
        _path_rows(self.coef, self.meta, self.counts, r.ravel(), q.ravel(), out.reshape(-1, 5))
        return out[..., :2], out[..., 2], out[..., 3:]

    def project(
        self, rows: ArrayLike, points: ArrayLike, s_guess: ArrayLike, window: float
    ) -> tuple[NDArray, NDArray]:
        """Nearest path point to ``points`` ``(N, 2)``, continued from ``s_guess`` ``(N,)``,
        Newton steps limited to ``window`` [m] (:func:`robotino_gym.envs.kernels.project`).
        Returns the arc length ``(N,)`` and the distance ``(N,)``."""
        p = np.asarray(points, dtype=float)
        n = p.shape[0]
        r = np.broadcast_to(np.asarray(rows, dtype=np.int64), (n,))
        guess = np.broadcast_to(np.asarray(s_guess, dtype=float), (n,))
        out = np.empty((n, 2))
        _project_rows(self.coef, self.meta, self.counts, r, p, guess, float(window), out)
        return out[:, 0], out[:, 1]

    def collides(
        self, rows: ArrayLike, points: ArrayLike, deviation: ArrayLike, radius: float
    ) -> NDArray[np.bool_]:
        """Whether a disk of ``radius`` at ``points`` ``(N, 2)`` touches an obstacle of its row's
        field. ``deviation`` ``(N,)`` is each point's distance from its path: a point closer to
        the path than the path's clearance minus ``radius`` cannot collide (triangle
        inequality), so only the others are checked against the rectangles and walls."""
        p = np.asarray(points, dtype=float)
        n = p.shape[0]
        r = np.broadcast_to(np.asarray(rows, dtype=np.int64), (n,))
        dev = np.broadcast_to(np.asarray(deviation, dtype=float), (n,))
        out = np.zeros(n, dtype=np.bool_)
        _collide_rows(self.boxes, self.meta, r, p, dev, float(radius), out)
        return out


@njit(cache=True, **CONTRACT)
def _least_clearance(boxes, row, side, path, m):
    """Least clearance (:func:`robotino_gym.envs.kernels.clearance`) of the first ``m`` path
    samples of ``row``."""
    d = np.inf
    for j in range(m):
        d = min(d, kernels.clearance(boxes, row, side, path[row, j, 0], path[row, j, 1]))
    return d


@njit(cache=True, **CONTRACT)
def _reference_rows(ref, n_ref, dt, rows, tau, out):
    for i in range(rows.shape[0]):
        r = rows[i]
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = kernels.reference_at(
            ref, r, n_ref[r], dt, tau[i]
        )


@njit(cache=True, **CONTRACT)
def _path_rows(coef, meta, counts, rows, s, out):
    for i in range(rows.shape[0]):
        r = rows[i]
        spacing, length = meta[r, kernels.M_SPACING], meta[r, kernels.M_LENGTH]
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4] = kernels.path_at(
            coef, r, spacing, length, counts[r, kernels.N_PATH], s[i]
        )


@njit(cache=True, **CONTRACT)
def _project_rows(coef, meta, counts, rows, points, guess, window, out):
    for i in range(rows.shape[0]):
        r = rows[i]
        spacing, length = meta[r, kernels.M_SPACING], meta[r, kernels.M_LENGTH]
        out[i, 0], out[i, 1] = kernels.project(
            coef, r, spacing, length, counts[r, kernels.N_PATH], points[i, 0], points[i, 1],
            guess[i], window,
        )  # fmt: skip


@njit(cache=True, **CONTRACT)
def _collide_rows(boxes, meta, rows, points, deviation, radius, out):
    for i in range(rows.shape[0]):
        r = rows[i]
        if deviation[i] > meta[r, kernels.M_CLEARANCE] - radius:
            side = meta[r, kernels.M_SIDE]
            out[i] = kernels.collides(boxes, r, side, points[i, 0], points[i, 1], radius)


@njit(cache=True, error_model="numpy")
def _power_form(path, row, h, coef):
    """The Hermite cubics of ``path[row]``'s ``(x, y, phi)`` between neighbouring samples ``h``
    apart, in power form over ``u in [0, 1]``, into ``coef[row]`` ``(intervals, 4, 3)``: the
    values, ``h`` times the derivatives, and the two coefficients that meet the other end.
    (No fast-math flag: the same numbers as the formulas in NumPy.)"""
    for j in range(coef.shape[1]):
        for d in range(3):
            p0, p1 = path[row, j, _VALUE_COLUMNS[d]], path[row, j + 1, _VALUE_COLUMNS[d]]
            m0 = h * path[row, j, _SLOPE_COLUMNS[d]]
            m1 = h * path[row, j + 1, _SLOPE_COLUMNS[d]]
            coef[row, j, 0, d] = p0
            coef[row, j, 1, d] = m0
            coef[row, j, 2, d] = 3.0 * (p1 - p0) - 2.0 * m0 - m1
            coef[row, j, 3, d] = 2.0 * (p0 - p1) + m0 + m1
