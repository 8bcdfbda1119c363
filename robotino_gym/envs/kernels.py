"""The compiled per-step path of the Robotino environments: one robot's step as scalar Numba
kernels, and the batch step as a parallel loop over robots.

:func:`step_robot` advances one robot by one control period: action to plant input, plant
(:func:`robotino_gym.model.kernels.plant_step`), sensors, reference and path lookup, errors,
termination, reward terms, metrics and the observation frame. :func:`step_robots` loops over a
range of robots on the calling thread (the single environment, and batches below
:data:`PARALLEL_MIN` robots), :func:`step_batch` hands chunks of :data:`CHUNK` robots to it on
Numba's thread pool (the vector environment and the SB3 adapter from :data:`PARALLEL_MIN` robots
on); robot ``i``'s numbers depend on robot ``i``'s arrays only, so a robot behaves the same alone
and in any batch. Each step writes the robot's column of a report (:data:`REPORT_FIELDS` and
:data:`FLAG_FIELDS`): reward, termination and the values the environments' ``infos`` give.

The step's large helpers are marked ``inline="always"``: Numba inlines them at its IR level, so
the step compiles as one function instead of calls that each pass about 20 array structs per
robot (1.5-1.9x faster, at about 1.4x the compile time). The motor plant's integrator stays a
call: inlining it as well nearly doubled the compile time. The robot loops prefetch the table
lines of the robot :data:`PREFETCH_AHEAD` places ahead (:func:`prefetch_tables`), a hint that
changes no value.

:func:`step_robots` is compiled without Numba's reference counting
(:data:`robotino_gym._jit.UNCOUNTED`): it allocates nothing and only indexes arrays
its caller holds. With counting, every array handed to the inlined per-robot functions was
counted up and down once per robot, some forty atomic operations per robot step on counters the
threads share. Every function it hands arrays to is inlined or compiled without counting itself
(``**UNCOUNTED``): a separately compiled function is shared by all its callers and counts if it
was compiled for one that does (``test_step_kernel_counts_no_references`` checks the step's
code).

The state is data: the arrays of :class:`robotino_gym.envs.batch.BatchCore` (plant state,
:data:`ROBOT_FIELDS` columns, :data:`INT_FIELDS` columns, latency buffer, previous action,
localisation noise), the padded episode tables of :class:`robotino_gym.envs.tables.EpisodeTables`
and two configuration vectors, ``icfg`` (integer codes, :data:`ICFG`) and ``cfg`` (floats,
:data:`CFG`), resolved once when the environment is built. The plant vectors ``plant`` have a
row per robot when plants are randomised, else one row that all robots read. Nothing here
validates: the public ``step`` of the environments checks the action once.

The step divides as little as it can: a division costs several multiplications' time and
stalls what depends on it, so a divisor used more than once is multiplied by its reciprocal
instead (dt's and the path's sample spacing's computed once where the compiler sees them
repeated; those of pi and the reward's scales folded when it compiles).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from llvmlite import ir
from numba import config, njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from robotino_gym._jit import CONTRACT, UNCOUNTED
from robotino_gym.control.cascade import cascade_command
from robotino_gym.field.geometry import box_distance
from robotino_gym.metrics import N_SUMS, accumulate, summarise
from robotino_gym.model import plants
from robotino_gym.model.kernels import body_twist, plant_step_from, wrap
from robotino_gym.model.odometry import dead_reckoning_step


def _names(*names: str) -> dict[str, int]:
    return {name: i for i, name in enumerate(names)}


#: Columns of the per-robot float state ``robot`` ``(N, len(ROBOT_FIELDS))``: reference clock
#: ``tau`` [s], arc lengths of the true and the estimated pose, path deviation and tracking
#: error (of the true pose) [m], pose estimate, cosine and sine of the heading the last
#: observation frame was taken in (the estimate's with odometry, else the true heading's),
#: encoder angles at the last reading, odometry calibration, measured twist, reference pose and
#: velocity, progress, arrival time (NaN before), time limit, and the metrics' running sums
#: (:data:`robotino_gym.metrics.SUMS`).
ROBOT_FIELDS = _names(
    "tau",
    "s_true",
    "s_est",
    "deviation",
    "tracking_error",
    "est_x",
    "est_y",
    "est_phi",
    "frame_cos",
    "frame_sin",
    "wheel_1",
    "wheel_2",
    "wheel_3",
    "odo_scale_1",
    "odo_scale_2",
    "odo_scale_3",
    "twist_u",
    "twist_v",
    "twist_w",
    "ref_x",
    "ref_y",
    "ref_phi",
    "ref_vx",
    "ref_vy",
    "ref_w",
    "progress",
    "arrival_time",
    "time_limit",
    "sums",
)
# the columns the kernels read, by name (a three-vector by its first column)
R_TAU, R_S_TRUE, R_S_EST = ROBOT_FIELDS["tau"], ROBOT_FIELDS["s_true"], ROBOT_FIELDS["s_est"]
R_DEV, R_TRACKING = ROBOT_FIELDS["deviation"], ROBOT_FIELDS["tracking_error"]
R_EST, R_WHEEL = ROBOT_FIELDS["est_x"], ROBOT_FIELDS["wheel_1"]
R_FRAME_COS, R_FRAME_SIN = ROBOT_FIELDS["frame_cos"], ROBOT_FIELDS["frame_sin"]
R_ODO_SCALE, R_TWIST = ROBOT_FIELDS["odo_scale_1"], ROBOT_FIELDS["twist_u"]
R_REF, R_VEL, R_PROGRESS = ROBOT_FIELDS["ref_x"], ROBOT_FIELDS["ref_vx"], ROBOT_FIELDS["progress"]
R_ARRIVAL, R_TIME_LIMIT = ROBOT_FIELDS["arrival_time"], ROBOT_FIELDS["time_limit"]
R_SUMS = ROBOT_FIELDS["sums"]
# the plant state's pose, twist and wheel-angle columns (a three-vector by its first column)
S_POSE, S_TWIST, S_WHEELS = plants.POSE.start, plants.TWIST.start, plants.WHEEL_ANGLES.start
ROBOT_SIZE = R_SUMS + N_SUMS

#: Columns of the per-robot integer state ``ints``: control steps since the reset, table row,
#: localisation fixes used, clean episode, collision, episode over.
INT_FIELDS = _names("steps", "row", "fixes", "clean", "collision", "done")
I_STEPS, I_ROW, I_FIXES = INT_FIELDS["steps"], INT_FIELDS["row"], INT_FIELDS["fixes"]
I_CLEAN, I_COLLISION, I_DONE = INT_FIELDS["clean"], INT_FIELDS["collision"], INT_FIELDS["done"]
INT_SIZE = len(INT_FIELDS)

#: The step kernels' report of each robot's last step, two arrays the caller allocates per step
#: (the environments return their rows as they are): ``report`` ``(REPORT_SIZE, N)`` float64
#: with the reward, the tracking error and the path deviation [m], and ``flags``
#: ``(FLAG_SIZE, N)`` bool with terminated, truncated, collision and arrival.
REPORT_FIELDS = _names("reward", "tracking_error", "path_deviation")
REPORT_SIZE = len(REPORT_FIELDS)
FLAG_FIELDS = _names("terminated", "truncated", "collision", "success")
FLAG_SIZE = len(FLAG_FIELDS)
O_REWARD, O_TRACKING, O_DEVIATION = (REPORT_FIELDS[k] for k in REPORT_FIELDS)
F_TERMINATED, F_TRUNCATED, F_COLLISION, F_SUCCESS = (FLAG_FIELDS[k] for k in FLAG_FIELDS)

#: Integer configuration ``icfg``.
ICFG = _names(
    "kind",  # KIND_CODES
    "action",  # ACTION_CODES
    "action_dim",
    "plant",  # robotino_gym.model.kernels plant code
    "bounded",  # 1: reward="bounded", 0: "cost"
    "odometry",  # 1: the controller sees the odometry estimate
    "exact_encoders",  # 1: encoder counts not quantised
    "localisation",  # 1: laser fixes
    "latency",  # steps of command latency
    "preview_points",
    "prefetch",  # robots ahead whose table lines the batch loops prefetch (0: none)
    "path_reward",  # 1: PathFollowing's bounded reward follows the path, 0: the reference (v1)
)
K_KIND, K_ACTION, K_ACTION_DIM = ICFG["kind"], ICFG["action"], ICFG["action_dim"]
K_PLANT, K_BOUNDED, K_ODOMETRY = ICFG["plant"], ICFG["bounded"], ICFG["odometry"]
K_EXACT, K_LOCALISATION = ICFG["exact_encoders"], ICFG["localisation"]
K_LATENCY, K_PREVIEW, K_PREFETCH = ICFG["latency"], ICFG["preview_points"], ICFG["prefetch"]
K_PATH_REWARD = ICFG["path_reward"]
KIND_CODES = {"tracking": 0, "path": 1}
TRACKING, PATH = KIND_CODES["tracking"], KIND_CODES["path"]
ACTION_CODES = {"twist": 0, "wheel_speed": 1, "voltage": 2, "residual": 3}
TWIST, WHEEL_SPEED, VOLTAGE = (
    ACTION_CODES["twist"],
    ACTION_CODES["wheel_speed"],
    ACTION_CODES["voltage"],
)

#: Float configuration ``cfg``.
CFG = _names(
    "dt",
    "max_speed",
    "max_yaw_rate",
    "max_wheel_speed",
    "supply_voltage",
    "wheel_distance",
    "k_p",
    "k_p_heading",
    "residual_scale",
    "time_warp",
    "max_deviation",
    "goal_tolerance",
    "rest_speed",
    "preview_time",
    "preview_distance",
    "window",
    "radius",
    "encoder_resolution",
    "per_count",
    "fix_rate",
    "fix_blend",
    "step_max",
)
C_DT, C_MAX_SPEED, C_MAX_YAW = CFG["dt"], CFG["max_speed"], CFG["max_yaw_rate"]
C_MAX_WHEEL, C_SUPPLY = CFG["max_wheel_speed"], CFG["supply_voltage"]
C_WHEEL_DISTANCE, C_KP, C_KP_HEADING = CFG["wheel_distance"], CFG["k_p"], CFG["k_p_heading"]
C_RESIDUAL, C_WARP, C_MAX_DEV = CFG["residual_scale"], CFG["time_warp"], CFG["max_deviation"]
C_GOAL_TOL, C_REST = CFG["goal_tolerance"], CFG["rest_speed"]
C_PREVIEW_TIME, C_PREVIEW_DIST = CFG["preview_time"], CFG["preview_distance"]
C_WINDOW, C_RADIUS, C_RESOLUTION = CFG["window"], CFG["radius"], CFG["encoder_resolution"]
C_PER_COUNT, C_FIX_RATE, C_FIX_BLEND = CFG["per_count"], CFG["fix_rate"], CFG["fix_blend"]
C_STEP_MAX = CFG["step_max"]

#: Columns of the per-row table metadata ``meta``.
META_FIELDS = _names("spacing", "length", "duration", "clearance", "side", "goal_x", "goal_y")
M_SPACING, M_LENGTH, M_DURATION = (
    META_FIELDS["spacing"],
    META_FIELDS["length"],
    META_FIELDS["duration"],
)
M_CLEARANCE, M_SIDE = META_FIELDS["clearance"], META_FIELDS["side"]
M_GOAL_X, M_GOAL_Y = META_FIELDS["goal_x"], META_FIELDS["goal_y"]
#: Columns of the per-row table counts ``counts``: valid reference and path samples.
N_REF, N_PATH = 0, 1
#: Columns of the obstacle table ``boxes`` ``(rows, n_boxes, 6)``: centre, half extents, and
#: cos and sin of the facing.
B_CX, B_CY, B_HX, B_HY, B_COS, B_SIN = range(6)

#: The observation frame, field by field in order: name and length (``K``: preview points,
#: ``n``: action length). :func:`write_frame` writes it,
#: :func:`observation_layout` gives its slices to readers of observations, and the env
#: docstring's table describes it (a test checks that the table's indices agree).
OBSERVATION_FIELDS: tuple[tuple[str, str], ...] = (
    ("position_error", "2"),  # reference minus estimated position, body frame / max_deviation
    ("heading_error", "1"),  # reference minus estimated heading, wrapped / pi
    ("feedforward", "3"),  # reference twist in the body frame / robot limits
    ("measured_twist", "3"),  # measured body twist / robot limits
    ("preview", "3K"),  # K preview points: body-frame (x, y) / 1 m, relative heading / pi
    ("lateral_offset", "1"),  # signed lateral offset from the path / max_deviation
    ("path_heading_error", "1"),  # heading error to the path tangent / pi
    ("progress", "1"),  # fraction of the reference done, 0 to 1
    ("previous_action", "n"),  # previous action in [-1, 1]
)


def observation_layout(preview_points: int, action_dim: int) -> dict[str, slice]:
    """Slices of the observation frame's fields (:data:`OBSERVATION_FIELDS`), in order."""
    counts = {"K": preview_points, "n": action_dim}
    layout, start = {}, 0
    for name, length in OBSERVATION_FIELDS:
        if length[-1] in counts:
            size = int(length[:-1] or 1) * counts[length[-1]]
        else:
            size = int(length)
        layout[name] = slice(start, start + size)
        start += size
    return layout


# where write_frame puts each field: fixed offsets before the preview points, and offsets after
# their end for the fields that follow them
_LAYOUT = observation_layout(1, 1)
O_POSITION, O_HEADING = _LAYOUT["position_error"].start, _LAYOUT["heading_error"].start
O_FEEDFORWARD, O_TWIST = _LAYOUT["feedforward"].start, _LAYOUT["measured_twist"].start
O_PREVIEW = _LAYOUT["preview"].start
O_LATERAL, O_PATH_HEADING, O_PROGRESS, O_ACTION = (
    _LAYOUT[name].start - _LAYOUT["preview"].stop
    for name in ("lateral_offset", "path_heading_error", "progress", "previous_action")
)

#: Observation bound, preview scale and the reward's scales (:mod:`robotino_gym.envs.core`).
OBS_BOUND = 10.0
INV_PI = 1.0 / math.pi  # headings are observed in half turns
PREVIEW_SCALE = 1.0
POSITION_SCALE = 0.02
HEADING_SCALE = 0.05
TRACKING_KERNELS = (0.01, 0.002)
HEADING_KERNELS = (0.2, 0.02)
REST_KERNEL = 0.01


def _ratio(widths: tuple[float, float]) -> int:
    """The whole ratio of a pair of kernel widths, wide over narrow (so that the narrow
    kernel's value is a power of the wide one's)."""
    ratio = round(widths[0] / widths[1])
    if ratio < 1 or abs(widths[0] / widths[1] - ratio) > 1e-12 * ratio:
        raise ValueError(f"kernel widths {widths} must be in a whole ratio")
    return ratio


#: ``exp(-x / narrow) = exp(-x / wide) ** ratio``: the bounded reward's kernel pairs cost one
#: exponential each (the power differs from a second exponential by a few ulps).
TRACKING_RATIO, HEADING_RATIO = _ratio(TRACKING_KERNELS), _ratio(HEADING_KERNELS)
#: Reward terms by scheme, in order: the columns of the ``terms`` array.
COST_TERMS = ("tracking", "heading", "action_rate", "progress", "time", "success", "failure",
              "forfeit")  # fmt: skip
BOUNDED_TERMS = ("tracking", "precision", "heading", "rest", "smoothness", "progress", "completion")
#: The bounded reward's per-step terms, each in [0, 1]: the first five of BOUNDED_TERMS.
N_BOUNDED_STEP = 5


# --------------------------------------------------------------------------- table readers
@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def norm(x: float, y: float) -> float:
    """``sqrt(x**2 + y**2)``: :func:`math.hypot` without its guard against overflow, which
    lengths of metres do not need and which is slow in glibc."""
    return math.sqrt(x * x + y * y)


@njit(cache=True, error_model="numpy", **CONTRACT)
def hermite(p0: float, m0: float, p1: float, m1: float, u: float, h: float) -> float:
    """Cubic Hermite interpolation of values ``p`` and slopes ``m`` at ``u`` in [0, 1]."""
    u2 = u * u
    u3 = u2 * u
    h00 = 2 * u3 - 3 * u2 + 1
    h10 = u3 - 2 * u2 + u
    h01 = -2 * u3 + 3 * u2
    h11 = u3 - u2
    return h00 * p0 + h10 * h * m0 + h01 * p1 + h11 * h * m1


@njit(cache=True, error_model="numpy", **CONTRACT)
def _samples_around(x: float, n_ref: int, size: int):
    """The reference samples ``(j, j + 1)`` around grid position ``x`` (time over dt), clamped
    to a row's ``n_ref`` samples and the table's ``size`` columns."""
    j = min(max(math.floor(x), 0), n_ref - 1)
    return j, min(j + 1, size - 1)


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def reference_at(ref, row: int, n_ref: int, dt: float, tau: float):
    """Reference pose and world velocity ``(x, y, phi, vx, vy, w)`` of table row ``row`` of
    ``ref`` ``(rows, K, 6)`` at reference time ``tau``. Grid times read the table; between grid
    points the pose is the Hermite cubic of pose and velocity, the velocity linear; beyond the end
    the goal at rest."""
    x = tau * (1.0 / dt)  # a product: the compiler computes the reciprocal once per step
    k = np.rint(x)
    if abs(x - k) < 1e-6:
        j = min(max(int(k), 0), n_ref - 1)
        return (ref[row, j, 0], ref[row, j, 1], ref[row, j, 2], ref[row, j, 3], ref[row, j, 4],
                ref[row, j, 5])  # fmt: skip
    j, b = _samples_around(x, n_ref, ref.shape[1])
    u = min(max(x - j, 0.0), 1.0)
    a3, a4, a5 = ref[row, j, 3], ref[row, j, 4], ref[row, j, 5]
    b3, b4, b5 = ref[row, b, 3], ref[row, b, 4], ref[row, b, 5]
    return (
        hermite(ref[row, j, 0], a3, ref[row, b, 0], b3, u, dt),
        hermite(ref[row, j, 1], a4, ref[row, b, 1], b4, u, dt),
        hermite(ref[row, j, 2], a5, ref[row, b, 2], b5, u, dt),
        a3 + u * (b3 - a3),
        a4 + u * (b4 - a4),
        a5 + u * (b5 - a5),
    )


@njit(cache=True, error_model="numpy", **CONTRACT)
def _interval(s: float, spacing: float, length: float, n_path: int):
    x = min(max(s, 0.0), length) * (1.0 / spacing)
    j = min(math.floor(x), n_path - 2)
    return j, x - j


@njit(cache=True, error_model="numpy", **UNCOUNTED, **CONTRACT)
def _cubic(coef, row: int, j: int, d: int, u: float):
    """Value and slope (per unit of ``u``) of coordinate ``d`` of interval ``j``'s cubic."""
    c0, c1, c2, c3 = coef[row, j, 0, d], coef[row, j, 1, d], coef[row, j, 2, d], coef[row, j, 3, d]
    return ((c3 * u + c2) * u + c1) * u + c0, (3.0 * c3 * u + 2.0 * c2) * u + c1


@njit(cache=True, error_model="numpy", **UNCOUNTED, **CONTRACT)
def path_at(coef, row: int, spacing: float, length: float, n_path: int, s: float):
    """Path position, heading and unit tangent ``(x, y, phi, tx, ty)`` of table row ``row``
    (power-form cubics ``coef`` ``(rows, M - 1, 4, 3)``) at arc length ``s`` (clamped to the
    path)."""
    j, u = _interval(s, spacing, length, n_path)
    x, tx = _cubic(coef, row, j, 0, u)
    y, ty = _cubic(coef, row, j, 1, u)
    phi, _ = _cubic(coef, row, j, 2, u)
    inv_speed = 1.0 / norm(tx, ty)
    return x, y, phi, tx * inv_speed, ty * inv_speed


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def project(coef, row: int, spacing: float, length: float, n_path: int, px, py, s_guess, window):
    """Nearest path point of table row ``row`` to ``(px, py)``, continued from ``s_guess``:
    ``(s, distance)``.

    Two Newton steps on ``g(s) = <c(s) - p, c'(s)> = 0``, each limited to ``window`` [m] so the
    search stays on the local branch of a self-crossing path; beyond the centre of curvature
    ``g`` is not convex and the step falls back to a gradient step.
    """
    h = spacing
    inv_h = 1.0 / h
    s = min(max(s_guess, 0.0), length)
    vx = vy = d1x = d1y = du = 0.0
    for _ in range(2):
        j, u = _interval(s, h, length, n_path)
        vx, d1x = _cubic(coef, row, j, 0, u)
        vy, d1y = _cubic(coef, row, j, 1, u)
        d2x = 2.0 * coef[row, j, 2, 0] + 6.0 * coef[row, j, 3, 0] * u
        d2y = 2.0 * coef[row, j, 2, 1] + 6.0 * coef[row, j, 3, 1] * u
        rx, ry = vx - px, vy - py
        g = rx * d1x + ry * d1y
        speed2 = d1x**2 + d1y**2
        dg = max(speed2 + rx * d2x + ry * d2y, 0.2 * speed2)
        du = min(max(-g / dg, -window * inv_h), window * inv_h)
        s_new = min(max(s + du * h, 0.0), length)
        du = (s_new - s) * inv_h
        s = s_new
    # the point at the last step's result, to first order in the last (tiny) correction
    return s, norm(vx + d1x * du - px, vy + d1y * du - py)


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def wall_distance(side: float, px: float, py: float) -> float:
    """Distance of ``(px, py)`` to the nearest wall of a ``side`` square field [m] (negative
    outside)."""
    return min(min(py, side - px), min(side - py, px))


@njit(cache=True, error_model="numpy", **UNCOUNTED, **CONTRACT)
def clearance(boxes, row: int, side: float, px: float, py: float) -> float:
    """Least signed distance of ``(px, py)`` to the rectangles of table row ``row`` of ``boxes``
    ``(rows, n_boxes, 6)`` and to the four walls of a ``side`` square field [m]
    (:meth:`robotino_gym.field.Boxes.signed_distance`)."""
    d = wall_distance(side, px, py)
    for b in range(boxes.shape[1]):
        d = min(
            d,
            box_distance(
                px, py, boxes[row, b, B_CX], boxes[row, b, B_CY], boxes[row, b, B_HX],
                boxes[row, b, B_HY], boxes[row, b, B_COS], boxes[row, b, B_SIN],
            ),
        )  # fmt: skip
    return d


#: Margin [m] by which a rectangle's bounding circle must clear the robot for :func:`collides`
#: to skip it: far above the rounding of distances on the field (about 1e-15 m).
SKIP_MARGIN = 1e-6


@njit(cache=True, error_model="numpy", **UNCOUNTED, **CONTRACT)
def collides(boxes, row: int, side: float, px: float, py: float, radius: float) -> bool:
    """Whether a disc of ``radius`` at ``(px, py)`` overlaps a rectangle of table row ``row`` or
    a wall: ``clearance(boxes, row, side, px, py) < radius`` exactly, without the distances of
    rectangles that are out of reach. A rectangle's distance is at least the distance to its
    centre less ``hx + hy`` (which bounds its circumradius), so a rectangle whose centre is
    farther than ``radius + hx + hy`` plus :data:`SKIP_MARGIN` cannot be the one nearer than
    ``radius``, and its :func:`~robotino_gym.field.geometry.box_distance` is not computed."""
    if wall_distance(side, px, py) < radius:
        return True
    for b in range(boxes.shape[1]):
        dx, dy = px - boxes[row, b, B_CX], py - boxes[row, b, B_CY]
        reach = radius + SKIP_MARGIN + boxes[row, b, B_HX] + boxes[row, b, B_HY]
        if dx * dx + dy * dy > reach * reach:
            continue
        distance = box_distance(
            px, py, boxes[row, b, B_CX], boxes[row, b, B_CY], boxes[row, b, B_HX],
            boxes[row, b, B_HY], boxes[row, b, B_COS], boxes[row, b, B_SIN],
        )  # fmt: skip
        if distance < radius:
            return True
    return False


# --------------------------------------------------------------------------- reward terms
@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def mean_square_change(a, prev, i: int, n: int) -> float:
    """``mean((a[i] - prev[i])^2)`` over the ``n`` components of row ``i``."""
    total = 0.0
    for k in range(n):
        change = a[i, k] - prev[i, k]
        total += change**2
    return total / n


@njit(cache=True, error_model="numpy", **UNCOUNTED, **CONTRACT)
def cost_terms(e, e_phi, change, progress, time_fraction, success, failed, forfeit, out, i):
    """``out[i]`` ``(8,)``: the cost reward's unweighted terms (:data:`COST_TERMS`;
    :func:`robotino_gym.envs.core.reward_terms`); ``change`` is ``mean((a - a_prev)^2)`` and
    ``forfeit`` the cost of the steps left, charged on a failing step."""
    out[i, 0] = -e * (1.0 / POSITION_SCALE)
    out[i, 1] = -abs(e_phi) * (1.0 / HEADING_SCALE)
    out[i, 2] = -change
    out[i, 3] = progress
    out[i, 4] = -time_fraction
    out[i, 5] = 1.0 if success else 0.0
    out[i, 6] = -1.0 if failed else -0.0
    out[i, 7] = -forfeit if failed else 0.0


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def power(x: float, n: int) -> float:
    """``x ** n`` for a whole ``n >= 1`` by repeated squaring (``n`` a compile-time constant
    in the step: the loop unrolls to a few multiplications)."""
    result, base = 1.0, x
    while n:
        if n & 1:
            result = result * base
        base = base * base
        n >>= 1
    return result


@njit(cache=True, error_model="numpy", **UNCOUNTED, **CONTRACT)
def bounded_terms(e, e_phi, speed, ended, change, progress, max_deviation, success, bonus, out, i):
    """``out[i]`` ``(7,)``: the bounded reward's unweighted terms (:data:`BOUNDED_TERMS`;
    :func:`robotino_gym.envs.core.bounded_reward_terms`); ``bonus`` is the completion paid on
    success."""
    e_phi = abs(e_phi)
    out[i, 0] = min(max(1.0 - e / max_deviation, 0.0), 1.0)
    wide = math.exp(-e / TRACKING_KERNELS[0])
    out[i, 1] = (wide + power(wide, TRACKING_RATIO)) / 2.0
    wide = math.exp(-e_phi / HEADING_KERNELS[0])
    out[i, 2] = (wide + power(wide, HEADING_RATIO)) / 2.0
    out[i, 3] = math.exp(-speed / REST_KERNEL) if ended else 1.0
    out[i, 4] = 1.0 - change / 4.0
    out[i, 5] = progress
    out[i, 6] = bonus if success else 0.0


@njit(cache=True, error_model="numpy", **CONTRACT)
def step_cost_bound(weights, max_deviation: float, time_fraction: float) -> float:
    """Largest weighted cost of one step within ``max_deviation`` (cost terms' weights
    ``weights`` in :data:`COST_TERMS` order; :func:`robotino_gym.envs.core.step_cost_bound`)."""
    total = 0.0
    total = total + max(weights[0], 0.0) * (max_deviation * (1.0 / POSITION_SCALE))
    total = total + max(weights[1], 0.0) * (math.pi * (1.0 / HEADING_SCALE))
    total = total + max(weights[2], 0.0) * 4.0
    return total + max(weights[4], 0.0) * time_fraction


# --------------------------------------------------------------------------- observation
@njit(cache=True, error_model="numpy", **UNCOUNTED, **CONTRACT)
def _put(frames, i: int, k: int, value: float) -> None:
    frames[i, 0, k] = min(max(value, -OBS_BOUND), OBS_BOUND)


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def write_frame(i, row, icfg, cfg, state, robot, prev_action, ref, coef, meta, counts, frames):
    """The observation frame of robot ``i`` on table row ``row`` (layout:
    :data:`OBSERVATION_FIELDS`), each value clipped to ``OBS_BOUND``, into ``frames[i, 0]``."""
    k_points = icfg[K_PREVIEW]
    n_act = icfg[K_ACTION_DIM]
    dt = cfg[C_DT]
    spacing, length = meta[row, M_SPACING], meta[row, M_LENGTH]
    n_ref, n_path = counts[row, N_REF], counts[row, N_PATH]
    if icfg[K_ODOMETRY]:
        ex, ey, ephi = robot[i, R_EST], robot[i, R_EST + 1], robot[i, R_EST + 2]
    else:
        ex, ey, ephi = state[i, S_POSE], state[i, S_POSE + 1], state[i, S_POSE + 2]
    c, sn = math.cos(ephi), math.sin(ephi)
    robot[i, R_FRAME_COS], robot[i, R_FRAME_SIN] = c, sn  # the next plant step's, see step_robot
    inv_pos = 1.0 / cfg[C_MAX_DEV]
    inv_v = 1.0 / cfg[C_MAX_SPEED]
    inv_w = 1.0 / cfg[C_MAX_YAW]
    dx = robot[i, R_REF] - ex
    dy = robot[i, R_REF + 1] - ey
    _put(frames, i, O_POSITION, (c * dx + sn * dy) * inv_pos)
    _put(frames, i, O_POSITION + 1, (c * dy - sn * dx) * inv_pos)
    _put(frames, i, O_HEADING, wrap(robot[i, R_REF + 2] - ephi) * INV_PI)
    vx, vy = robot[i, R_VEL], robot[i, R_VEL + 1]
    _put(frames, i, O_FEEDFORWARD, (c * vx + sn * vy) * inv_v)
    _put(frames, i, O_FEEDFORWARD + 1, (c * vy - sn * vx) * inv_v)
    _put(frames, i, O_FEEDFORWARD + 2, robot[i, R_VEL + 2] * inv_w)
    _put(frames, i, O_TWIST, robot[i, R_TWIST] * inv_v)
    _put(frames, i, O_TWIST + 1, robot[i, R_TWIST + 1] * inv_v)
    _put(frames, i, O_TWIST + 2, robot[i, R_TWIST + 2] * inv_w)
    s_est = robot[i, R_S_EST]
    for k in range(k_points):
        if icfg[K_KIND] == TRACKING:
            tau = robot[i, R_TAU] + cfg[C_PREVIEW_TIME] * (k + 1)
            qx, qy, qphi, _, _, _ = reference_at(ref, row, n_ref, dt, tau)
        else:
            s = s_est + cfg[C_PREVIEW_DIST] * (k + 1)
            qx, qy, qphi, _, _ = path_at(coef, row, spacing, length, n_path, s)
        px, py = qx - ex, qy - ey
        _put(frames, i, O_PREVIEW + 3 * k, (c * px + sn * py) / PREVIEW_SCALE)
        _put(frames, i, O_PREVIEW + 1 + 3 * k, (c * py - sn * px) / PREVIEW_SCALE)
        _put(frames, i, O_PREVIEW + 2 + 3 * k, wrap(qphi - ephi) * INV_PI)
    x, y, phi_path, tx, ty = path_at(coef, row, spacing, length, n_path, s_est)
    ox, oy = ex - x, ey - y
    j = O_PREVIEW + 3 * k_points  # the end of the preview points
    _put(frames, i, j + O_LATERAL, (tx * oy - ty * ox) * inv_pos)
    _put(frames, i, j + O_PATH_HEADING, wrap(phi_path - ephi) * INV_PI)
    progress = (
        robot[i, R_TAU] / meta[row, M_DURATION] if icfg[K_KIND] == TRACKING else s_est / length
    )
    _put(frames, i, j + O_PROGRESS, progress)
    for k in range(n_act):
        _put(frames, i, j + O_ACTION + k, prev_action[i, k])


@njit(cache=True, error_model="numpy", **CONTRACT)
def clip_action(action, out) -> bool:
    """``action`` as float64 clipped to [-1, 1] into ``out`` (same size); ``False`` (and ``out``
    unspecified) if a value is not finite. One pass without an early exit, which the compiler
    vectorises (4-5x faster than stopping at the first bad value)."""
    src, dst = action.ravel(), out.ravel()
    finite = True
    for k in range(src.shape[0]):
        x = np.float64(src[k])
        finite &= abs(x) < np.inf  # false for inf and NaN
        dst[k] = min(max(x, -1.0), 1.0)
    return finite


# --------------------------------------------------------------------------- one robot
@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def refresh(i, row, icfg, cfg, state, robot, ints, ref, coef, meta, counts, s_guess, s_est_guess):
    """Path projection of robot ``i``'s true and estimated pose, progress, reference and
    tracking error."""
    spacing, length = meta[row, M_SPACING], meta[row, M_LENGTH]
    n_path = counts[row, N_PATH]
    window = cfg[C_WINDOW]
    px, py = state[i, S_POSE], state[i, S_POSE + 1]
    s, d = project(coef, row, spacing, length, n_path, px, py, s_guess, window)
    robot[i, R_S_TRUE] = s
    robot[i, R_DEV] = d
    if icfg[K_ODOMETRY] and not ints[i, I_CLEAN]:
        ex, ey = robot[i, R_EST], robot[i, R_EST + 1]
        s_est, _ = project(coef, row, spacing, length, n_path, ex, ey, s_est_guess, window)
        robot[i, R_S_EST] = s_est
    else:
        robot[i, R_S_EST] = s
    robot[i, R_PROGRESS] = s / length
    x, y, phi, vx, vy, w = reference_at(ref, row, counts[row, N_REF], cfg[C_DT], robot[i, R_TAU])
    robot[i, R_REF], robot[i, R_REF + 1], robot[i, R_REF + 2] = x, y, phi
    robot[i, R_VEL], robot[i, R_VEL + 1], robot[i, R_VEL + 2] = vx, vy, w
    robot[i, R_TRACKING] = norm(x - px, y - py)


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def _plant_input(i, icfg, cfg, state, robot, actions):
    """Robot ``i``'s action as the plant's input: ``(rate, u, v, w)`` with the reference
    clock's rate."""
    code = icfg[K_ACTION]
    a0, a1, a2 = actions[i, 0], actions[i, 1], actions[i, 2]
    if code == TWIST:
        return 1.0, a0 * cfg[C_MAX_SPEED], a1 * cfg[C_MAX_SPEED], a2 * cfg[C_MAX_YAW]
    if code == WHEEL_SPEED:
        q = cfg[C_MAX_WHEEL]
        u, v, w = body_twist(a0 * q, a1 * q, a2 * q, cfg[C_WHEEL_DISTANCE])
        return 1.0, u, v, w
    if code == VOLTAGE:
        supply = cfg[C_SUPPLY]
        return 1.0, a0 * supply, a1 * supply, a2 * supply
    rate = 1.0
    vx, vy, vw = robot[i, R_VEL], robot[i, R_VEL + 1], robot[i, R_VEL + 2]
    if icfg[K_ACTION_DIM] == 4:
        rate = 1.0 + cfg[C_WARP] * actions[i, 3]
        vx, vy, vw = vx * rate, vy * rate, vw * rate
    if icfg[K_ODOMETRY]:
        mx, my, mphi = robot[i, R_EST], robot[i, R_EST + 1], robot[i, R_EST + 2]
    else:
        mx, my, mphi = state[i, S_POSE], state[i, S_POSE + 1], state[i, S_POSE + 2]
    scale, v_max, w_max = cfg[C_RESIDUAL], cfg[C_MAX_SPEED], cfg[C_MAX_YAW]
    u, v, w = cascade_command(
        mx, my, mphi, robot[i, R_REF], robot[i, R_REF + 1], robot[i, R_REF + 2], vx, vy, vw,
        cfg[C_KP], cfg[C_KP_HEADING], v_max, w_max, scale * a0 * v_max, scale * a1 * v_max,
        scale * a2 * w_max,
    )  # fmt: skip
    return rate, u, v, w


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def _sense(i, icfg, cfg, state, robot, ints, fix_noise, time, clean):
    """Robot ``i``'s sensors after a plant step: measured twist, odometry estimate with its
    localisation fixes (a clean robot sees its true pose and twist)."""
    if not icfg[K_ODOMETRY]:
        for k in range(3):
            robot[i, R_TWIST + k] = state[i, S_TWIST + k]
        return
    dt = cfg[C_DT]
    x, y, phi, du, dv, dw = dead_reckoning_step(
        robot[i, R_EST], robot[i, R_EST + 1], robot[i, R_EST + 2],
        robot[i, R_WHEEL], robot[i, R_WHEEL + 1], robot[i, R_WHEEL + 2],
        state[i, S_WHEELS], state[i, S_WHEELS + 1], state[i, S_WHEELS + 2],
        robot[i, R_ODO_SCALE], robot[i, R_ODO_SCALE + 1], robot[i, R_ODO_SCALE + 2],
        icfg[K_EXACT] != 0, cfg[C_RESOLUTION], cfg[C_PER_COUNT], cfg[C_WHEEL_DISTANCE],
    )  # fmt: skip
    for k in range(3):
        robot[i, R_WHEEL + k] = state[i, S_WHEELS + k]
    if clean:
        for k in range(3):
            robot[i, R_TWIST + k] = state[i, S_TWIST + k]
            robot[i, R_EST + k] = state[i, S_POSE + k]
        return
    robot[i, R_TWIST], robot[i, R_TWIST + 1], robot[i, R_TWIST + 2] = du / dt, dv / dt, dw / dt
    if icfg[K_LOCALISATION]:
        rate, eps = cfg[C_FIX_RATE], 1e-9
        if math.floor(time * rate + eps) != math.floor((time - dt) * rate + eps):
            n = min(ints[i, I_FIXES], fix_noise.shape[1] - 1)
            blend = cfg[C_FIX_BLEND]
            x = x + blend * ((state[i, S_POSE] + fix_noise[i, n, 0]) - x)
            y = y + blend * ((state[i, S_POSE + 1] + fix_noise[i, n, 1]) - y)
            phi = phi + blend * wrap((state[i, S_POSE + 2] + fix_noise[i, n, 2]) - phi)
            ints[i, I_FIXES] += 1
    robot[i, R_EST], robot[i, R_EST + 1], robot[i, R_EST + 2] = x, y, phi


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def step_robot(
    i, icfg, cfg, weights, plant, state, robot, ints, pending, prev_action, fix_noise,
    ref, coef, meta, counts, boxes, actions, frames, terms, scratch,
):  # fmt: skip
    """Advance robot ``i`` by one control period; returns ``(reward, terminated, truncated)``.
    Its new frame goes to ``frames[i, 0]`` (the older ones move back with a history)."""
    dt = cfg[C_DT]
    row = ints[i, I_ROW]
    clean = ints[i, I_CLEAN] != 0
    duration = meta[row, M_DURATION]
    length = meta[row, M_LENGTH]
    n_act = icfg[K_ACTION_DIM]
    size = state.shape[1]
    rate, cu, cv, cw = _plant_input(i, icfg, cfg, state, robot, actions)
    # command latency: a clean robot's command acts at once (its buffer is filled, not used)
    latency = icfg[K_LATENCY]
    if latency:
        au, av, aw = pending[i, 0, 0], pending[i, 0, 1], pending[i, 0, 2]
        for j in range(latency - 1):
            for k in range(3):
                pending[i, j, k] = pending[i, j + 1, k]
        pending[i, latency - 1, 0] = cu
        pending[i, latency - 1, 1] = cv
        pending[i, latency - 1, 2] = cw
        if not clean:
            cu, cv, cw = au, av, aw
    if icfg[K_ODOMETRY]:
        phi = state[i, S_POSE + 2]
        hc, hs = math.cos(phi), math.sin(phi)
    else:  # the last frame was taken in the true heading: its cosine and sine are at hand
        hc, hs = robot[i, R_FRAME_COS], robot[i, R_FRAME_SIN]
    voltage = icfg[K_ACTION] == VOLTAGE
    plant_step_from(icfg[K_PLANT], plant, state, cu, cv, cw, voltage, dt, scratch, i, hc, hs)
    for k in range(size):
        state[i, k] = scratch[i, k]
    ints[i, I_STEPS] += 1
    time = ints[i, I_STEPS] * dt
    robot[i, R_TAU] = min(robot[i, R_TAU] + rate * dt, duration)
    _sense(i, icfg, cfg, state, robot, ints, fix_noise, time, clean)
    progress_before = robot[i, R_PROGRESS]
    refresh(i, row, icfg, cfg, state, robot, ints, ref, coef, meta, counts, robot[i, R_S_TRUE],
            robot[i, R_S_EST])  # fmt: skip

    # errors, metrics, termination
    x, y = state[i, S_POSE], state[i, S_POSE + 1]
    tracking_error = robot[i, R_TRACKING]
    heading_error = wrap(robot[i, R_REF + 2] - state[i, S_POSE + 2])
    deviation = robot[i, R_DEV]
    accumulate(robot, i, R_SUMS, deviation, tracking_error, heading_error)
    radius = cfg[C_RADIUS]
    collision = False
    if deviation > meta[row, M_CLEARANCE] - radius:
        collision = collides(boxes, row, meta[row, M_SIDE], x, y, radius)
    deviated = deviation > cfg[C_MAX_DEV]
    if icfg[K_KIND] == TRACKING:
        ended = robot[i, R_TAU] >= duration - 1e-12
    else:
        ended = robot[i, R_S_TRUE] >= length - cfg[C_GOAL_TOL]
    tol, rest = cfg[C_GOAL_TOL], cfg[C_REST]
    at_goal = norm(x - meta[row, M_GOAL_X], y - meta[row, M_GOAL_Y]) <= tol
    planar = norm(state[i, S_TWIST], state[i, S_TWIST + 1])
    at_rest = planar <= rest and abs(state[i, S_TWIST + 2]) <= 10.0 * rest
    arrived = ended and at_goal and at_rest
    failed = collision or deviated
    terminated = failed or arrived
    truncated = (not terminated) and time >= robot[i, R_TIME_LIMIT] - 1e-9
    if arrived:
        robot[i, R_ARRIVAL] = time
    ints[i, I_COLLISION] = collision

    # reward
    error = tracking_error if icfg[K_KIND] == TRACKING else deviation
    delta = robot[i, R_PROGRESS] - progress_before
    change = mean_square_change(actions, prev_action, i, n_act)
    steps_left = 0.0
    if arrived or failed:
        steps_left = max(math.ceil((robot[i, R_TIME_LIMIT] - time) / dt - 1e-9), 0.0)
    if icfg[K_BOUNDED]:
        u, v, w = state[i, S_TWIST], state[i, S_TWIST + 1], state[i, S_TWIST + 2]
        speed = math.sqrt((u**2 + v**2) / cfg[C_MAX_SPEED] ** 2 + (w / cfg[C_MAX_YAW]) ** 2)
        bonus = steps_left * cfg[C_STEP_MAX]
        e_phi, clock = heading_error, robot[i, R_TAU]
        if icfg[K_PATH_REWARD]:  # the path's heading at the robot's projection, the episode time
            _, _, phi_path, _, _ = path_at(
                coef, row, meta[row, M_SPACING], length, counts[row, N_PATH], robot[i, R_S_TRUE]
            )
            e_phi, clock = wrap(phi_path - state[i, S_POSE + 2]), time
        bounded_terms(error, e_phi, speed, ended, change, delta, cfg[C_MAX_DEV], arrived, bonus,
                      terms, i)  # fmt: skip
        if icfg[K_KIND] == PATH:
            # on the way, half of each step's terms is paid only at the planned pace or faster
            # and the other half only within the planned time; at the end of the path in full
            pace = min(max(delta * duration / dt, 0.0), 1.0)
            floor = 0.5 if clock < duration else 0.0
            factor = 1.0 if ended else floor + 0.5 * pace
            for k in range(N_BOUNDED_STEP):
                terms[i, k] = terms[i, k] * factor
    else:
        forfeit = 0.0
        if failed:
            forfeit = steps_left * step_cost_bound(weights, cfg[C_MAX_DEV], dt / duration)
        cost_terms(error, heading_error, change, delta, dt / duration, arrived, failed, forfeit,
                   terms, i)  # fmt: skip
    reward = 0.0
    for k in range(terms.shape[1]):
        reward = reward + weights[k] * terms[i, k]
    for k in range(n_act):
        prev_action[i, k] = actions[i, k]
    ints[i, I_DONE] = terminated or truncated

    # observation: the history moves back one frame
    for h in range(frames.shape[1] - 1, 0, -1):
        for k in range(frames.shape[2]):
            frames[i, h, k] = frames[i, h - 1, k]
    write_frame(i, row, icfg, cfg, state, robot, prev_action, ref, coef, meta, counts, frames)
    return reward, terminated, truncated


# --------------------------------------------------------------------------- prefetching
@intrinsic
def _prefetch(typingctx, array, index):
    """Hint the CPU to load the cache line of ``array[index]`` (``index`` a tuple, one entry
    per dimension, in range): LLVM's ``llvm.prefetch``, a read into all cache levels."""
    if not (isinstance(array, types.Array) and isinstance(index, (types.UniTuple, types.Tuple))):
        return None
    if len(index) != array.ndim or not all(isinstance(t, types.Integer) for t in index.types):
        return None

    def codegen(context, builder, signature, args):
        array_type, index_type = signature.args
        ary = context.make_array(array_type)(context, builder, args[0])
        indices = [
            context.cast(builder, v, t, types.intp)
            for v, t in zip(cgutils.unpack_tuple(builder, args[1]), index_type.types, strict=True)
        ]
        pointer = cgutils.get_item_pointer(
            context, builder, array_type, ary, indices, wraparound=False
        )
        byte = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte, i32, i32, i32]),
            "llvm.prefetch.p0",
        )  # fmt: skip
        # read (0), keep in every cache level (3), data cache (1)
        builder.call(function, [builder.bitcast(pointer, byte), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.void(array, index), codegen


def _no_prefetch(array, index) -> None:
    """The prefetch hint under ``NUMBA_DISABLE_JIT=1``, where intrinsics do not run: nothing."""


prefetch: Callable[[Any, tuple[int, ...]], None] = (
    _no_prefetch if config.DISABLE_JIT else _prefetch  # type: ignore[attr-defined, assignment]
)

#: Robots ahead of the one being stepped whose table lines are prefetched (the environments'
#: ``icfg`` entry ``prefetch``): a robot's step reads about a dozen scattered lines of its
#: episode's tables (reference samples at its time and preview times, the path's cubic at its
#: arc length), which a batch's task pool keeps out of cache; fetched a few robots early, they
#: arrive while the step computes.
PREFETCH_AHEAD = 2


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def prefetch_tables(i, icfg, cfg, robot, ints, ref, coef, meta, counts) -> None:
    """Prefetch the table lines robot ``i``'s next step reads (a hint: no value changes)."""
    row = ints[i, I_ROW]
    dt = cfg[C_DT]
    n_ref, n_path = counts[row, N_REF], counts[row, N_PATH]
    tau = robot[i, R_TAU] + dt  # the next step's reference time (at the clock's rate 1)
    tracking = icfg[K_KIND] == TRACKING
    # the samples reference_at reads: at tau, and (tracking) at the preview times
    for k in range(icfg[K_PREVIEW] + 1 if tracking else 1):
        j, b = _samples_around((tau + cfg[C_PREVIEW_TIME] * k) * (1.0 / dt), n_ref, ref.shape[1])
        # samples j and j + 1 (48 bytes each) span up to three lines: their ends and j's last
        prefetch(ref, (row, j, 0))
        prefetch(ref, (row, j, 5))
        prefetch(ref, (row, b, 5))
    # the cubics project and path_at read: at the arc length, and (path) at the preview points
    spacing, length = meta[row, M_SPACING], meta[row, M_LENGTH]
    s = robot[i, R_S_TRUE]
    for k in range(1 if tracking else icfg[K_PREVIEW] + 1):
        j, _ = _interval(s + cfg[C_PREVIEW_DIST] * k, spacing, length, n_path)
        prefetch(coef, (row, j, 0, 0))
        prefetch(coef, (row, j, 3, 2))


# --------------------------------------------------------------------------- the batch
@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def _report(i, robot, ints, report, flags, reward, terminated, truncated) -> None:
    """Column ``i`` of ``report`` and ``flags`` (:data:`REPORT_FIELDS`, :data:`FLAG_FIELDS`)."""
    report[O_REWARD, i] = reward
    report[O_TRACKING, i] = robot[i, R_TRACKING]
    report[O_DEVIATION, i] = robot[i, R_DEV]
    flags[F_TERMINATED, i] = terminated
    flags[F_TRUNCATED, i] = truncated
    flags[F_COLLISION, i] = ints[i, I_COLLISION] != 0
    flags[F_SUCCESS, i] = not math.isnan(robot[i, R_ARRIVAL])


@njit(cache=True, error_model="numpy", **CONTRACT)
def report_robots(robot, ints, report, flags) -> None:
    """Every robot's column of ``report`` and ``flags`` (:func:`_report`) read from its state, as
    a reset leaves it: no reward, not ended."""
    for i in range(robot.shape[0]):
        _report(i, robot, ints, report, flags, 0.0, False, False)


#: Batches smaller than this step their robots on the calling thread (:func:`step_robots`):
#: waking the thread pool costs more than it saves there (and far more when another process
#: holds a core).
PARALLEL_MIN = 256
#: Robots per task of the thread pool (:func:`step_batch`).
CHUNK = 64


# no reference counting: see the module docstring
@njit(cache=True, error_model="numpy", **UNCOUNTED, **CONTRACT)
def step_robots(
    start, stop, icfg, cfg, weights, plant, state, robot, ints, pending, prev_action,
    fix_noise, ref, coef, meta, counts, boxes, actions, frames, terms, scratch, report, flags,
):  # fmt: skip
    """Advance robots ``start`` to ``stop - 1`` by one control period (:func:`step_robot`, its
    body compiled into this loop) on the calling thread; their columns of ``report`` and
    ``flags`` (:func:`_report`)."""
    ahead = icfg[K_PREFETCH]
    for i in range(start, stop):
        if ahead and i + ahead < stop:
            prefetch_tables(i + ahead, icfg, cfg, robot, ints, ref, coef, meta, counts)
        r, te, tr = step_robot(
            i, icfg, cfg, weights, plant, state, robot, ints, pending, prev_action, fix_noise,
            ref, coef, meta, counts, boxes, actions, frames, terms, scratch,
        )  # fmt: skip
        _report(i, robot, ints, report, flags, r, te, tr)


@njit(cache=True, parallel=True, error_model="numpy", **CONTRACT)
def step_batch(
    icfg, cfg, weights, plant, state, robot, ints, pending, prev_action, fix_noise,
    ref, coef, meta, counts, boxes, actions, frames, terms, scratch, report, flags,
):  # fmt: skip
    """:func:`step_robots` of every robot, in chunks of :data:`CHUNK` robots shared out over
    Numba's thread pool (for batches of :data:`PARALLEL_MIN` robots or more)."""
    n = state.shape[0]
    for c in prange((n + CHUNK - 1) // CHUNK):
        step_robots(
            c * CHUNK, min((c + 1) * CHUNK, n), icfg, cfg, weights, plant, state, robot, ints,
            pending, prev_action, fix_noise, ref, coef, meta, counts, boxes, actions, frames,
            terms, scratch, report, flags,
        )  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def episode_metric(i, dt, state, robot, ints, meta, out) -> None:
    """Column ``i`` of ``out`` ``(len(METRIC_UNITS), N)``: the metrics of robot ``i``'s episode
    so far (:func:`robotino_gym.metrics.summarise`), its transport time the arrival time or,
    before an arrival, the time so far."""
    row = ints[i, I_ROW]
    arrival = robot[i, R_ARRIVAL]
    success = not math.isnan(arrival)
    transport_time = arrival if success else ints[i, I_STEPS] * dt
    goal_error = math.hypot(
        state[i, S_POSE] - meta[row, M_GOAL_X], state[i, S_POSE + 1] - meta[row, M_GOAL_Y]
    )
    summarise(
        out, i, ints[i, I_STEPS], robot, i, R_SUMS, goal_error, transport_time,
        meta[row, M_DURATION], success, ints[i, I_COLLISION] != 0,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", **CONTRACT)
def episode_metrics(idx, dt, state, robot, ints, meta, out) -> None:
    """:func:`episode_metric` of robots ``idx``."""
    for n in range(idx.shape[0]):
        episode_metric(idx[n], dt, state, robot, ints, meta, out)


@njit(cache=True, error_model="numpy", **CONTRACT)
def any_done(ints) -> bool:
    """Whether a robot's episode has ended (``ints`` column :data:`I_DONE`)."""
    for i in range(ints.shape[0]):
        if ints[i, I_DONE]:
            return True
    return False


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def start_episode(
    i, n, rest, offsets, odo_scale, time_limit, icfg, cfg, state, robot, ints, pending,
    prev_action, ref, coef, meta, counts, frames, terms,
):  # fmt: skip
    """Start robot ``i``'s episode on its table row (set, as its clean flag, and its draws
    made): the plant state ``rest`` (at rest at the origin) moved to its reference's start
    pose, plus ``offsets[n]`` if ``offsets`` has rows, odometry calibration ``odo_scale[n]``,
    time limit ``time_limit`` [s]; clock, estimate, counters, latency buffer, previous action
    and reward terms cleared; then path, reference and observation frame, copied into every
    history slot."""
    row = ints[i, I_ROW]
    for k in range(robot.shape[1]):
        robot[i, k] = 0.0
    for k in range(state.shape[1]):
        state[i, k] = rest[k]
    for k in range(3):
        start = ref[row, 0, k]
        state[i, S_POSE + k] = start + offsets[n, k] if offsets.shape[0] else start
    for k in range(3):
        robot[i, R_ODO_SCALE + k] = odo_scale[n, k]
        robot[i, R_EST + k] = state[i, S_POSE + k]  # the estimate starts at the true pose
        robot[i, R_WHEEL + k] = state[i, S_WHEELS + k]  # and the encoders at the wheel angles
    robot[i, R_TIME_LIMIT] = time_limit
    robot[i, R_ARRIVAL] = np.nan
    ints[i, I_STEPS] = 0
    ints[i, I_FIXES] = 0
    ints[i, I_COLLISION] = 0
    ints[i, I_DONE] = 0
    for j in range(pending.shape[1]):
        for k in range(3):
            pending[i, j, k] = 0.0
    for k in range(prev_action.shape[1]):
        prev_action[i, k] = 0.0
    for k in range(terms.shape[1]):
        terms[i, k] = 0.0
    refresh(i, row, icfg, cfg, state, robot, ints, ref, coef, meta, counts, 0.0, 0.0)
    write_frame(i, row, icfg, cfg, state, robot, prev_action, ref, coef, meta, counts, frames)
    for h in range(1, frames.shape[1]):
        for k in range(frames.shape[2]):
            frames[i, h, k] = frames[i, 0, k]


@njit(cache=True, error_model="numpy", **CONTRACT)
def reset_robots(
    idx, rest, offsets, odo_scale, time_limit, icfg, cfg, state, robot, ints, pending,
    prev_action, ref, coef, meta, counts, frames, terms,
):  # fmt: skip
    """:func:`start_episode` of robots ``idx``, robot ``idx[n]`` with ``offsets[n]`` (if
    ``offsets`` has rows), ``odo_scale[n]`` and ``time_limit[n]``."""
    for n in range(idx.shape[0]):
        start_episode(
            idx[n], n, rest, offsets, odo_scale, time_limit[n], icfg, cfg, state, robot, ints,
            pending, prev_action, ref, coef, meta, counts, frames, terms,
        )  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always", **CONTRACT)
def next_row(i, draws, used) -> int:
    """Robot ``i``'s next pre-drawn pool row: ``draws[i, used[i]]``, counted as used (the
    caller refills a robot's draws before they run out)."""
    row = draws[i, used[i]]
    used[i] += 1
    return row


@njit(cache=True, error_model="numpy", **CONTRACT)
def take_rows(idx, draws, used, out) -> None:
    """:func:`next_row` of robots ``idx`` into ``out``."""
    for n in range(idx.shape[0]):
        out[n] = next_row(idx[n], draws, used)


@njit(cache=True, error_model="numpy", **CONTRACT)
def restart_robots(
    idx, draws, used, limits, rest, offsets, odo_scale, icfg, cfg, state, robot, ints, pending,
    prev_action, ref, coef, meta, counts, frames, terms, metrics,
):  # fmt: skip
    """The autoreset of robots ``idx`` whose every reset draw is a pool row: each ended
    episode's metrics into its column of ``metrics`` (:func:`episode_metric`), then a new
    episode on the robot's next row (:func:`next_row`, time limit ``limits[row]``;
    :func:`start_episode`). ``offsets`` (no rows) and ``odo_scale`` are those of an undisturbed
    reset."""
    dt = cfg[C_DT]
    for n in range(idx.shape[0]):
        i = idx[n]
        episode_metric(i, dt, state, robot, ints, meta, metrics)
        ints[i, I_ROW] = next_row(i, draws, used)
        start_episode(
            i, n, rest, offsets, odo_scale, limits[ints[i, I_ROW]], icfg, cfg, state, robot, ints,
            pending, prev_action, ref, coef, meta, counts, frames, terms,
        )  # fmt: skip
