"""Plants of the Robotino: body-twist set-point in, new state out, for any step ``dt``.

State layout (flat float64, leading batch axes allowed):

========  ======================================================  =====================
index     content                                                 unit
========  ======================================================  =====================
0-2       world pose ``x, y, phi`` (``phi`` continuous, unwrapped)  m, m, rad
3-5       body twist ``u, v, w``                                  m/s, m/s, rad/s
6-8       cumulative motor-shaft angles (what the encoders count)  rad
9-        plant-specific extras (see each plant)
========  ======================================================  =====================

Every plant is a frozen dataclass with ``name``, ``params``, ``state_size``,
``initial_state(pose, twist=None)`` and a pure ``step(state, command, dt)``, which checks its
inputs (``ValueError`` naming the bad one); ``check=False`` skips the checks for callers that
have validated them, such as the environments. Parameters may be
per-robot arrays of shape ``batch_shape`` (see :class:`RobotinoParams`); they broadcast against
the state's leading axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robotino_gym.model import kinematics
from robotino_gym.model.kinematics import check_vec3
from robotino_gym.model.params import (
    IDENTIFIED_K,
    IDENTIFIED_T,
    RANDOMISED_FIELDS,
    RobotinoParams,
)
from robotino_gym.model.wheel_controller import (
    FIRMWARE_RATE,
    DiscretePID,
    FirmwareController,
    PIDState,
)

POSE = slice(0, 3)
TWIST = slice(3, 6)
WHEEL_ANGLES = slice(6, 9)
BASE_STATE_SIZE = 9

_S3 = math.sqrt(3.0)
#: What randomisation changes in the physical plants' parameters (``k_e`` follows ``k_t``).
_RANDOMISED = (*RANDOMISED_FIELDS, "k_e")


class Plant(Protocol):
    """The interface shared by all plants."""

    name: str
    params: RobotinoParams
    __dataclass_fields__: ClassVar[dict[str, Any]]  # every plant is a dataclass

    @property
    def state_size(self) -> int: ...

    def initial_state(self, pose: ArrayLike, twist: ArrayLike | None = None) -> NDArray: ...

    def randomised_values(self) -> dict[str, NDArray]: ...

    def with_randomised_values(self, values: dict[str, NDArray]) -> Plant: ...

    def step(
        self, state: ArrayLike, command: ArrayLike, dt: float, *, check: bool = True
    ) -> NDArray: ...


# --- validation helpers ----------------------------------------------------------------------
def _check_dt(dt: float) -> float:
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating, np.integer)):
        raise ValueError(f"dt must be a positive float (seconds), got {dt!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite float (seconds), got {dt!r}")
    return float(dt)


def _check_state(state: ArrayLike, size: int) -> NDArray[np.float64]:
    s = np.asarray(state, dtype=float)
    if s.ndim == 0 or s.shape[-1] != size:
        raise ValueError(f"state must have shape (..., {size}), got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("state must be finite, got NaN or inf in state")
    return s


def _col(x: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(x, dtype=float)[..., None]


# --- component-wise kinematics for the inner loops (no stacking) ---------------------------
def _t_apply(u, v, w, ll):
    """``T (u, v, w)`` as three arrays (2.11)."""
    lw = ll * w
    return -_S3 / 2 * u + 0.5 * v + lw, -v + lw, _S3 / 2 * u + 0.5 * v + lw


def _tt_apply(f1, f2, f3, ll):
    """``T^T f``: body force and torque from the wheel forces (SPEC 3 step 2)."""
    return _S3 / 2 * (f3 - f1), 0.5 * (f1 + f3) - f2, ll * (f1 + f2 + f3)


def _tinv_apply(q1, q2, q3, ll):
    """``T^-1 q`` as three arrays."""
    return _S3 / 3 * (q3 - q1), (q1 + q3 - 2.0 * q2) / 3.0, (q1 + q2 + q3) / (3.0 * ll)


# The inner loops run on arrays (batches) or, for one robot, on Python floats, which is about
# ten times faster than 0-d numpy arrays; these helpers accept both and do the same operations
# either way, elementwise, so a robot's result does not depend on its batch. Complex numbers are
# written as (real, imaginary) pairs: NumPy's complex multiply and divide round differently
# from Python's; its float64 sin, cos and exp agree with the C library's bit for bit.


def _clip(x, limit):
    if isinstance(x, float):
        return min(max(x, -limit), limit)
    return np.clip(x, -limit, limit)


def _tanh(x):
    # NumPy's tanh, for floats too: its vectorised tanh rounds differently from the C library's
    return float(np.tanh(x)) if isinstance(x, float) else np.tanh(x)


def _cos_sin(x):
    """``(cos x, sin x)``: the phasor ``e^{i x}``."""
    if isinstance(x, float):
        return math.cos(x), math.sin(x)
    return np.cos(x), np.sin(x)


def _sinc(x):
    """``sin(x) / x``, 1 at 0."""
    if isinstance(x, float):
        return math.sin(x) / x if x != 0.0 else 1.0
    zero = x == 0.0
    return np.where(zero, 1.0, np.sin(x) / np.where(zero, 1.0, x))


def _cmul(ar, ai, br, bi):
    """``(ar + i ai) (br + i bi)``."""
    return ar * br - ai * bi, ar * bi + ai * br


def _cdiv(ar, ai, br, bi):
    """``(ar + i ai) / (br + i bi)``; ``|b|^2`` is formed directly (no scaling), which is
    exact enough for the plant's ``b``, far from overflow and underflow."""
    d = br * br + bi * bi
    return (ar * br + ai * bi) / d, (ai * br - ar * bi) / d


def _arc_step(x, y, hc, hs, zu, zv, w, h):
    """Advance world position ``x + i y`` and heading phasor ``hc + i hs = e^{i phi}`` along an
    arc: the body twist ``z = zu + i zv``, ``w`` is constant over ``h``; the displacement is
    ``z h e^{i (phi + w h / 2)} sinc(w h / 2)`` (see :func:`kinematics.integrate_pose`).
    Returns ``(x, y, hc, hs)``.
    """
    half = 0.5 * h * w
    tc, ts = _cos_sin(half)
    mc, ms = _cmul(hc, hs, tc, ts)  # heading at mid-step
    du, dv = _cmul(zu, zv, mc, ms)
    k = h * _sinc(half)
    return (x + du * k, y + dv * k, *_cmul(mc, ms, tc, ts))


def rigid_body_derivative(
    twist: ArrayLike,
    voltage: ArrayLike,
    params: RobotinoParams | None = None,
    coulomb: bool = False,
) -> NDArray[np.float64]:
    """Body acceleration ``(u_dot, v_dot, w_dot)`` of the decoupled model of SPEC 3, step 4.

    ``m_t u_dot = m w v - 1.5 beta u + gamma (T^T U)_u`` and so on, with applied wheel
    voltages ``U`` [V]; ``coulomb`` adds the motors' Coulomb torque (hard sign).
    """
    p = RobotinoParams() if params is None else params
    xi = check_vec3("twist", twist)
    volts = check_vec3("voltage", voltage)
    u, v, w = xi[..., 0], xi[..., 1], xi[..., 2]
    ll = p.wheel_distance
    f = [p.gamma * volts[..., j] for j in range(3)]
    if coulomb:
        q = _t_apply(u, v, w, ll)
        f = [fj - p.coulomb_force * np.sign(qj) for fj, qj in zip(f, q, strict=True)]
    fu, fv, fw = _tt_apply(f[0], f[1], f[2], ll)
    u_dot = (p.mass * w * v - 1.5 * p.beta * u + fu) / p.m_t
    v_dot = (-p.mass * w * u - 1.5 * p.beta * v + fv) / p.m_t
    w_dot = (-3.0 * ll**2 * p.beta * w + fw) / p.J_t
    return np.stack(np.broadcast_arrays(u_dot, v_dot, w_dot), axis=-1)


# --- base ------------------------------------------------------------------------------------
_P = TypeVar("_P", bound="_PlantBase")


@dataclass(frozen=True)
class _PlantBase:
    params: RobotinoParams = field(default_factory=RobotinoParams)

    name: ClassVar[str] = ""

    @property
    def state_size(self) -> int:
        return BASE_STATE_SIZE

    def _extras(self, twist: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        return []

    def randomised_values(self) -> dict[str, NDArray[np.float64]]:
        """The values :func:`randomise_plant` draws, by name: here the parameters of
        :data:`RANDOMISED_FIELDS` and ``k_e`` (which follows ``k_t``), each of the params'
        batch shape."""
        p = self.params
        return {name: np.asarray(getattr(p, name), dtype=float) for name in _RANDOMISED}

    def with_randomised_values(self: _P, values: dict[str, Any]) -> _P:
        """This plant with the values of :meth:`randomised_values` replaced (e.g. per robot)."""
        return replace(self, params=replace(self.params, **values))

    def initial_state(self, pose: ArrayLike, twist: ArrayLike | None = None) -> NDArray:
        """State at ``pose`` ``(..., 3)`` moving with body ``twist`` (default at rest).

        Encoder angles start at zero; plant extras start consistent with the twist.
        """
        pose = check_vec3("pose", pose)
        twist = np.zeros(3) if twist is None else check_vec3("twist", twist)
        shape = np.broadcast_shapes(pose.shape[:-1], twist.shape[:-1], self.params.batch_shape)
        pose = np.broadcast_to(pose, (*shape, 3))
        twist = np.broadcast_to(twist, (*shape, 3))
        parts = [pose, twist, np.zeros((*shape, 3)), *self._extras(twist)]
        return np.concatenate(parts, axis=-1)

    def _prepare(self, state, command, dt, name="command", check=True):
        """``state``, ``command`` and ``dt`` checked and broadcast against the parameters;
        ``check=False`` (for callers that validated them) only broadcasts."""
        if not check:
            s, cmd = np.asarray(state, dtype=float), np.asarray(command, dtype=float)
            shape = np.broadcast_shapes(s.shape[:-1], cmd.shape[:-1], self.params.batch_shape)
            return np.broadcast_to(s, (*shape, s.shape[-1])), np.broadcast_to(cmd, (*shape, 3)), dt
        dt = _check_dt(dt)
        s = _check_state(state, self.state_size)
        cmd = check_vec3(name, command)
        shape = np.broadcast_shapes(s.shape[:-1], cmd.shape[:-1], self.params.batch_shape)
        return np.broadcast_to(s, (*shape, s.shape[-1])), np.broadcast_to(cmd, (*shape, 3)), dt


# --- kinematic -------------------------------------------------------------------------------
@dataclass(frozen=True)
class KinematicPlant(_PlantBase):
    """The commanded twist is the velocity (no dynamics); pose integrated exactly (arc)."""

    name: ClassVar[str] = "kinematic"

    def step(
        self, state: ArrayLike, command: ArrayLike, dt: float, *, check: bool = True
    ) -> NDArray[np.float64]:
        s, cmd, dt = self._prepare(state, command, dt, check=check)
        out = np.empty_like(s)
        out[..., POSE] = kinematics.integrate_pose(s[..., POSE], cmd, dt)
        out[..., TWIST] = cmd
        out[..., WHEEL_ANGLES] = s[..., WHEEL_ANGLES] + dt * kinematics.motor_speeds(
            cmd, self.params
        )
        return out


# --- first order -----------------------------------------------------------------------------
# Composite Gauss-Legendre rule for the pose integral of the first-order plant.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(4)


@dataclass(frozen=True)
class FirstOrderPlant(_PlantBase):
    """Identified closed loop (4.7): every body axis answers ``gain / (1 + time_constant s)``.

    The twist is discretised exactly by zero-order hold, ``xi+ = k c + (xi - k c) e^{-dt/T}``,
    so any ``dt`` gives the sampled continuous response and steps compose exactly. The heading
    and the encoder angles are integrated in closed form; ``x, y`` by a composite 4-point
    Gauss-Legendre rule on the closed-form integrand (panels of at most ``panel`` seconds; its
    error is below 1e-10 m per step for twists within the robot's limits).

    ``time_constant`` [s] and ``gain`` [-] broadcast against ``(..., 3)`` (per axis, per robot).
    """

    time_constant: ArrayLike = IDENTIFIED_T  # T [s], thesis (4.7)
    gain: ArrayLike = IDENTIFIED_K  # k [-], thesis (4.7)
    panel: float = 0.05  # [s] longest quadrature panel

    name: ClassVar[str] = "first_order"

    def __post_init__(self) -> None:
        for label in ("time_constant", "gain"):
            value = np.asarray(getattr(self, label), dtype=float)
            if not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise ValueError(f"{label} must be finite and > 0, got {getattr(self, label)!r}")
            try:
                np.broadcast_shapes(value.shape, (3,))
            except ValueError:
                raise ValueError(f"{label} must broadcast to (..., 3), got {value.shape}") from None
        if not (math.isfinite(self.panel) and self.panel > 0):
            raise ValueError(f"panel must be > 0 (seconds), got {self.panel!r}")

    def randomised_values(self) -> dict[str, NDArray[np.float64]]:
        """The values :func:`randomise_plant` draws: ``time_constant`` and ``gain``, each
        ``(..., 3)``."""
        values = {n: np.asarray(getattr(self, n), dtype=float) for n in ("time_constant", "gain")}
        return {
            n: np.broadcast_to(v, np.broadcast_shapes(v.shape, (3,))) for n, v in values.items()
        }

    def with_randomised_values(self, values: dict[str, Any]) -> FirstOrderPlant:
        """This plant with the values of :meth:`randomised_values` replaced (e.g. per robot)."""
        return replace(self, **values)

    def step(
        self, state: ArrayLike, command: ArrayLike, dt: float, *, check: bool = True
    ) -> NDArray[np.float64]:
        s, cmd, dt = self._prepare(state, command, dt, check=check)
        tc = np.asarray(self.time_constant, dtype=float)
        target = self.gain * cmd
        xi0 = s[..., TWIST]
        delta = xi0 - target
        decay = np.exp(-dt / tc)
        xi1 = target + delta * decay  # exact ZOH
        # integral of the twist over the step: target dt + delta T (1 - e^{-dt/T})
        integral = target * dt + delta * tc * (-np.expm1(-dt / tc))

        # pose: x, y by composite Gauss-Legendre on the closed-form twist and heading
        n_panels = max(1, math.ceil(dt / self.panel))
        edges = np.linspace(0.0, dt, n_panels + 1)
        half = 0.5 * (edges[1:] - edges[:-1])
        t = ((edges[:-1] + half)[:, None] + half[:, None] * _GL_NODES).ravel()
        weights = (half[:, None] * _GL_WEIGHTS).ravel()
        tc3 = np.broadcast_to(tc, (*np.shape(tc)[:-1], 3)) if np.ndim(tc) else np.full(3, tc)
        decay_t = np.exp(-t / tc3[..., None])  # (..., 3, nodes)
        twist_t = target[..., None] + delta[..., None] * decay_t
        phi_t = (
            s[..., 2, None]
            + target[..., 2, None] * t
            + delta[..., 2, None] * tc3[..., 2, None] * (1.0 - decay_t[..., 2, :])
        )
        c, sn = np.cos(phi_t), np.sin(phi_t)
        u_t, v_t = twist_t[..., 0, :], twist_t[..., 1, :]
        out = np.empty_like(s)
        out[..., 0] = s[..., 0] + (weights * (c * u_t - sn * v_t)).sum(axis=-1)
        out[..., 1] = s[..., 1] + (weights * (sn * u_t + c * v_t)).sum(axis=-1)
        out[..., 2] = s[..., 2] + integral[..., 2]
        out[..., TWIST] = xi1
        out[..., WHEEL_ANGLES] = s[..., WHEEL_ANGLES] + kinematics.motor_speeds(
            integral, self.params
        )
        return out


# --- motor -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class MotorPlant(_PlantBase):
    """Rigid body + DC motors (SPEC 3) under the firmware's wheel-speed loop (SPEC 4).

    ``step`` splits ``dt`` into ``n = max(1, round(dt * inner_rate))`` equal periods ``h``
    (halves rounded up). In each the controller computes the wheel voltages from the current
    state; they are scaled from the nominal supply to ``params.battery_voltage`` (PWM), clipped
    to it and held over the period.

    Integration per period, without slip: with the voltages (and the Coulomb force, taken at
    the period's start) held, the yaw mode is solved exactly and the translation, Coriolis
    terms included, exactly for the yaw rate held at its mid-period value (exponential
    integrator; it agrees with a tight DOP853 solution to about 1e-6 m/s); the pose follows
    the period's mean twist on an arc.

    With ``slip=True`` the wheels get their own speed state (state extras) and the traction
    force of each wheel is limited to ``mu m g / 3``: each period is a semi-implicit Euler step
    whose contact impulses solve the box-constrained problem "wheel rim and floor contact move
    together unless that needs more than the traction limit" (projected Gauss-Seidel; exact
    when no wheel slips). A slipping wheel spins while the body gets the limited force, so the
    encoder angles no longer match the body motion.

    Options (off by default): ``coulomb`` adds the motors' Coulomb torque ``T_c``, smoothed as
    ``tanh(q / coulomb_smoothing)`` (explicit: keep ``coulomb_smoothing`` above about 1 mm/s
    at 900 Hz); ``slip`` (above); a battery below nominal is ``params.battery_voltage`` (or
    ``make_plant(..., battery_voltage=...)``). The firmware's undervoltage cut-off at
    ``min_voltage`` is not modelled.

    State extras: wheel surface speeds ``q`` [m/s] (9-11; equal to ``T (u, v, w)`` without
    slip), the applied wheel voltages [V] of the last period (12-14) and, with a
    :class:`DiscretePID` controller, its integral, derivative and previous error per wheel
    (15-23).

    The default controller is :meth:`FirmwareController.calibrated` on the *nominal* parameters
    at ``inner_rate``: the firmware does not know a robot's payload, so robots with other
    (e.g. randomised) parameters answer differently, as real ones would.
    """

    controller: FirmwareController | DiscretePID | None = None
    inner_rate: float = FIRMWARE_RATE  # [Hz], firmware EA05
    coulomb: bool = False
    slip: bool = False
    coulomb_smoothing: float = 0.005  # [m/s] wheel speed at which tanh reaches 76 %
    contact_iterations: int = 8  # projected Gauss-Seidel sweeps (slip only)

    name: ClassVar[str] = "motor"

    WHEEL_SPEEDS: ClassVar[slice] = slice(9, 12)
    VOLTAGES: ClassVar[slice] = slice(12, 15)
    PID_STATE: ClassVar[slice] = slice(15, 24)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.inner_rate) and self.inner_rate > 0):
            raise ValueError(f"inner_rate must be > 0 (Hz), got {self.inner_rate!r}")
        if not (math.isfinite(self.coulomb_smoothing) and self.coulomb_smoothing > 0):
            raise ValueError(f"coulomb_smoothing must be > 0 (m/s), got {self.coulomb_smoothing!r}")
        if not (isinstance(self.contact_iterations, int) and self.contact_iterations >= 1):
            raise ValueError(
                f"contact_iterations must be an int >= 1, got {self.contact_iterations!r}"
            )
        if self.controller is None:
            calibrated = FirmwareController.calibrated(RobotinoParams(), self.inner_rate)
            object.__setattr__(self, "controller", calibrated)
        elif not isinstance(self.controller, (FirmwareController, DiscretePID)):
            raise ValueError(
                "controller must be a FirmwareController or a DiscretePID, "
                f"got {type(self.controller).__name__}"
            )

    @property
    def state_size(self) -> int:
        return 24 if isinstance(self.controller, DiscretePID) else 15

    def _extras(self, twist):
        q = kinematics.wheel_speeds(twist, self.params)
        extras = [q, np.zeros_like(q)]
        if isinstance(self.controller, DiscretePID):
            extras.append(np.zeros((*q.shape[:-1], 9)))
        return extras

    def currents(self, state: ArrayLike) -> NDArray[np.float64]:
        """Motor currents ``(U - k_e omega) / R`` [A] of the last period, shape ``(..., 3)``."""
        s = _check_state(state, self.state_size)
        p = self.params
        omega = s[..., self.WHEEL_SPEEDS] * _col(p.gear_ratio / p.wheel_radius)
        return (s[..., self.VOLTAGES] - _col(p.k_e) * omega) / _col(p.R)

    def step(
        self, state: ArrayLike, command: ArrayLike, dt: float, *, check: bool = True
    ) -> NDArray[np.float64]:
        """Advance by ``dt`` under the body-twist set-point ``command`` ``(..., 3)``."""
        s, cmd, dt = self._prepare(state, command, dt, check=check)
        return self._simulate(s, dt, command=cmd)

    def step_voltage(
        self, state: ArrayLike, voltage: ArrayLike, dt: float, *, check: bool = True
    ) -> NDArray:
        """Advance by ``dt`` with wheel voltages ``(..., 3)`` held (controller bypassed).

        Voltages are in volts of the nominal supply (PWM duty cycle), scaled to the battery
        and clipped to it like the controller's; the controller state is left unchanged.
        """
        s, volts, dt = self._prepare(state, voltage, dt, name="voltage", check=check)
        return self._simulate(s, dt, voltage=volts)

    # -- integration --
    def _simulate(self, s, dt, command=None, voltage=None):
        p = self.params
        n = max(1, math.floor(dt * self.inner_rate + 0.5))  # round half up
        h = dt / n
        scalar = s.ndim == 1  # one robot: run the loop on Python floats
        cast = float if scalar else np.asarray
        ll = cast(p.wheel_distance)
        v_batt = cast(p.battery_voltage)
        duty_scale = cast(p.battery_voltage / p.supply_voltage)
        col = [cast(s[..., j]) for j in range(15)]

        pid_state = None
        if voltage is not None:
            held = [_clip(cast(voltage[..., j]) * duty_scale, v_batt) for j in range(3)]
        else:
            ref = [cast(command[..., j]) for j in range(3)]
            if isinstance(self.controller, DiscretePID):
                c = s[..., self.PID_STATE]
                pid_state = PIDState(c[..., 0:3], c[..., 3:6], c[..., 6:9])
                pid = replace(self.controller, dt=h)
                q_ref = _t_apply(ref[0], ref[1], ref[2], ll)
                limits = (-_col(p.supply_voltage), _col(p.supply_voltage))
            else:
                assert self.controller is not None  # __post_init__ sets the default
                kp_modes = np.asarray(self.controller.kp, dtype=float)
                ff = np.asarray(self.controller.feedforward, dtype=float)
                kp = [cast(kp_modes[..., j]) for j in range(3)]
                ffref = [cast(ff[..., j]) * ref[j] for j in range(3)]

        def voltages(u, v, w, q):
            """Applied wheel voltages for twist (u, v, w) or measured wheel speeds q."""
            nonlocal pid_state
            if voltage is not None:
                return held
            if pid_state is not None:
                q = _t_apply(u, v, w, ll) if q is None else q
                errors = [r - m for r, m in zip(q_ref, q, strict=True)]
                e = np.stack(np.broadcast_arrays(*errors), axis=-1)
                out, pid_state = pid.step(pid_state, e, limits)
                raw = [cast(out[..., j]) for j in range(3)]
            else:
                if q is not None:  # mode twist seen by the encoders
                    u, v, w = _tinv_apply(q[0], q[1], q[2], ll)
                raw = _t_apply(
                    kp[0] * (ref[0] - u) + ffref[0],
                    kp[1] * (ref[1] - v) + ffref[1],
                    kp[2] * (ref[2] - w) + ffref[2],
                    ll,
                )
            return [_clip(r * duty_scale, v_batt) for r in raw]

        loop = self._slipping if self.slip else self._rolling
        result = loop(col, voltages, n, h, cast)
        out = np.empty(s.shape)
        for j, value in enumerate(result):
            out[..., j] = value
        if isinstance(self.controller, DiscretePID):
            if pid_state is None:
                out[..., self.PID_STATE] = s[..., self.PID_STATE]
            else:
                out[..., 15:18] = pid_state.integral
                out[..., 18:21] = pid_state.derivative
                out[..., 21:24] = pid_state.error
        return out

    def _rolling(self, col, voltages, n, h, cast):
        """Periods without slip; returns the first 15 state columns."""
        # Per period, voltages held: yaw w' = -a_r w + b_w is solved exactly; translation
        # z' = -(a_t + i c w) z + b_z with z = u + i v (Coriolis: c = m / m_t) is solved
        # exactly for w held at its value in the middle of the period.
        p = self.params
        ll = cast(p.wheel_distance)
        a_tr = cast(1.5 * p.beta / p.m_t)
        a_rot = cast(3.0 * p.wheel_distance**2 * p.beta / p.J_t)
        e_tr = cast(np.exp(-a_tr * h))
        e_rot, e_rot_half = cast(np.exp(-a_rot * h)), cast(np.exp(-0.5 * a_rot * h))
        mean_rot = cast(-np.expm1(-a_rot * h) / (a_rot * h))  # mean of e^{-a t} over a period
        b_tr, b_rot = cast(p.gamma / p.m_t), cast(p.gamma / p.J_t)  # acceleration per volt
        c_cor = cast(p.mass / p.m_t)
        fc_tr, fc_rot = cast(p.coulomb_force / p.m_t), cast(p.coulomb_force / p.J_t)
        smooth = self.coulomb_smoothing

        x, y, phi, u, v, w = col[:6]
        hc, hs = _cos_sin(phi)  # e^{i phi}, advanced by phasors
        sum_u = sum_v = sum_w = 0.0
        for _ in range(n):
            volts = voltages(u, v, w, None)
            fu, fv, fw = _tt_apply(volts[0], volts[1], volts[2], ll)
            bu, bv, bw = b_tr * fu, b_tr * fv, b_rot * fw
            if self.coulomb:
                tq = [_tanh(qj / smooth) for qj in _t_apply(u, v, w, ll)]
                cu, cv, cw = _tt_apply(tq[0], tq[1], tq[2], ll)
                bu, bv, bw = bu - fc_tr * cu, bv - fc_tr * cv, bw - fc_rot * cw
            w_inf = bw / a_rot
            dw = w - w_inf
            spin = c_cor * h * (w_inf + e_rot_half * dw)  # Coriolis angle of the period
            lam_r, lam_i = a_tr * h, spin  # lambda h, with z = u + i v
            dc, ds = _cos_sin(-spin)
            dec_r, dec_i = e_tr * dc, e_tr * ds  # exp(-lambda h)
            zi_u, zi_v = _cdiv(bu * h, bv * h, lam_r, lam_i)  # z_inf
            du, dv = u - zi_u, v - zi_v
            g_r, g_i = _cdiv(1.0 - dec_r, -dec_i, lam_r, lam_i)
            mu, mv = _cmul(g_r, g_i, du, dv)
            zm_u, zm_v = zi_u + mu, zi_v + mv  # mean over the period
            wm = w_inf + mean_rot * dw
            x, y, hc, hs = _arc_step(x, y, hc, hs, zm_u, zm_v, wm, h)
            sum_u, sum_v, sum_w = sum_u + zm_u, sum_v + zm_v, sum_w + wm
            eu, ev = _cmul(dec_r, dec_i, du, dv)
            u, v = zi_u + eu, zi_v + ev
            w = w_inf + e_rot * dw
        turned = sum_w * h
        travel = _t_apply(sum_u * h, sum_v * h, turned, ll)
        to_motor = cast(p.gear_ratio / p.wheel_radius)
        theta = [th + to_motor * d for th, d in zip(col[6:9], travel, strict=True)]
        return [x, y, phi + turned, u, v, w, *theta, *_t_apply(u, v, w, ll), *volts]

    def _slipping(self, col, voltages, n, h, cast):
        """Periods with traction-limited wheels; returns the first 15 state columns."""
        p = self.params
        ll = cast(p.wheel_distance)
        jw = cast(p.wheel_mass)
        jw_eff = cast(p.wheel_mass + h * p.beta)  # wheel inertia with the implicit damping
        inv_m, inv_j = cast(1.0 / p.mass), cast(1.0 / p.J_r)
        diag = cast(1.0 / p.mass + p.wheel_distance**2 / p.J_r + 1.0 / jw_eff)
        off = cast(-0.5 / p.mass + p.wheel_distance**2 / p.J_r)  # A = T M^-1 T^T + I / jw_eff
        limit = cast(p.traction_limit * h)  # impulse bound per wheel and period
        gamma, fc = cast(p.gamma), cast(p.coulomb_force)
        half_travel = cast(0.5 * h * p.gear_ratio / p.wheel_radius)
        smooth = self.coulomb_smoothing

        x, y, phi, u, v, w = col[:6]
        theta, q = col[6:9], col[9:12]
        hc, hs = _cos_sin(phi)
        turned = 0.0
        for _ in range(n):
            volts = voltages(u, v, w, q)
            drive = [gamma * uj for uj in volts]
            if self.coulomb:
                drive = [d - fc * _tanh(qj / smooth) for d, qj in zip(drive, q, strict=True)]
            q_star = [(jw * qj + h * d) / jw_eff for qj, d in zip(q, drive, strict=True)]
            us, vs, ws = u + h * w * v, v - h * w * u, w  # Coriolis, per unit mass
            b = [qs - tq for qs, tq in zip(q_star, _t_apply(us, vs, ws, ll), strict=True)]
            imp = _box_solve(b, diag, off, limit, self.contact_iterations)
            fu, fv, fw = _tt_apply(imp[0], imp[1], imp[2], ll)
            un, vn, wn = us + inv_m * fu, vs + inv_m * fv, ws + inv_j * fw
            qn = [qs - pj / jw_eff for qs, pj in zip(q_star, imp, strict=True)]
            wm = 0.5 * (w + wn)
            x, y, hc, hs = _arc_step(x, y, hc, hs, 0.5 * (u + un), 0.5 * (v + vn), wm, h)
            turned = turned + wm * h
            theta = [th + half_travel * (qo + qv) for th, qo, qv in zip(theta, q, qn, strict=True)]
            u, v, w, q = un, vn, wn, qn
        return [x, y, phi + turned, u, v, w, *theta, *q, *volts]


def _box_solve(b, diag, off, limit, iterations):
    """Impulses ``p`` of ``A p = b`` with ``|p_j| <= limit``, ``A = (d - o) I + o 1 1^T``.

    The unconstrained solution (Sherman-Morrison) is exact when it is inside the box; otherwise
    projected Gauss-Seidel sweeps, which converge for the symmetric positive definite ``A``.
    The choice is made per robot, so a robot's impulses do not depend on the others in a batch.
    """
    total = b[0] + b[1] + b[2]
    base = diag - off
    free = [(bj - off * total / (base + 3.0 * off)) / base for bj in b]
    p = [_clip(fj, limit) for fj in free]
    inside = (p[0] == free[0]) & (p[1] == free[1]) & (p[2] == free[2])
    if np.all(inside):
        return p
    for _ in range(iterations):
        for j in range(3):
            residual = b[j] - base * p[j] - off * (p[0] + p[1] + p[2])
            p[j] = _clip(p[j] + residual / diag, limit)
    if isinstance(inside, bool):
        return p
    return [np.where(inside, fj, pj) for fj, pj in zip(free, p, strict=True)]


# --- randomisation -----------------------------------------------------------------------------
def randomise_plant(
    plant: Plant,
    rng: np.random.Generator,
    spread: float = 0.1,
    battery_voltage: tuple[float, float] | None = None,
    size: int | tuple[int, ...] | None = None,
) -> Plant:
    """A copy of ``plant`` with randomised parameters (one robot, or ``size`` robots).

    First-order plant: ``time_constant`` and ``gain`` per axis times ``1 + spread U(-1, 1)``.
    Other plants: :meth:`RobotinoParams.randomised` with relative ``spread`` (mass, J_r,
    k_t = k_e, R, b_m); ``battery_voltage = (low, high)`` draws the battery uniformly [V],
    otherwise it keeps its value.
    """
    if not 0.0 <= spread < 1.0:
        raise ValueError(f"spread must be in [0, 1), got {spread!r}")
    if isinstance(plant, FirstOrderPlant):
        shape = (3,) if size is None else (*np.atleast_1d(size), 3)
        changes = {
            name: getattr(plant, name) * (1.0 + spread * rng.uniform(-1.0, 1.0, shape))
            for name in ("time_constant", "gain")
        }
        return replace(plant, **changes)
    scale = {name: spread for name in RANDOMISED_FIELDS if name != "battery_voltage"}
    params = plant.params.randomised(rng, scale, size=size)
    if battery_voltage is not None:
        low, high = battery_voltage
        if not 0 < low <= high:
            raise ValueError(
                f"battery_voltage must be (low, high) with 0 < low <= high, got {battery_voltage!r}"
            )
        drawn = rng.uniform(low, high, size)
        params = replace(params, battery_voltage=drawn if size is not None else float(drawn))
    return replace(plant, params=params)


# --- factory ---------------------------------------------------------------------------------
PLANTS: dict[str, type] = {
    "kinematic": KinematicPlant,
    "first_order": FirstOrderPlant,
    "motor": MotorPlant,
}


def make_plant(name: str, params: RobotinoParams | None = None, **options) -> Plant:
    """Build the plant ``name`` (``"kinematic"``, ``"first_order"``, ``"motor"``).

    ``options`` are the plant's fields (e.g. ``time_constant=0.05`` or ``slip=True``);
    ``battery_voltage=...`` sets ``params.battery_voltage``.
    """
    if name not in PLANTS:
        raise ValueError(f"name must be one of {sorted(PLANTS)}, got {name!r}")
    params = RobotinoParams() if params is None else params
    if "battery_voltage" in options:
        params = replace(params, battery_voltage=options.pop("battery_voltage"))
    try:
        return PLANTS[name](params=params, **options)
    except TypeError as exc:
        raise ValueError(f"invalid options for plant {name!r}: {exc}") from None
