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

The step itself is one compiled kernel per robot, :func:`robotino_gym.model.kernels.plant_step`,
which the environments' compiled step can call directly; ``step`` checks and broadcasts its
inputs and runs it over the rows.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robotino_gym.model import kernels, kinematics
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
)

POSE = slice(0, 3)
TWIST = slice(3, 6)
WHEEL_ANGLES = slice(6, 9)
BASE_STATE_SIZE = 9

_S3 = math.sqrt(3.0)


class Plant(Protocol):
    """The interface shared by all plants."""

    name: str
    params: RobotinoParams
    __dataclass_fields__: ClassVar[dict[str, Any]]  # every plant is a dataclass

    @property
    def state_size(self) -> int: ...

    def initial_state(self, pose: ArrayLike, twist: ArrayLike | None = None) -> NDArray: ...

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


# --- body force from wheel forces ----------------------------------------------------------
def _tt_apply(f1, f2, f3, ll):
    """``T^T f``: body force and torque from the wheel forces (SPEC 3 step 2)."""
    return _S3 / 2 * (f3 - f1), 0.5 * (f1 + f3) - f2, ll * (f1 + f2 + f3)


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
        q = kinematics.wheel_speeds(xi, p)
        f = [f[j] - p.coulomb_force * np.sign(q[..., j]) for j in range(3)]
    fu, fv, fw = _tt_apply(f[0], f[1], f[2], ll)
    u_dot = (p.mass * w * v - 1.5 * p.beta * u + fu) / p.m_t
    v_dot = (-p.mass * w * u - 1.5 * p.beta * v + fv) / p.m_t
    w_dot = (-3.0 * ll**2 * p.beta * w + fw) / p.J_t
    return np.stack(np.broadcast_arrays(u_dot, v_dot, w_dot), axis=-1)


# --- base ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _PlantBase:
    params: RobotinoParams = field(default_factory=RobotinoParams)

    name: ClassVar[str] = ""

    @property
    def state_size(self) -> int:
        return BASE_STATE_SIZE

    def _extras(self, twist: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        return []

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

    @functools.cached_property  # the plant is immutable: built once, read every step
    def _vector(self) -> NDArray[np.float64]:
        """The per-robot constants of :func:`kernels.plant_step`, ``batch + (P,)``."""
        return kernels.plant_vector(self)

    def _prepare(self, state, command, dt, name="command", check=True):
        """``state``, ``command`` and ``dt`` checked and broadcast against the per-robot
        constants; ``check=False`` (for callers that validated them) only broadcasts."""
        if not check:
            s, cmd = np.asarray(state, dtype=float), np.asarray(command, dtype=float)
        else:
            dt = _check_dt(dt)
            s = _check_state(state, self.state_size)
            cmd = check_vec3(name, command)
        lead, batch = s.shape[:-1], self._vector.shape[:-1]
        if cmd.shape[:-1] != lead or (batch and batch != lead):
            shape = np.broadcast_shapes(lead, cmd.shape[:-1], batch)
            s, cmd = np.broadcast_to(s, (*shape, s.shape[-1])), np.broadcast_to(cmd, (*shape, 3))
        return s, cmd, dt

    def _kernel_step(self, state, command, dt, check, voltage_input=False):
        """The new state by :func:`kernels.plant_step`, one robot per row."""
        name = "voltage" if voltage_input else "command"
        s, cmd, dt = self._prepare(state, command, dt, name=name, check=check)
        size, vectors = s.shape[-1], self._vector
        if vectors.ndim > 1 and vectors.shape[:-1] != s.shape[:-1]:
            vectors = np.broadcast_to(vectors, (*s.shape[:-1], kernels.PLANT_VECTOR_SIZE))
        out = np.empty(s.shape)
        kernels.step_rows(
            kernels.plant_code(self),
            np.array(vectors.reshape(-1, kernels.PLANT_VECTOR_SIZE)),  # writable: see plant_step
            np.ascontiguousarray(s.reshape(-1, size)),
            np.ascontiguousarray(cmd.reshape(-1, 3)),
            voltage_input,
            float(dt),
            out.reshape(-1, size),
        )
        return out


# --- kinematic -------------------------------------------------------------------------------
@dataclass(frozen=True)
class KinematicPlant(_PlantBase):
    """The commanded twist is the velocity (no dynamics); pose integrated exactly (arc)."""

    name: ClassVar[str] = "kinematic"

    def step(
        self, state: ArrayLike, command: ArrayLike, dt: float, *, check: bool = True
    ) -> NDArray[np.float64]:
        return self._kernel_step(state, command, dt, check)


# --- first order -----------------------------------------------------------------------------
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

    def step(
        self, state: ArrayLike, command: ArrayLike, dt: float, *, check: bool = True
    ) -> NDArray[np.float64]:
        return self._kernel_step(state, command, dt, check)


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
        return self._kernel_step(state, command, dt, check)

    def step_voltage(
        self, state: ArrayLike, voltage: ArrayLike, dt: float, *, check: bool = True
    ) -> NDArray:
        """Advance by ``dt`` with wheel voltages ``(..., 3)`` held (controller bypassed).

        Voltages are in volts of the nominal supply (PWM duty cycle), scaled to the battery
        and clipped to it like the controller's; the controller state is left unchanged.
        """
        return self._kernel_step(state, voltage, dt, check, voltage_input=True)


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
