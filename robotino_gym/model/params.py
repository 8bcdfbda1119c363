"""Physical parameters of the Festo Robotino (SPEC section 5) and the quantities derived from them.

Every field may be a float or a numpy array of one common ``batch_shape`` (one value per robot, for
per-robot parameter randomisation). Derived quantities are properties written with plain
arithmetic, so they broadcast the same way.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: A parameter's value: one float, or an array of them with one value per robot.
Parameter: TypeAlias = float | NDArray[np.float64]

#: Fields that :meth:`RobotinoParams.randomised` varies (``k_t`` also sets ``k_e``).
RANDOMISED_FIELDS = ("mass", "J_r", "k_t", "R", "b_m", "battery_voltage")

#: Chassis radius [m] (diameter 370 mm), rulebook, thesis 1.2.1: the robot's footprint.
CHASSIS_RADIUS = 0.185
# Identified closed-loop response of the Robotino's speed controller, k / (1 + T s) per body
# axis, thesis (4.7): the first-order plant, the calibrated firmware gains and the cascade design.
IDENTIFIED_T = 0.05  # [s], thesis (4.7)
IDENTIFIED_K = 0.9  # [-], thesis (4.7)

# Fields that may be zero (everything else must be strictly positive).
_NON_NEGATIVE = frozenset({"J_wheel", "b_m", "T_c"})


@dataclass(frozen=True)
class RobotinoParams:
    """Robotino 2/3 drive, motor and chassis parameters (SI units).

    Fields may be floats or arrays of a common ``batch_shape`` (one value per robot).
    """

    # --- geometry -------------------------------------------------------------------------
    wheel_radius: Parameter = 0.040  # r [m], rulebook (wheel 80 mm), REC API2 OmniDriveModel.h
    gear_ratio: Parameter = 16.0  # i [-], rulebook (4:1 planetary x 4:1 belt), REC
    wheel_distance: Parameter = 0.132  # l [m] centre to wheel, REC controld2.conf [DriveLayout] rb
    chassis_radius: Parameter = CHASSIS_RADIUS  # [m]
    # --- rigid body -----------------------------------------------------------------------
    mass: Parameter = 11.0  # m [kg], rulebook (plus up to max_payload)
    max_payload: Parameter = 6.0  # [kg], rulebook
    # yaw inertia: estimate, range 0.10-0.19 (an 11 kg disc of radius 0.185 m gives 0.188)
    J_r: Parameter = 0.15  # [kg m^2], estimate
    # --- drive unit: Dunker GR 42x25 (datasheet values quoted in BrOleg5/research-wheel-slippage)
    R: Parameter = 5.95  # [ohm] armature resistance
    L: Parameter = 8.9e-3  # [H] armature inductance (neglected: L/R = 1.5 ms, (2.33))
    k_t: Parameter = 0.0514  # [N m/A] torque constant
    k_e: Parameter = 0.0514  # [V s/rad] back-EMF constant (= k_t in SI)
    J_motor: Parameter = 7.1e-6  # [kg m^2] rotor inertia
    J_wheel: Parameter = 0.0  # [kg m^2] wheel inertia at the wheel shaft: not in the sources,
    #                           neglected as in SPEC 5 (J_AS = J_motor i^2)
    b_m: Parameter = 2.2e-5  # [N m s/rad] viscous friction at the motor shaft, identified (same)
    T_c: Parameter = 7.5e-3  # [N m] Coulomb friction at the motor shaft, 7-8 mN m identified (same)
    nominal_motor_rpm: Parameter = 3600.0  # [rpm] nominal motor speed, rulebook
    nominal_torque: Parameter = 0.038  # [N m] nominal motor torque (3.8 N cm), rulebook
    # --- electrics and sensors ------------------------------------------------------------
    supply_voltage: Parameter = 24.0  # [V] nominal supply = PWM full scale, REC controld2.conf
    battery_voltage: Parameter = 24.0  # [V] actual battery voltage at the motor drivers
    min_voltage: Parameter = 22.5  # [V] REC controld2.conf stops the motors below this
    encoder_resolution: int = 2000  # [increments / motor revolution], REC controld2.conf (mer)
    # --- contact --------------------------------------------------------------------------
    # Coulomb friction coefficient of the omni wheels' rubber rollers on the field floor. No
    # measurement is published; rubber on a dry, smooth floor lies between 0.5 and 0.8, and the
    # thesis notes the wheels spin at high accelerations (chapter 3.3), so we take the low middle.
    mu: Parameter = 0.6  # [-], estimate
    g: Parameter = 9.81  # [m/s^2]

    def __post_init__(self) -> None:
        shapes = []
        for field in dataclasses.fields(self):
            value = np.asarray(getattr(self, field.name), dtype=float)
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{field.name} must be finite, got {getattr(self, field.name)!r}")
            if field.name in _NON_NEGATIVE:
                if np.any(value < 0):
                    raise ValueError(
                        f"{field.name} must be >= 0, got {getattr(self, field.name)!r}"
                    )
            elif np.any(value <= 0):
                raise ValueError(f"{field.name} must be > 0, got {getattr(self, field.name)!r}")
            shapes.append(value.shape)
        enc = self.encoder_resolution
        if not isinstance(enc, (int, np.integer)) or isinstance(enc, bool):
            raise ValueError(f"encoder_resolution must be a positive int, got {enc!r}")
        try:
            np.broadcast_shapes(*shapes)
        except ValueError:
            raise ValueError(
                f"parameter arrays must share one batch shape, got shapes {sorted(set(shapes))}"
            ) from None

    # --- batch helpers --------------------------------------------------------------------
    @functools.cached_property  # the instance is immutable: computed once, read every step
    def batch_shape(self) -> tuple[int, ...]:
        """Common shape of the array-valued fields (``()`` for one robot)."""
        return np.broadcast_shapes(
            *(np.shape(getattr(self, f.name)) for f in dataclasses.fields(self))
        )

    def select(self, index) -> RobotinoParams:
        """Parameters of the robots at ``index`` of the batch (scalar fields are kept)."""
        shape = self.batch_shape
        changes = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if np.ndim(value) > 0:
                changes[field.name] = np.broadcast_to(value, shape)[index]
        return dataclasses.replace(self, **changes)

    def where(self, mask: ArrayLike, other: RobotinoParams) -> RobotinoParams:
        """Per-robot choice: ``other``'s values where ``mask`` is true, else this one's."""
        mask = np.asarray(mask, dtype=bool)
        changes = {}
        for field in dataclasses.fields(self):
            if field.name == "encoder_resolution":
                continue
            mine, theirs = getattr(self, field.name), getattr(other, field.name)
            if np.ndim(mine) == 0 and np.ndim(theirs) == 0 and mine == theirs:
                continue
            changes[field.name] = np.where(mask, theirs, mine)
        return dataclasses.replace(self, **changes)

    def randomised(
        self,
        rng: np.random.Generator,
        scale: float | Mapping[str, float] = 0.1,
        size: int | tuple[int, ...] | None = None,
    ) -> RobotinoParams:
        """A copy with ``mass, J_r, k_t (= k_e), R, b_m, battery_voltage`` drawn at random.

        Each value becomes ``nominal * (1 + s * U(-1, 1))`` with relative spread ``s``.

        Parameters
        ----------
        rng : numpy.random.Generator
        scale : float or mapping
            One relative spread for all randomised fields, or ``{field: spread}`` (fields not
            named keep their value). Spreads lie in [0, 1).
        size : int or tuple, optional
            Batch shape of the drawn arrays; ``None`` draws one robot (floats).
        """
        if isinstance(scale, Mapping):
            unknown = set(scale) - set(RANDOMISED_FIELDS)
            if unknown:
                raise ValueError(
                    f"scale names unknown fields {sorted(unknown)}; allowed: {RANDOMISED_FIELDS}"
                )
            spreads = dict(scale)
        else:
            spreads = dict.fromkeys(RANDOMISED_FIELDS, scale)
        changes = {}
        for name, spread in spreads.items():
            if not 0.0 <= spread < 1.0:
                raise ValueError(f"scale[{name!r}] must be in [0, 1), got {spread!r}")
            factor = 1.0 + spread * rng.uniform(-1.0, 1.0, size=size)
            changes[name] = getattr(self, name) * factor
        if "k_t" in changes:
            changes["k_e"] = changes["k_t"]  # one motor constant in SI units
        changes = {k: float(v) if np.ndim(v) == 0 else v for k, v in changes.items()}
        return dataclasses.replace(self, **changes)

    # --- derived quantities (SPEC 3) ------------------------------------------------------
    @property
    def J_AS(self):
        """Drive inertia referred to the wheel shaft [kg m^2], (2.29)."""
        return self.J_motor * self.gear_ratio**2 + self.J_wheel

    @property
    def wheel_mass(self):
        """Drive inertia as an equivalent mass at the wheel rim, ``J_AS / r^2`` [kg]."""
        return self.J_AS / self.wheel_radius**2

    @property
    def m_t(self):
        """Effective translational mass ``m + 1.5 J_AS / r^2`` [kg]."""
        return self.mass + 1.5 * self.wheel_mass

    @property
    def J_t(self):
        """Effective yaw inertia ``J_r + 3 l^2 J_AS / r^2`` [kg m^2]."""
        return self.J_r + 3.0 * self.wheel_distance**2 * self.wheel_mass

    @property
    def beta(self):
        """Wheel damping ``i^2 (k_t k_e / R + b_m) / r^2`` [N s/m per wheel]."""
        return self.gear_ratio**2 * (self.k_t * self.k_e / self.R + self.b_m) / self.wheel_radius**2

    @property
    def gamma(self):
        """Wheel force per volt ``i k_t / (R r)`` [N/V per wheel]."""
        return self.gear_ratio * self.k_t / (self.R * self.wheel_radius)

    @property
    def coulomb_force(self):
        """Coulomb friction of one drive as a force at the wheel rim, ``i T_c / r`` [N]."""
        return self.gear_ratio * self.T_c / self.wheel_radius

    @property
    def tau_translation(self):
        """Open-loop time constant of translation ``m_t / (1.5 beta)`` [s]."""
        return self.m_t / (1.5 * self.beta)

    @property
    def tau_rotation(self):
        """Open-loop time constant of rotation ``J_t / (3 l^2 beta)`` [s]."""
        return self.J_t / (3.0 * self.wheel_distance**2 * self.beta)

    @property
    def volts_per_speed(self):
        """Steady-state wheel voltage per wheel surface speed ``beta / gamma`` [V/(m/s)]."""
        return self.beta / self.gamma

    @property
    def max_wheel_speed(self):
        """Wheel surface speed at the nominal motor speed [m/s], (2.7)."""
        return self.nominal_motor_rpm * (2.0 * math.pi / 60.0) * self.wheel_radius / self.gear_ratio

    @property
    def max_speed(self):
        """Translation speed reachable in every direction at nominal motor speed [m/s].

        In the worst direction (e.g. sideways) one wheel carries the whole speed, so this is
        ``max_wheel_speed``; straight forward the robot reaches ``2 / sqrt(3)`` times more.
        """
        return self.max_wheel_speed

    @property
    def max_yaw_rate(self):
        """Yaw rate at nominal motor speed, ``max_wheel_speed / l`` [rad/s]."""
        return self.max_wheel_speed / self.wheel_distance

    @property
    def traction_limit(self):
        """Largest traction force of one wheel, ``mu m g / 3`` [N] (equal load on three wheels)."""
        return self.mu * self.mass * self.g / 3.0
