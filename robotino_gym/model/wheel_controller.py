"""Inner wheel-speed loop of the Robotino motor board, vectorised over robots and wheels.

Two controllers, both pure and standalone (usable by a plant or by a voltage-mode policy):

* :class:`DiscretePID`: PID by the bilinear transform (5.1)-(5.4) with a first-order filtered
  derivative (SPEC erratum to (5.5)) and anti-windup by clamping (conditional integration).
* :class:`FirmwareController`: the structure of the EA05 firmware (SPEC 4), a proportional term
  plus a feed-forward of the set-point, with gains per *mode* (forward, sideways, rotation)
  instead of per wheel, so every body axis can answer with the identified ``T = 0.05 s``.

Voltages here are the PWM duty cycle expressed in volts of the nominal supply
(``params.supply_voltage``); a plant scales them by the actual battery voltage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robotino_gym.model import kinematics
from robotino_gym.model.params import IDENTIFIED_K, IDENTIFIED_T, RobotinoParams

#: Firmware EA05 loop rate [Hz], SPEC 4.
FIRMWARE_RATE = 900.0


class PIDState(NamedTuple):
    """Memory of :class:`DiscretePID`: arrays of the error's shape."""

    integral: NDArray[np.float64]  # integral term (already times k_i)
    derivative: NDArray[np.float64]  # filtered derivative term (already times k_d)
    error: NDArray[np.float64]  # previous error

    @classmethod
    def zeros(cls, shape: tuple[int, ...] | int = ()) -> PIDState:
        return cls(np.zeros(shape), np.zeros(shape), np.zeros(shape))


@dataclass(frozen=True)
class DiscretePID:
    """Discrete PID ``k_p + k_i / s + k_d s / (1 + t_f s)`` by the bilinear transform.

    Gains broadcast against the error (e.g. shape ``(3,)`` per wheel or ``(n, 3)`` per robot).

    Parameters
    ----------
    kp, ki, kd : array_like
        Proportional [out/err], integral [out/(err s)] and derivative [out s/err] gains, >= 0.
    dt : float
        Sample time [s], > 0.
    derivative_filter : float, optional
        Time constant ``t_f`` of the derivative low-pass [s]; default four samples. The pure
        Tustin differentiator of the thesis (5.5) has a pole at z = -1 and rings.
    """

    kp: ArrayLike = 0.0
    ki: ArrayLike = 0.0
    kd: ArrayLike = 0.0
    dt: float = 1.0 / FIRMWARE_RATE
    derivative_filter: float | None = None

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            value = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(self, name)!r}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a finite float > 0, got {self.dt!r}")
        tf = self.derivative_filter
        if tf is not None and not (np.isfinite(tf) and tf > 0):
            raise ValueError(f"derivative_filter must be > 0 (seconds), got {tf!r}")

    @property
    def tf(self) -> float:
        """Derivative filter time constant [s]."""
        return 4.0 * self.dt if self.derivative_filter is None else self.derivative_filter

    @property
    def coefficients(self) -> tuple[NDArray, NDArray, NDArray]:
        """``(c_i, a_d, b_d)``: ``I += c_i (e + e_prev)``, ``D = a_d D + b_d (e - e_prev)``."""
        dt, tf = self.dt, self.tf
        c_i = np.asarray(self.ki, dtype=float) * dt / 2.0  # (5.4)
        a_d = np.asarray((2.0 * tf - dt) / (2.0 * tf + dt))  # filtered (5.5), pole inside |z| < 1
        b_d = 2.0 * np.asarray(self.kd, dtype=float) / (2.0 * tf + dt)
        return c_i, a_d, b_d

    def step(
        self,
        state: PIDState,
        error: ArrayLike,
        output_limits: tuple[ArrayLike, ArrayLike] = (-np.inf, np.inf),
        feedforward: ArrayLike = 0.0,
    ) -> tuple[NDArray[np.float64], PIDState]:
        """One controller sample: ``(output, new_state)``.

        The output is ``feedforward + P + I + D`` clipped to ``output_limits``. Anti-windup by
        clamping: the integral keeps its value while the output is saturated and integrating
        would push it further into saturation. On the first sample after
        :meth:`PIDState.zeros` the derivative sees the step from a zero error.
        """
        e = np.asarray(error, dtype=float)
        lo, hi = (np.asarray(limit, dtype=float) for limit in output_limits)
        c_i, a_d, b_d = self.coefficients
        derivative = a_d * state.derivative + b_d * (e - state.error)
        candidate = state.integral + c_i * (e + state.error)
        kp = np.asarray(self.kp, dtype=float)
        rest = np.asarray(feedforward, dtype=float) + kp * e + derivative
        unsat = rest + candidate
        increment = candidate - state.integral
        freeze = ((unsat > hi) & (increment > 0)) | ((unsat < lo) & (increment < 0))
        integral = np.where(freeze, state.integral, candidate)
        output = np.clip(rest + integral, lo, hi)
        return output, PIDState(integral, derivative, e)

    @classmethod
    def for_wheel_loop(
        cls,
        params: RobotinoParams | None = None,
        rate: float = FIRMWARE_RATE,
        time_constant: float = 0.05,
    ) -> DiscretePID:
        """A wheel-speed PI [V/(m/s)] whose zero cancels the translational motor pole.

        With ``k_i / k_p = 1 / tau_translation`` the closed translation loop is first order with
        ``time_constant`` and unit gain (integral action: no steady-state error, unlike the
        identified ``k = 0.9``); rotation then answers with
        ``time_constant * tau_rotation / tau_translation``.
        """
        p = RobotinoParams() if params is None else params
        if not time_constant > 0:
            raise ValueError(f"time_constant must be > 0, got {time_constant!r}")
        kp = p.volts_per_speed * p.tau_translation / time_constant
        return cls(kp=kp, ki=kp / p.tau_translation, kd=0.0, dt=1.0 / rate)


@dataclass(frozen=True)
class FirmwareController:
    """Proportional wheel-speed control with set-point feed-forward, gains per mode.

    With the mode errors ``e = T^-1 (q_ref - q)`` (forward, sideways, rotation), the wheel
    voltages are ``U = T (kp * e + feedforward * T^-1 q_ref)``. Gains are in volts per wheel
    surface speed [V/(m/s)]; with equal gains on the three modes this is exactly the per-wheel
    EA05 law ``U_j = kp (q_ref_j - q_j) + ff q_ref_j``. Gains broadcast against ``(..., 3)``.
    """

    kp: ArrayLike
    feedforward: ArrayLike

    def __post_init__(self) -> None:
        for name in ("kp", "feedforward"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim == 0 or value.shape[-1] != 3:
                raise ValueError(f"{name} must have shape (..., 3) (u, v, w), got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")

    def mode_voltages(self, twist_ref: ArrayLike, twist: ArrayLike) -> NDArray[np.float64]:
        """Mode voltages ``v`` with wheel voltages ``U = T v``; from body twists (no slip)."""
        ref = np.asarray(twist_ref, dtype=float)
        kp, ff = np.asarray(self.kp, dtype=float), np.asarray(self.feedforward, dtype=float)
        return kp * (ref - np.asarray(twist, dtype=float)) + ff * ref

    def voltages(
        self,
        twist_ref: ArrayLike,
        wheel_speeds: ArrayLike,
        params: RobotinoParams | None = None,
    ) -> NDArray[np.float64]:
        """Wheel voltages ``(..., 3)`` [V] (unclipped) from the measured wheel speeds [m/s]."""
        twist = kinematics.body_twist(wheel_speeds, params)
        return kinematics.wheel_speeds(self.mode_voltages(twist_ref, twist), params)

    # --- design and analysis --------------------------------------------------------------
    @staticmethod
    def _mode_poles(params: RobotinoParams, rate: float) -> tuple[NDArray, NDArray]:
        """Per mode: open-loop discrete pole ``E = exp(-h / tau)`` and static gain [m/s per V]."""
        h = 1.0 / rate
        tau = np.stack(
            np.broadcast_arrays(
                params.tau_translation, params.tau_translation, params.tau_rotation
            ),
            axis=-1,
        )
        return np.exp(-h / tau), np.asarray(params.gamma / params.beta)[..., None]

    @classmethod
    def calibrated(
        cls,
        params: RobotinoParams | None = None,
        rate: float = FIRMWARE_RATE,
        time_constant: ArrayLike = IDENTIFIED_T,
        gain: ArrayLike = IDENTIFIED_K,
        per_mode: bool = True,
    ) -> FirmwareController:
        """Gains that give every mode the first-order response ``gain / (1 + time_constant s)``.

        Exact for the sampled loop: the motor model of SPEC 3 with voltages held over each
        period ``1 / rate`` has per mode ``x+ = E x + (1 - E) g v`` (``E = exp(-h / tau)``,
        ``g = gamma / beta``). Placing the closed-loop pole at ``P = exp(-h / T)`` gives
        ``kp = (E - P) / ((1 - E) g)`` and the DC gain fixes
        ``kp + ff = k (1 - P) / ((1 - E) g)``; in the continuous limit ``g kp = tau / T - 1``
        (1.27 for translation, SPEC 4). With ``per_mode=False`` all modes get the
        translational gains (the real per-wheel firmware) and rotation answers faster.
        """
        p = RobotinoParams() if params is None else params
        if not rate > 0:
            raise ValueError(f"rate must be > 0 (Hz), got {rate!r}")
        t_target = np.asarray(time_constant, dtype=float)
        k_target = np.asarray(gain, dtype=float)
        if np.any(t_target <= 0) or np.any(k_target <= 0):
            raise ValueError(f"time_constant and gain must be > 0, got {time_constant!r}, {gain!r}")
        e_open, g = cls._mode_poles(p, rate)
        pole = np.exp(-1.0 / (rate * t_target))
        kp = (e_open - pole) / ((1.0 - e_open) * g)
        total = k_target * (1.0 - pole) / ((1.0 - e_open) * g)
        kp, total = np.broadcast_arrays(kp, total)
        if not per_mode:
            kp = np.broadcast_to(kp[..., :1], kp.shape)
            total = np.broadcast_to(total[..., :1], total.shape)
        return cls(kp=np.array(kp), feedforward=np.array(total - kp))

    @classmethod
    def ea05_defaults(cls, params: RobotinoParams | None = None) -> FirmwareController:
        """The EA05 firmware's default gains (kp 234; integral ignored) in physical units.

        Firmware: ``pwm = kp e / 16 + setpoint`` at 900 Hz, ``e`` and ``setpoint`` in encoder
        increments per period (2000 per motor revolution), ``pwm = +-255`` for the full supply.
        These defaults answer much faster (T about 11 ms) than the loop the thesis identified.
        """
        p = RobotinoParams() if params is None else params
        increments = p.gear_ratio / p.wheel_radius * p.encoder_resolution / (2 * math.pi)
        per_speed = increments / FIRMWARE_RATE  # [increments per period per m/s]
        volts_per_pwm = p.supply_voltage / 255.0
        kp = 234.0 / 16.0 * per_speed * volts_per_pwm
        ff = per_speed * volts_per_pwm
        return cls(
            kp=np.stack(np.broadcast_arrays(kp, kp, kp), axis=-1),
            feedforward=np.stack(np.broadcast_arrays(ff, ff, ff), axis=-1),
        )

    def predicted_response(
        self, params: RobotinoParams | None = None, rate: float = FIRMWARE_RATE
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Closed-loop ``(k, T)`` per mode of the linear sampled loop (no voltage limit)."""
        p = RobotinoParams() if params is None else params
        e_open, g = self._mode_poles(p, rate)
        kp, ff = np.asarray(self.kp, dtype=float), np.asarray(self.feedforward, dtype=float)
        pole = e_open - (1.0 - e_open) * g * kp
        if np.any(pole <= 0) or np.any(pole >= 1):
            raise ValueError(
                f"kp gives closed-loop poles {pole} outside (0, 1): no first-order response"
            )
        k = (1.0 - e_open) * g * (kp + ff) / (1.0 - pole)
        return k, -1.0 / (rate * np.log(pole))
