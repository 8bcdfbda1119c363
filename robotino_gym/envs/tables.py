"""Per-episode lookup tables of the reference and the path, for a batch of episodes.

At reset an episode's reference is sampled once, exactly, on the control grid ``t_k = k dt``
(:meth:`ReferenceTrajectory.sample`) and its path on a uniform arc-length grid; every step then
reads these tables with cubic Hermite interpolation (values and derivatives are both stored, so
grid points are reproduced exactly and the interpolation error between them is of order
``h^4``: on the packaged tracks below 2e-6 m and 2e-4 rad for the path at its 2 cm spacing,
below 1e-7 m and 5e-5 rad for the reference pose between control steps; see
``tests/test_envs_tables.py``). The tables are padded arrays with one row per
episode, so a batch of robots on different tasks is served by a few fancy-indexing operations and
one code path serves the single and the batch environment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robotino_gym.envs.tasks import Episode
from robotino_gym.field import Boxes
from robotino_gym.field.geometry import wall_distance

#: Arc-length spacing of the path table [m].
PATH_SPACING = 0.02


def hermite(
    p0: NDArray, m0: NDArray, p1: NDArray, m1: NDArray, u: NDArray, h: float | NDArray
) -> tuple[NDArray, NDArray]:
    """Cubic Hermite interpolation and its derivative.

    ``p0, p1`` values and ``m0, m1`` derivatives (per unit of the parameter) at the ends of an
    interval of length ``h``; ``u`` in [0, 1] the position in it (broadcast against the values'
    trailing axes by the caller). Returns the value and the derivative per unit of the parameter.
    """
    u2 = u * u
    u3 = u2 * u
    h00 = 2 * u3 - 3 * u2 + 1
    h10 = u3 - 2 * u2 + u
    h01 = -2 * u3 + 3 * u2
    h11 = u3 - u2
    value = h00 * p0 + h10 * h * m0 + h01 * p1 + h11 * h * m1
    d00 = 6 * u2 - 6 * u
    d10 = 3 * u2 - 4 * u + 1
    d11 = 3 * u2 - 2 * u
    slope = (d00 * p0 - d00 * p1) / h + d10 * m0 + d11 * m1
    return value, slope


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
        self.n_ref = np.ones(r, dtype=np.int64)  # valid samples per row
        self.n_path = np.full(r, 2, dtype=np.int64)
        self.spacing = np.ones(r)
        self.length = np.ones(r)
        self.duration = np.ones(r)
        self.goal = np.zeros((r, 2))
        self.side = np.full(r, 5.6)
        self.path_clearance = np.zeros(r)  # least distance of the path to an obstacle [m]
        self.box_centers = np.zeros((r, self.n_boxes, 2))
        self.box_half = np.zeros((r, self.n_boxes, 2))
        self.box_cos = np.ones((r, self.n_boxes))
        self.box_sin = np.zeros((r, self.n_boxes))
        self.episodes: list[Episode | None] = [None] * r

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
        self.path[row, :m, :2] = path.position(s)
        self.path[row, :m, 2:4] = path.tangent(s)
        self.path[row, :m, 4] = path.heading(s)
        self.path[row, :m, 5] = path.heading_rate(s)
        self.path[row, m:] = self.path[row, m - 1]
        self.path[row, m:, 2:4] = 0.0
        self.path[row, m:, 5] = 0.0
        self.n_path[row] = m
        self.spacing[row] = path.length / (m - 1)
        self.coef[row] = _power_form(self.path[row], self.spacing[row], self.coef.shape[1])
        self.length[row] = path.length
        self.duration[row] = reference.duration
        self.goal[row] = path.position(path.length)
        boxes: Boxes = field.boxes
        self.box_centers[row] = boxes.centers
        self.box_half[row] = boxes.half
        self.box_cos[row] = boxes.cos
        self.box_sin[row] = boxes.sin
        self.side[row] = field.side
        # the distance to obstacles is 1-Lipschitz along the path: between samples h apart it
        # is at least the samples' minimum minus h / 2
        d = field.clearance(self.path[row, :m, :2])[0]
        self.path_clearance[row] = float(d.min()) - 0.6 * self.spacing[row]  # |dr/ds| <= 1.2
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
    def reference_at(self, rows: NDArray, tau: NDArray) -> tuple[NDArray, NDArray]:
        """Reference pose and world velocity ``(..., 3)`` at reference times ``tau``.

        ``rows`` and ``tau`` broadcast (e.g. ``rows[:, None]`` with a ``(N, K)`` preview grid).
        Times beyond the end give the goal at rest. Grid times read the table directly; between
        grid points the pose is the Hermite cubic of pose and velocity, the velocity linear.
        """
        x = np.asarray(tau, dtype=float) / self.dt
        k = np.rint(x)
        on_grid = np.abs(x - k) < 1e-6
        x = np.where(on_grid, k, x)
        cap = self.ref.shape[1]
        flat = self.ref.reshape(-1, 6)
        j = np.clip(np.floor(x).astype(np.int64), 0, self.n_ref[rows] - 1)
        base = np.asarray(rows) * cap
        a = np.take(flat, base + j, axis=0)  # take: a faster gather than fancy indexing
        if np.all(on_grid):
            return a[..., :3], a[..., 3:]
        u = np.clip(x - j, 0.0, 1.0)[..., None]
        b = np.take(flat, base + np.minimum(j + 1, cap - 1), axis=0)
        pose, _ = hermite(a[..., :3], a[..., 3:], b[..., :3], b[..., 3:], u, self.dt)
        vel = a[..., 3:] + u * (b[..., 3:] - a[..., 3:])
        return pose, vel

    def _cubics(self, rows: NDArray, j: NDArray) -> NDArray:
        """The ``(..., 4, 3)`` coefficients of interval ``j`` of each row."""
        cap = self.coef.shape[1]
        return np.take(self.coef.reshape(-1, 4, 3), np.asarray(rows) * cap + j, axis=0)

    def path_at(self, rows: NDArray, s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Path position ``(..., 2)``, heading ``(...)`` and unit tangent ``(..., 2)`` at ``s``.

        ``s`` is clamped to ``[0, length]``; ``rows`` broadcasts against ``s``.
        """
        j, u = self._interval(rows, s)
        value, slope = _horner(self._cubics(rows, j), u)
        tangent = slope[..., :2]
        tangent = tangent / np.sqrt(np.sum(tangent * tangent, axis=-1, keepdims=True))
        return value[..., :2], value[..., 2], tangent

    def _interval(self, rows: NDArray, s: NDArray) -> tuple[NDArray, NDArray]:
        h = self.spacing[rows]
        x = np.clip(np.asarray(s, dtype=float), 0.0, self.length[rows]) / h
        j = np.minimum(np.floor(x).astype(np.int64), self.n_path[rows] - 2)
        return j, x - j

    def project(
        self, rows: NDArray, points: NDArray, s_guess: NDArray, window: float
    ) -> tuple[NDArray, NDArray]:
        """Nearest path point to ``points`` ``(N, 2)``, continued from ``s_guess``.

        Newton steps on ``g(s) = <c(s) - p, c'(s)> = 0`` starting at ``s_guess``, each limited to
        ``window`` [m] so the search stays on the local branch of a self-crossing path (the
        caller passes last step's arc length; a robot moves a few centimetres per step).
        Returns the arc length ``(N,)`` and the distance ``(N,)``.
        """
        h = self.spacing[rows]
        length = self.length[rows]
        s = np.clip(np.asarray(s_guess, dtype=float), 0.0, length)
        px, py = points[:, 0], points[:, 1]
        for _ in range(2):
            j, u = self._interval(rows, s)
            c = self._cubics(rows, j)[..., :2]
            value, d1 = _horner(c, u)
            d2 = 2.0 * c[:, 2] + 6.0 * c[:, 3] * u[:, None]
            rx, ry = value[:, 0] - px, value[:, 1] - py
            g = rx * d1[:, 0] + ry * d1[:, 1]
            speed2 = d1[:, 0] ** 2 + d1[:, 1] ** 2
            # beyond the centre of curvature g is not convex: fall back to a gradient step
            dg = np.maximum(speed2 + rx * d2[:, 0] + ry * d2[:, 1], 0.2 * speed2)
            du = np.clip(-g / dg, -window / h, window / h)
            s_new = np.clip(s + du * h, 0.0, length)
            du = (s_new - s) / h
            s = s_new
        # the point at the last step's result, to first order in the last (tiny) correction
        x = value[:, 0] + d1[:, 0] * du - px
        y = value[:, 1] + d1[:, 1] * du - py
        return s, np.hypot(x, y)

    def collides(
        self, rows: NDArray, points: NDArray, deviation: NDArray, radius: float
    ) -> NDArray[np.bool_]:
        """Whether a disk of ``radius`` at ``points`` ``(N, 2)`` touches an obstacle of its row's
        field. ``deviation`` ``(N,)`` is each point's distance from its path: a point closer to
        the path than the path's clearance minus ``radius`` cannot collide (triangle
        inequality), so only the others are checked against the rectangles and walls."""
        hit = np.zeros(len(points), dtype=bool)
        near = np.flatnonzero(deviation > self.path_clearance[rows] - radius)
        if near.size:
            r = np.asarray(rows)[near]
            boxes = Boxes(
                names=(),
                centers=self.box_centers[r],
                half=self.box_half[r],
                cos=self.box_cos[r],
                sin=self.box_sin[r],
            )
            p = points[near]
            d = np.minimum(
                boxes.signed_distance(p).min(axis=-1), wall_distance(p, self.side[r]).min(axis=-1)
            )
            hit[near] = d < radius
        return hit


def _power_form(path: NDArray, h: float, intervals: int) -> NDArray:
    """Power-basis coefficients ``(intervals, 4, 3)`` of the Hermite cubics of one path row."""
    p0 = path[:-1][:intervals][..., [0, 1, 4]]
    p1 = path[1:][:intervals][..., [0, 1, 4]]
    m0 = h * path[:-1][:intervals][..., [2, 3, 5]]
    m1 = h * path[1:][:intervals][..., [2, 3, 5]]
    coef = np.empty((p0.shape[0], 4, 3))
    coef[:, 0] = p0
    coef[:, 1] = m0
    coef[:, 2] = 3.0 * (p1 - p0) - 2.0 * m0 - m1
    coef[:, 3] = 2.0 * (p0 - p1) + m0 + m1
    out = np.zeros((intervals, 4, 3))
    out[: coef.shape[0]] = coef
    out[coef.shape[0] :, 0] = path[-1, [0, 1, 4]]
    return out


def _horner(coef: NDArray, u: NDArray) -> tuple[NDArray, NDArray]:
    """Value and derivative w.r.t. ``u`` of cubics ``coef`` ``(..., 4, D)`` at ``u`` ``(...)``."""
    uu = np.asarray(u)[..., None]
    c0, c1, c2, c3 = coef[..., 0, :], coef[..., 1, :], coef[..., 2, :], coef[..., 3, :]
    value = ((c3 * uu + c2) * uu + c1) * uu + c0
    slope = (3.0 * c3 * uu + 2.0 * c2) * uu + c1
    return value, slope
