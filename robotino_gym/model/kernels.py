"""Compiled per-robot kernels of the model: one robot's plant step and kinematics, as scalar
Numba functions.

Every function here works on one robot: plain floats and 1-D arrays, no batch axes and no
validation (the public functions of :mod:`robotino_gym.model` check their inputs and loop over
the batch; the environments validate the action once and call these kernels directly). Under
``NUMBA_DISABLE_JIT=1`` they run as plain Python, for debugging and coverage.

Plant codes (:data:`KINEMATIC`, :data:`FIRST_ORDER`, :data:`MOTOR`) and the plant vector
(:func:`plant_vector`; a row per robot, or one row that robots share) carry everything a plant
step needs, so one kernel signature serves every plant.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from robotino_gym._jit import CONTRACT, COUNTED, UNCOUNTED
from robotino_gym.model.wheel_controller import DiscretePID

#: Plant codes of :func:`plant_step`.
KINEMATIC, FIRST_ORDER, MOTOR = 0, 1, 2

_S3 = math.sqrt(3.0)


@njit(cache=True, **CONTRACT)
def wrap(a: float) -> float:
    """``a`` wrapped to ``(-pi, pi]`` (:func:`robotino_gym.model.wrap_angle`)."""
    return a - 2.0 * math.pi * math.ceil((a - math.pi) * (0.5 / math.pi))


@njit(cache=True, **CONTRACT)
def sinc(x: float) -> float:
    """``sin(x) / x``, 1 at 0."""
    return math.sin(x) / x if x != 0.0 else 1.0


#: Angles [rad] below which :func:`turn` sums series instead of calling libm.
SMALL_ANGLE = 0.1


@njit(cache=True, **CONTRACT)
def turn(x: float):
    """``(sin x, cos x, sinc x)`` of the turn ``x`` [rad] of one integration step or node.

    Such turns are small (the motor plant's inner periods turn by about 1e-3 rad): below
    :data:`SMALL_ANGLE` the Taylor series to ``x^9``, ``x^10`` and ``x^8`` (truncation errors
    below 3e-18; the sums agree with libm to two ulps) take a fraction of a libm call's time;
    beyond, libm and :func:`sinc`.
    """
    if abs(x) < SMALL_ANGLE:
        x2 = x * x
        sc = 1.0 + x2 * (-1.0 / 6 + x2 * (1.0 / 120 + x2 * (-1.0 / 5040 + x2 * (1.0 / 362880))))
        c = 1.0 + x2 * (
            -0.5 + x2 * (1.0 / 24 + x2 * (-1.0 / 720 + x2 * (1.0 / 40320 + x2 * (-1.0 / 3628800))))
        )
        return x * sc, c, sc
    return math.sin(x), math.cos(x), sinc(x)


@njit(cache=True, **CONTRACT)
def arc(x: float, y: float, phi: float, u: float, v: float, w: float, dt: float):
    """The pose ``(x, y, phi)`` after the constant body twist ``(u, v, w)`` for ``dt``: exact
    (circular arc, :func:`robotino_gym.model.kinematics.integrate_pose`)."""
    return arc_from(x, y, phi, math.cos(phi), math.sin(phi), u, v, w, dt)


@njit(cache=True, **CONTRACT)
def arc_from(x, y, phi, hc, hs, u, v, w, dt):
    """:func:`arc` from a heading ``phi`` whose cosine ``hc`` and sine ``hs`` are known."""
    dphi = w * dt
    half = 0.5 * dphi
    ts, tc, ratio = turn(half)
    chord = dt * ratio  # the chord over the speed
    c = (hc * tc - hs * ts) * chord  # cos(phi + half) times it
    s = (hs * tc + hc * ts) * chord
    return x + c * u - s * v, y + s * u + c * v, phi + dphi


@njit(cache=True, **CONTRACT)
def body_twist(q1: float, q2: float, q3: float, wheel_distance: float):
    """``(u, v, w) = T^-1 q`` from wheel surface speeds (2.22)."""
    return (
        _S3 / 3 * (q3 - q1),
        (q1 + q3 - 2.0 * q2) / 3.0,
        (q1 + q2 + q3) / (3.0 * wheel_distance),
    )


@njit(cache=True, **CONTRACT)
def wheel_speeds(u: float, v: float, w: float, wheel_distance: float):
    """``q = T (u, v, w)`` (2.11)."""
    lw = wheel_distance * w
    return -_S3 / 2 * u + 0.5 * v + lw, -v + lw, _S3 / 2 * u + 0.5 * v + lw


# --- plant vector ------------------------------------------------------------------------------
# Every plant step reads its robot's constants from one flat float64 vector; the indices below
# name its entries (a plant uses its own and ignores the rest, which are zero). Constants that
# do not depend on the step are precomputed by :func:`plant_vector` with the same operations
# as the step would use, so precomputing them does not change a bit.
# geometry (all plants)
WHEEL_DISTANCE = 0  # l [m]
GEAR_RATIO = 1  # i [-]
WHEEL_RADIUS = 2  # r [m]
TO_MOTOR = 3  # i / r [rad/m]: wheel surface travel to motor-shaft angle
# first order
TIME_CONSTANT = slice(4, 7)  # T per body axis [s]
GAIN = slice(7, 10)  # k per body axis [-]
PANEL = 10  # longest quadrature panel [s]
# motor: options
INNER_RATE = 11  # [Hz]
COULOMB = 12  # 1.0 with Coulomb friction
SLIP = 13  # 1.0 with traction-limited wheels
CONTROLLER = 14  # FIRMWARE or PID
COULOMB_SMOOTHING = 15  # [m/s]
CONTACT_ITERATIONS = 16  # projected Gauss-Seidel sweeps
# motor: electrics
BATTERY_VOLTAGE = 17  # [V]
SUPPLY_VOLTAGE = 18  # [V]
DUTY_SCALE = 19  # battery / supply [-]
# motor without slip: rates of the decoupled model (SPEC 3, step 4)
A_TR = 20  # 1.5 beta / m_t [1/s]
A_ROT = 21  # 3 l^2 beta / J_t [1/s]
B_TR = 22  # gamma / m_t [m/s^2 per V]: acceleration per volt
B_ROT = 23  # gamma / J_t [rad/s^2 per V m]
C_COR = 24  # m / m_t [-] (Coriolis)
FC_TR = 25  # coulomb_force / m_t [m/s^2]
FC_ROT = 26  # coulomb_force / J_t [rad/s^2 per m]
# motor with slip
WHEEL_MASS = 27  # J_AS / r^2 [kg]
BETA = 28  # [N s/m]
INV_MASS = 29  # 1 / m [1/kg]
INV_J_R = 30  # 1 / J_r [1/(kg m^2)]
DIAG_BODY = 31  # 1 / m + l^2 / J_r: diagonal of T M^-1 T^T
OFF_DIAG = 32  # -0.5 / m + l^2 / J_r: off-diagonal of T M^-1 T^T
TRACTION_LIMIT = 33  # mu m g / 3 [N]
GAMMA = 34  # [N/V]
COULOMB_FORCE = 35  # [N]
# controllers: firmware gains per mode [V/(m/s)]; DiscretePID gains per wheel
FIRMWARE_KP = slice(36, 39)
FIRMWARE_FF = slice(39, 42)
PID_KP = slice(42, 45)
PID_KI = slice(45, 48)
PID_KD = slice(48, 51)
PID_FILTER = 51  # derivative filter time constant [s]; 0: four inner periods
# first order, one panel only: the step's dt-dependent constants, filled by prepare_step
# (beforehand for a shared row, else by the step on its first call with a new dt)
STEP_DT = 52  # the dt the entries below hold [s]; 0: none yet
DECAY = slice(53, 56)  # exp(-dt / T) per body axis
GROWTH = slice(56, 59)  # -expm1(-dt / T) per body axis
NODE_TIME = slice(59, 63)  # the four Gauss-Legendre nodes in [0, dt] [s]
NODE_WEIGHT = slice(63, 67)  # their weights [s]
NODE_DECAY = slice(67, 79)  # exp(-t_j / T) per node j and body axis, node-major
#: Length of every plant vector.
PLANT_VECTOR_SIZE = 79

#: Controller codes of the motor plant (entry :data:`CONTROLLER`).
FIRMWARE, PID = 0, 1
# first entries of the three-vectors, for the compiled code
_T, _K = TIME_CONSTANT.start, GAIN.start
_DECAY, _GROWTH, _NT, _NW, _ND = (
    DECAY.start, GROWTH.start, NODE_TIME.start, NODE_WEIGHT.start, NODE_DECAY.start
)  # fmt: skip
_KP, _FF = FIRMWARE_KP.start, FIRMWARE_FF.start
_PID_KP, _KI, _KD = PID_KP.start, PID_KI.start, PID_KD.start

_PLANT_CODES = {"kinematic": KINEMATIC, "first_order": FIRST_ORDER, "motor": MOTOR}


def plant_code(plant) -> int:
    """The code of ``plant`` for :func:`plant_step` (:data:`KINEMATIC`, :data:`FIRST_ORDER`,
    :data:`MOTOR`)."""
    if plant.name not in _PLANT_CODES:
        raise ValueError(f"plant must be one of {sorted(_PLANT_CODES)}, got {plant.name!r}")
    return _PLANT_CODES[plant.name]


def plant_vector(plant) -> NDArray[np.float64]:
    """The constants of ``plant``'s step per robot: shape ``batch + (PLANT_VECTOR_SIZE,)``.

    ``batch`` is the broadcast of the parameters' ``batch_shape`` and the leading axes of
    per-robot plant fields (first-order ``time_constant`` and ``gain``, controller gains).
    Called once per plant (e.g. at reset), not per step.
    """
    code = plant_code(plant)
    p = plant.params
    entries: list[tuple[int | slice, Any]] = [
        (WHEEL_DISTANCE, p.wheel_distance),
        (GEAR_RATIO, p.gear_ratio),
        (WHEEL_RADIUS, p.wheel_radius),
        (TO_MOTOR, p.gear_ratio / p.wheel_radius),
    ]
    if code == FIRST_ORDER:
        entries += [
            (TIME_CONSTANT, _axes(plant.time_constant)),
            (GAIN, _axes(plant.gain)),
            (PANEL, plant.panel),
        ]
    elif code == MOTOR:
        entries += _motor_entries(plant)
    shapes = [np.shape(v)[:-1] if isinstance(k, slice) else np.shape(v) for k, v in entries]
    shapes.append(p.batch_shape)
    vector = np.zeros((*np.broadcast_shapes(*shapes), PLANT_VECTOR_SIZE))
    for key, value in entries:
        vector[..., key] = value
    return vector


def _axes(value) -> NDArray[np.float64]:
    """A per-axis (or per-wheel) field as ``(..., 3)``."""
    a = np.asarray(value, dtype=float)
    return np.broadcast_to(a, (*a.shape[:-1], 3) if a.ndim else (3,))


def _motor_entries(plant) -> list[tuple[int | slice, Any]]:
    p = plant.params
    controller = plant.controller
    entries: dict[int, Any] = {
        INNER_RATE: plant.inner_rate,
        COULOMB: float(plant.coulomb),
        SLIP: float(plant.slip),
        COULOMB_SMOOTHING: plant.coulomb_smoothing,
        CONTACT_ITERATIONS: float(plant.contact_iterations),
        BATTERY_VOLTAGE: p.battery_voltage,
        SUPPLY_VOLTAGE: p.supply_voltage,
        DUTY_SCALE: p.battery_voltage / p.supply_voltage,
        A_TR: 1.5 * p.beta / p.m_t,
        A_ROT: 3.0 * p.wheel_distance**2 * p.beta / p.J_t,
        B_TR: p.gamma / p.m_t,
        B_ROT: p.gamma / p.J_t,
        C_COR: p.mass / p.m_t,
        FC_TR: p.coulomb_force / p.m_t,
        FC_ROT: p.coulomb_force / p.J_t,
        WHEEL_MASS: p.wheel_mass,
        BETA: p.beta,
        INV_MASS: 1.0 / p.mass,
        INV_J_R: 1.0 / p.J_r,
        DIAG_BODY: 1.0 / p.mass + p.wheel_distance**2 / p.J_r,
        OFF_DIAG: -0.5 / p.mass + p.wheel_distance**2 / p.J_r,
        TRACTION_LIMIT: p.traction_limit,
        GAMMA: p.gamma,
        COULOMB_FORCE: p.coulomb_force,
    }
    if isinstance(controller, DiscretePID):
        tf = controller.derivative_filter
        entries[CONTROLLER] = float(PID)
        entries[PID_FILTER] = 0.0 if tf is None else tf
        gains = [(PID_KP, controller.kp), (PID_KI, controller.ki), (PID_KD, controller.kd)]
    else:
        entries[CONTROLLER] = float(FIRMWARE)
        gains = [(FIRMWARE_KP, controller.kp), (FIRMWARE_FF, controller.feedforward)]
    return [*entries.items(), *((key, _axes(value)) for key, value in gains)]


# --- plant step ----------------------------------------------------------------------------------
@njit(cache=True, inline="always", **CONTRACT)
def plant_step(code, p, state, cu, cv, cw, voltage_input, dt, out, i) -> None:
    """One robot's plant step: row ``i`` of ``out`` ``(N, >= state_size)`` is row ``i`` of
    ``state`` ``(N, state_size)`` advanced by ``dt > 0``.

    ``code`` is :func:`plant_code`; ``p`` holds the plant vectors (:func:`plant_vector`), one
    row per robot ``(N, P)`` or one that every robot shares ``(1, P)``. They are writable: the
    first-order step keeps its dt-dependent constants there (:data:`STEP_DT` ...; a shared row,
    which robots stepped in parallel read, is filled beforehand with :func:`prepare_step`);
    ``(cu, cv, cw)`` is the body-twist set-point or, with ``voltage_input`` (motor plant only),
    the wheel voltages of the nominal supply (:meth:`MotorPlant.step_voltage`). ``state`` and
    ``out`` are distinct arrays. No checks: see :mod:`robotino_gym.model.plants` for the models.
    Rows are indexed rather than passed as views, so robots stepped in parallel share no
    reference counts.
    """
    phi = state[i, 2]
    plant_step_from(code, p, state, cu, cv, cw, voltage_input, dt, out, i, math.cos(phi),
                    math.sin(phi))  # fmt: skip


@njit(cache=True, inline="always", **CONTRACT)
def plant_step_from(code, p, state, cu, cv, cw, voltage_input, dt, out, i, hc, hs) -> None:
    """:func:`plant_step` of a robot whose heading's cosine ``hc`` and sine ``hs`` (of
    ``state[i, 2]``, exactly as ``math.cos`` and ``math.sin`` give them) the caller holds."""
    k = i if p.shape[0] > 1 else 0  # the robot's row of p
    if code == KINEMATIC:
        _kinematic_step(p, k, state, cu, cv, cw, dt, out, i, hc, hs)
    elif code == FIRST_ORDER:
        _first_order_step(p, k, state, cu, cv, cw, dt, out, i, hc, hs)
    else:
        _motor_step(p, k, state, cu, cv, cw, voltage_input, dt, out, i, hc, hs)


@njit(cache=True, inline="always", **CONTRACT)
def _kinematic_step(p, k, state, cu, cv, cw, dt, out, i, hc, hs) -> None:
    u, v, w = cu, cv, cw
    out[i, 0], out[i, 1], out[i, 2] = arc_from(
        state[i, 0], state[i, 1], state[i, 2], hc, hs, u, v, w, dt
    )
    out[i, 3], out[i, 4], out[i, 5] = u, v, w
    q1, q2, q3 = wheel_speeds(u, v, w, p[k, WHEEL_DISTANCE])
    to_motor = p[k, TO_MOTOR]
    out[i, 6] = state[i, 6] + dt * (q1 * to_motor)
    out[i, 7] = state[i, 7] + dt * (q2 * to_motor)
    out[i, 8] = state[i, 8] + dt * (q3 * to_motor)


# First-order pose quadrature: composite 4-point Gauss-Legendre rule.
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(4)
_N0, _N1, _N2, _N3 = (float(x) for x in _NODES)
_W0, _W1, _W2, _W3 = (float(x) for x in _WEIGHTS)


@njit(cache=True, inline="always", **CONTRACT)
def _first_order_step(p, k, state, cu, cv, cw, dt, out, i, hc, hs) -> None:
    # twist: exact zero-order hold; heading and encoders: closed form (see FirstOrderPlant)
    t_u, t_v, t_w = p[k, _T], p[k, _T + 1], p[k, _T + 2]
    k_u, k_v, k_w = p[k, _K], p[k, _K + 1], p[k, _K + 2]
    target_u, target_v, target_w = k_u * cu, k_v * cv, k_w * cw
    delta_u, delta_v, delta_w = (
        state[i, 3] - target_u,
        state[i, 4] - target_v,
        state[i, 5] - target_w,
    )
    phi = state[i, 2]
    if p[k, STEP_DT] != dt:  # a new dt: its constants, if it is one panel
        prepare_step(FIRST_ORDER, p, k, dt)
    if p[k, STEP_DT] == dt:  # one panel, with the constants of this dt
        out[i, 3] = target_u + delta_u * p[k, _DECAY]
        out[i, 4] = target_v + delta_v * p[k, _DECAY + 1]
        out[i, 5] = target_w + delta_w * p[k, _DECAY + 2]
        int_u = target_u * dt + delta_u * t_u * p[k, _GROWTH]
        int_v = target_v * dt + delta_v * t_v * p[k, _GROWTH + 1]
        int_w = target_w * dt + delta_w * t_w * p[k, _GROWTH + 2]
        # the nodes' velocities in the frame of the step's start heading, turned once at the end
        bx = by = 0.0
        for j in range(4):
            t, weight, nd = p[k, _NT + j], p[k, _NW + j], _ND + 3 * j
            u = target_u + delta_u * p[k, nd]
            v = target_v + delta_v * p[k, nd + 1]
            s, c, _ = turn(target_w * t + delta_w * t_w * (1.0 - p[k, nd + 2]))
            bx += weight * (c * u - s * v)
            by += weight * (s * u + c * v)
        sx, sy = hc * bx - hs * by, hs * bx + hc * by
    else:
        n_panels = max(1, math.ceil(dt / p[k, PANEL]))
        out[i, 3] = target_u + delta_u * math.exp(-dt / t_u)
        out[i, 4] = target_v + delta_v * math.exp(-dt / t_v)
        out[i, 5] = target_w + delta_w * math.exp(-dt / t_w)
        # integral of the twist over the step: target dt + delta T (1 - e^{-dt/T})
        int_u = target_u * dt + delta_u * t_u * (-math.expm1(-dt / t_u))
        int_v = target_v * dt + delta_v * t_v * (-math.expm1(-dt / t_v))
        int_w = target_w * dt + delta_w * t_w * (-math.expm1(-dt / t_w))
        sx, sy = _gl_sum(
            4 * n_panels, n_panels, dt, phi, target_u, target_v, target_w,
            delta_u, delta_v, delta_w, t_u, t_v, t_w,
        )  # fmt: skip
    out[i, 0] = state[i, 0] + sx
    out[i, 1] = state[i, 1] + sy
    out[i, 2] = state[i, 2] + int_w
    q1, q2, q3 = wheel_speeds(int_u, int_v, int_w, p[k, WHEEL_DISTANCE])
    to_motor = p[k, TO_MOTOR]
    out[i, 6] = state[i, 6] + q1 * to_motor
    out[i, 7] = state[i, 7] + q2 * to_motor
    out[i, 8] = state[i, 8] + q3 * to_motor


@njit(cache=True, inline="always", **CONTRACT)
def prepare_step(code, p, k, dt) -> None:
    """Fill row ``k`` of ``p``'s dt-dependent step constants now rather than at its first step
    (:func:`plant_step`), so that a row shared by robots stepped in parallel is only read. Only
    a first-order plant whose step of ``dt`` is one quadrature panel keeps such constants; for
    any other plant or ``dt`` this does nothing."""
    if code == FIRST_ORDER and max(1, math.ceil(dt / p[k, PANEL])) == 1:
        _first_order_constants(p, k, dt)


@njit(cache=True, inline="always", **CONTRACT)
def _first_order_constants(p, k, dt) -> None:
    """Fill row ``k``'s step constants (:data:`STEP_DT` ... :data:`NODE_DECAY`) for a one-panel
    step of ``dt``, with the operations of the general step (:func:`_gl_term`)."""
    for a in range(3):
        tc = p[k, _T + a]
        p[k, _DECAY + a] = math.exp(-dt / tc)
        p[k, _GROWTH + a] = -math.expm1(-dt / tc)
    for j in range(4):
        t, weight = _gl_node(j, 1, dt)
        p[k, _NT + j], p[k, _NW + j] = t, weight
        for a in range(3):
            p[k, _ND + 3 * j + a] = math.exp(-t / p[k, _T + a])
    p[k, STEP_DT] = dt


@njit(cache=True, **CONTRACT)
def _gl_node(k, n_panels, dt):
    """Time and weight of node ``k`` of the composite rule over ``[0, dt]``."""
    panel, i = k // 4, k % 4
    step = dt / n_panels  # the panel edges of numpy.linspace(0, dt, n_panels + 1)
    start = panel * step + 0.0
    end = dt if panel + 1 == n_panels else (panel + 1) * step + 0.0
    half = 0.5 * (end - start)
    node = _N0 if i == 0 else _N1 if i == 1 else _N2 if i == 2 else _N3
    weight = _W0 if i == 0 else _W1 if i == 1 else _W2 if i == 2 else _W3
    return start + half + half * node, half * weight


@njit(cache=True, **CONTRACT)
def _gl_term(k, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw):
    """Node ``k`` of the composite rule: weight times the world velocity ``(x', y')``."""
    t, weight = _gl_node(k, n_panels, dt)
    u = tu + du * math.exp(-t / cu)
    v = tv + dv * math.exp(-t / cv)
    decay_w = math.exp(-t / cw)
    heading = phi + tw * t + dw * cw * (1.0 - decay_w)
    c, s = math.cos(heading), math.sin(heading)
    return weight * (c * u - s * v), weight * (s * u + c * v)


@njit(cache=True, **COUNTED, **CONTRACT)  # its explicit stack is allocated
def _gl_sum(n, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw):
    """Sum of the ``n`` nodes in the pairwise order of ``numpy.sum``: blocks of at most 128
    nodes, halved recursively (without recursion here: an explicit stack, for long steps)."""
    if n <= 128:
        return _gl_block(0, n, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    depth = 64  # halvings of n > 2^64 nodes
    starts = np.empty(depth, np.int64)
    sizes = np.empty(depth, np.int64)
    left_done = np.zeros(depth, np.bool_)
    left_x, left_y = np.empty(depth), np.empty(depth)
    top = 0
    starts[0], sizes[0] = 0, n
    while True:
        lo, m = starts[top], sizes[top]
        if m > 128:  # descend into the left half
            half = m // 2
            half -= half % 8
            top += 1
            starts[top], sizes[top], left_done[top] = lo, half, False
            continue
        rx, ry = _gl_block(lo, m, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
        while True:  # hand the sum up until a right half is still to do
            top -= 1
            if top < 0:
                return rx, ry
            if left_done[top]:
                rx, ry = left_x[top] + rx, left_y[top] + ry
                continue
            left_done[top] = True
            left_x[top], left_y[top] = rx, ry
            half = sizes[top] // 2
            half -= half % 8
            starts[top + 1] = starts[top] + half
            sizes[top + 1], left_done[top + 1] = sizes[top] - half, False
            top += 1
            break


@njit(cache=True, **CONTRACT)
def _gl_block(lo, n, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw):
    """Sum of the nodes ``lo, ..., lo + n - 1``, ``n <= 128``, as ``numpy.sum`` adds them."""
    if n < 8:
        rx = ry = 0.0
        for k in range(lo, lo + n):
            ax, ay = _gl_term(k, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
            rx += ax
            ry += ay
        return rx, ry
    # eight accumulators, node j into accumulator j % 8
    blocks = n - n % 8
    x0, y0 = _gl_column(lo + 0, lo + blocks, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    x1, y1 = _gl_column(lo + 1, lo + blocks, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    x2, y2 = _gl_column(lo + 2, lo + blocks, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    x3, y3 = _gl_column(lo + 3, lo + blocks, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    x4, y4 = _gl_column(lo + 4, lo + blocks, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    x5, y5 = _gl_column(lo + 5, lo + blocks, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    x6, y6 = _gl_column(lo + 6, lo + blocks, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    x7, y7 = _gl_column(lo + 7, lo + blocks, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    rx = ((x0 + x1) + (x2 + x3)) + ((x4 + x5) + (x6 + x7))
    ry = ((y0 + y1) + (y2 + y3)) + ((y4 + y5) + (y6 + y7))
    for k in range(lo + blocks, lo + n):
        ax, ay = _gl_term(k, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
        rx += ax
        ry += ay
    return rx, ry


@njit(cache=True, **CONTRACT)
def _gl_column(first, end, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw):
    """Sum of the nodes ``first, first + 8, ...`` before ``end``, in order."""
    rx, ry = _gl_term(first, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
    for k in range(first + 8, end, 8):
        ax, ay = _gl_term(k, n_panels, dt, phi, tu, tv, tw, du, dv, dw, cu, cv, cw)
        rx += ax
        ry += ay
    return rx, ry


# --- motor plant ---------------------------------------------------------------------------------
# Complex numbers are (real, imaginary) pairs of floats.
@njit(cache=True, **CONTRACT)
def _cmul(ar, ai, br, bi):
    """``(ar + i ai) (br + i bi)``."""
    return ar * br - ai * bi, ar * bi + ai * br


@njit(cache=True, **CONTRACT)
def _clip(x, limit):
    return min(max(x, -limit), limit)


@njit(cache=True, **CONTRACT)
def _wheel_forces_to_body(f1, f2, f3, ll):
    """``T^T f``: body force and torque from the wheel forces (SPEC 3 step 2)."""
    return _S3 / 2 * (f3 - f1), 0.5 * (f1 + f3) - f2, ll * (f1 + f2 + f3)


@njit(cache=True, **CONTRACT)
def _arc_step(x, y, hc, hs, zu, zv, w, h):
    """Advance world position ``x + i y`` and heading phasor ``hc + i hs = e^{i phi}`` along an
    arc: the body twist ``z = zu + i zv``, ``w`` is constant over ``h``; the displacement is
    ``z h e^{i (phi + w h / 2)} sinc(w h / 2)`` (see :func:`arc`).
    Returns ``(x, y, hc, hs)``.
    """
    half = 0.5 * h * w
    ts, tc, ratio = turn(half)
    mc, ms = _cmul(hc, hs, tc, ts)  # heading at mid-step
    du, dv = _cmul(zu, zv, mc, ms)
    k = h * ratio
    hc, hs = _cmul(mc, ms, tc, ts)
    return x + du * k, y + dv * k, hc, hs


@njit(cache=True, **CONTRACT)
def _pid(e, integral, derivative, previous, kp, c_i, a_d, b_d, limit):
    """One sample of :meth:`DiscretePID.step` for one wheel, output limits ``+-limit``:
    ``(output, integral, derivative)``; the new previous error is ``e``."""
    derivative = a_d * derivative + b_d * (e - previous)
    candidate = integral + c_i * (e + previous)
    rest = 0.0 + kp * e + derivative
    unsat = rest + candidate
    increment = candidate - integral
    freeze = (unsat > limit and increment > 0) or (unsat < -limit and increment < 0)
    if not freeze:
        integral = candidate
    return min(max(rest + integral, -limit), limit), integral, derivative


# compiled on its own without reference counting (it allocates nothing), so that the
# environments' step kernels, which are compiled without, need not inline it
@njit(cache=True, **UNCOUNTED, **CONTRACT)
def _motor_step(p, k, state, cu, cv, cw, voltage_input, dt, out, i, hc, hs) -> None:
    n = max(1, math.floor(dt * p[k, INNER_RATE] + 0.5))  # round half up
    h = dt / n
    ll = p[k, WHEEL_DISTANCE]
    v_batt, duty_scale = p[k, BATTERY_VOLTAGE], p[k, DUTY_SCALE]
    coulomb, slip = p[k, COULOMB] != 0.0, p[k, SLIP] != 0.0
    smooth = p[k, COULOMB_SMOOTHING]
    pid = p[k, CONTROLLER] == PID
    # voltages held, or the controller's gains for this period
    held1 = _clip(cu * duty_scale, v_batt)
    held2 = _clip(cv * duty_scale, v_batt)
    held3 = _clip(cw * duty_scale, v_batt)
    ref_u, ref_v, ref_w = cu, cv, cw
    kp_u, kp_v, kp_w = p[k, _KP], p[k, _KP + 1], p[k, _KP + 2]
    ffref_u, ffref_v, ffref_w = p[k, _FF] * ref_u, p[k, _FF + 1] * ref_v, p[k, _FF + 2] * ref_w
    qr1, qr2, qr3 = wheel_speeds(ref_u, ref_v, ref_w, ll)
    pkp1, pkp2, pkp3 = p[k, _PID_KP], p[k, _PID_KP + 1], p[k, _PID_KP + 2]
    tf = p[k, PID_FILTER] if p[k, PID_FILTER] > 0.0 else 4.0 * h
    # DiscretePID.coefficients at the inner period h
    ci1, ci2, ci3 = p[k, _KI] * h / 2.0, p[k, _KI + 1] * h / 2.0, p[k, _KI + 2] * h / 2.0  # (5.4)
    a_d = (2.0 * tf - h) / (2.0 * tf + h)  # filtered (5.5)
    bd1 = 2.0 * p[k, _KD] / (2.0 * tf + h)
    bd2 = 2.0 * p[k, _KD + 1] / (2.0 * tf + h)
    bd3 = 2.0 * p[k, _KD + 2] / (2.0 * tf + h)
    supply = p[k, SUPPLY_VOLTAGE]
    pid_used = pid and not voltage_input
    if pid:
        i1, i2, i3 = state[i, 15], state[i, 16], state[i, 17]
        d1, d2, d3 = state[i, 18], state[i, 19], state[i, 20]
        e1, e2, e3 = state[i, 21], state[i, 22], state[i, 23]
    else:
        i1 = i2 = i3 = d1 = d2 = d3 = e1 = e2 = e3 = 0.0

    x, y, phi, u, v, w = (
        state[i, 0],
        state[i, 1],
        state[i, 2],
        state[i, 3],
        state[i, 4],
        state[i, 5],
    )
    th1, th2, th3 = state[i, 6], state[i, 7], state[i, 8]
    q1, q2, q3 = state[i, 9], state[i, 10], state[i, 11]
    # e^{i phi} in (hc, hs), advanced by phasors
    volt1 = volt2 = volt3 = 0.0
    m1, m2, m3 = q1, q2, q3
    sum_u = sum_v = sum_w = turned = 0.0
    # the constants of the two integrators (the other one's stay 0)
    a_tr = a_rot = inv_a_rot = e_tr = e_rot = e_rot_half = mean_rot = b_tr = b_rot = c_cor = 0.0
    fc_tr = fc_rot = jw = jw_eff = inv_m = inv_j = diag = off = limit = gamma = fc = 0.0
    half_travel = 0.0
    iterations = 0
    if not slip:
        # Per period, voltages held: yaw w' = -a_r w + b_w is solved exactly; translation
        # z' = -(a_t + i c w) z + b_z with z = u + i v (Coriolis: c = m / m_t) is solved
        # exactly for w held at its value in the middle of the period.
        a_tr, a_rot = p[k, A_TR], p[k, A_ROT]
        inv_a_rot = 1.0 / a_rot
        e_tr = math.exp(-a_tr * h)
        e_rot, e_rot_half = math.exp(-a_rot * h), math.exp(-0.5 * a_rot * h)
        mean_rot = -math.expm1(-a_rot * h) / (a_rot * h)  # mean of e^{-a t} over a period
        b_tr, b_rot, c_cor = p[k, B_TR], p[k, B_ROT], p[k, C_COR]  # acceleration per volt
        fc_tr, fc_rot = p[k, FC_TR], p[k, FC_ROT]
    else:
        # Periods with traction-limited wheels: semi-implicit Euler with contact impulses.
        jw = p[k, WHEEL_MASS]
        jw_eff = p[k, WHEEL_MASS] + h * p[k, BETA]  # wheel inertia with the implicit damping
        inv_m, inv_j = p[k, INV_MASS], p[k, INV_J_R]
        diag = p[k, DIAG_BODY] + 1.0 / jw_eff  # A = T M^-1 T^T + I / jw_eff
        off = p[k, OFF_DIAG]
        limit = p[k, TRACTION_LIMIT] * h  # impulse bound per wheel and period
        gamma, fc = p[k, GAMMA], p[k, COULOMB_FORCE]
        half_travel = 0.5 * h * p[k, GEAR_RATIO] / p[k, WHEEL_RADIUS]
        iterations = int(p[k, CONTACT_ITERATIONS])
    for _ in range(n):
        if voltage_input:
            volt1, volt2, volt3 = held1, held2, held3
        else:
            # what the controller measures: the wheels' speeds (with slip their own state,
            # else those of the body twist) and the mode twist they give
            if slip:
                m1, m2, m3 = q1, q2, q3
            if pid_used:
                if not slip:
                    m1, m2, m3 = wheel_speeds(u, v, w, ll)
                raw1, i1, d1 = _pid(qr1 - m1, i1, d1, e1, pkp1, ci1, a_d, bd1, supply)
                raw2, i2, d2 = _pid(qr2 - m2, i2, d2, e2, pkp2, ci2, a_d, bd2, supply)
                raw3, i3, d3 = _pid(qr3 - m3, i3, d3, e3, pkp3, ci3, a_d, bd3, supply)
                e1, e2, e3 = qr1 - m1, qr2 - m2, qr3 - m3
            else:
                tu, tv, tw = body_twist(m1, m2, m3, ll) if slip else (u, v, w)
                raw1, raw2, raw3 = wheel_speeds(
                    kp_u * (ref_u - tu) + ffref_u,
                    kp_v * (ref_v - tv) + ffref_v,
                    kp_w * (ref_w - tw) + ffref_w,
                    ll,
                )
            volt1 = _clip(raw1 * duty_scale, v_batt)
            volt2 = _clip(raw2 * duty_scale, v_batt)
            volt3 = _clip(raw3 * duty_scale, v_batt)
        if not slip:
            fu, fv, fw = _wheel_forces_to_body(volt1, volt2, volt3, ll)
            bu, bv, bw = b_tr * fu, b_tr * fv, b_rot * fw
            if coulomb:
                m1, m2, m3 = wheel_speeds(u, v, w, ll)
                cu, cv, cw = _wheel_forces_to_body(
                    math.tanh(m1 / smooth), math.tanh(m2 / smooth), math.tanh(m3 / smooth), ll
                )
                bu, bv, bw = bu - fc_tr * cu, bv - fc_tr * cv, bw - fc_rot * cw
            w_inf = bw * inv_a_rot
            dw = w - w_inf
            spin = c_cor * h * (w_inf + e_rot_half * dw)  # Coriolis angle of the period
            lam_r, lam_i = a_tr * h, spin  # lambda h, with z = u + i v
            s_spin, c_spin, _ = turn(spin)
            dec_r, dec_i = e_tr * c_spin, -e_tr * s_spin  # exp(-lambda h)
            # 1 / (lambda h), one division for both quotients below: |lambda h|^2 is formed
            # directly (no scaling), exact enough far from overflow and underflow
            inv_l2 = 1.0 / (lam_r * lam_r + lam_i * lam_i)
            rl_r, rl_i = lam_r * inv_l2, -lam_i * inv_l2
            zi_u, zi_v = _cmul(bu * h, bv * h, rl_r, rl_i)  # z_inf
            du, dv = u - zi_u, v - zi_v
            g_r, g_i = _cmul(1.0 - dec_r, -dec_i, rl_r, rl_i)
            mu, mv = _cmul(g_r, g_i, du, dv)
            zm_u, zm_v = zi_u + mu, zi_v + mv  # mean over the period
            wm = w_inf + mean_rot * dw
            x, y, hc, hs = _arc_step(x, y, hc, hs, zm_u, zm_v, wm, h)
            sum_u, sum_v, sum_w = sum_u + zm_u, sum_v + zm_v, sum_w + wm
            eu, ev = _cmul(dec_r, dec_i, du, dv)
            u, v = zi_u + eu, zi_v + ev
            w = w_inf + e_rot * dw
        else:
            dr1, dr2, dr3 = gamma * volt1, gamma * volt2, gamma * volt3
            if coulomb:
                dr1 = dr1 - fc * math.tanh(q1 / smooth)
                dr2 = dr2 - fc * math.tanh(q2 / smooth)
                dr3 = dr3 - fc * math.tanh(q3 / smooth)
            qs1 = (jw * q1 + h * dr1) / jw_eff
            qs2 = (jw * q2 + h * dr2) / jw_eff
            qs3 = (jw * q3 + h * dr3) / jw_eff
            us, vs, ws = u + h * w * v, v - h * w * u, w  # Coriolis, per unit mass
            r1, r2, r3 = wheel_speeds(us, vs, ws, ll)
            p1, p2, p3 = _box_solve(qs1 - r1, qs2 - r2, qs3 - r3, diag, off, limit, iterations)
            fu, fv, fw = _wheel_forces_to_body(p1, p2, p3, ll)
            un, vn, wn = us + inv_m * fu, vs + inv_m * fv, ws + inv_j * fw
            qn1, qn2, qn3 = qs1 - p1 / jw_eff, qs2 - p2 / jw_eff, qs3 - p3 / jw_eff
            wm = 0.5 * (w + wn)
            x, y, hc, hs = _arc_step(x, y, hc, hs, 0.5 * (u + un), 0.5 * (v + vn), wm, h)
            turned = turned + wm * h
            th1 = th1 + half_travel * (q1 + qn1)
            th2 = th2 + half_travel * (q2 + qn2)
            th3 = th3 + half_travel * (q3 + qn3)
            u, v, w, q1, q2, q3 = un, vn, wn, qn1, qn2, qn3
    if not slip:
        turned = sum_w * h
        to_motor = p[k, TO_MOTOR]
        t1, t2, t3 = wheel_speeds(sum_u * h, sum_v * h, turned, ll)
        th1, th2, th3 = th1 + to_motor * t1, th2 + to_motor * t2, th3 + to_motor * t3
        q1, q2, q3 = wheel_speeds(u, v, w, ll)
    out[i, 0], out[i, 1], out[i, 2] = x, y, phi + turned
    out[i, 3], out[i, 4], out[i, 5] = u, v, w
    out[i, 6], out[i, 7], out[i, 8] = th1, th2, th3
    out[i, 9], out[i, 10], out[i, 11] = q1, q2, q3
    out[i, 12], out[i, 13], out[i, 14] = volt1, volt2, volt3
    if pid:  # the controller's memory; unchanged under voltage input
        out[i, 15], out[i, 16], out[i, 17] = i1, i2, i3
        out[i, 18], out[i, 19], out[i, 20] = d1, d2, d3
        out[i, 21], out[i, 22], out[i, 23] = e1, e2, e3


@njit(cache=True, **CONTRACT)
def _box_solve(b1, b2, b3, diag, off, limit, iterations):
    """Impulses ``p`` of ``A p = b`` with ``|p_j| <= limit``, ``A = (d - o) I + o 1 1^T``.

    The unconstrained solution (Sherman-Morrison) is exact when it is inside the box; otherwise
    projected Gauss-Seidel sweeps, which converge for the symmetric positive definite ``A``.
    """
    total = b1 + b2 + b3
    base = diag - off
    f1 = (b1 - off * total / (base + 3.0 * off)) / base
    f2 = (b2 - off * total / (base + 3.0 * off)) / base
    f3 = (b3 - off * total / (base + 3.0 * off)) / base
    p1, p2, p3 = _clip(f1, limit), _clip(f2, limit), _clip(f3, limit)
    if p1 == f1 and p2 == f2 and p3 == f3:
        return p1, p2, p3
    for _ in range(iterations):
        p1 = _clip(p1 + (b1 - base * p1 - off * (p1 + p2 + p3)) / diag, limit)
        p2 = _clip(p2 + (b2 - base * p2 - off * (p1 + p2 + p3)) / diag, limit)
        p3 = _clip(p3 + (b3 - base * p3 - off * (p1 + p2 + p3)) / diag, limit)
    return p1, p2, p3


@njit(cache=True, **CONTRACT)
def step_rows(code, vectors, states, commands, voltage_input, dt, out) -> None:
    """:func:`plant_step` for every row: ``vectors`` ``(B, P)`` (or ``(1, P)``, shared by all
    rows), ``states`` and ``out`` ``(B, S)``, ``commands`` ``(B, 3)``."""
    for i in range(states.shape[0]):
        plant_step(code, vectors, states, commands[i, 0], commands[i, 1], commands[i, 2],
                   voltage_input, dt, out, i)  # fmt: skip
