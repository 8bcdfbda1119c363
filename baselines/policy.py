"""The classical baseline as a policy: spline reference + cascade P controller (SPEC 7).

:class:`CascadePolicy` computes the thesis' cascade command from the observation alone, so it has
exactly the information an agent has, and speaks Stable-Baselines3's policy interface
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``. One
evaluation function therefore scores the baseline and trained agents alike.

The outer loop is the library's law (:func:`robotino_gym.control.cascade_twist_body`): body-frame
pose error times ``k_p`` plus the reference velocity as feed-forward, heading error wrapped,
translational speed and yaw rate limited. The observation already carries both inputs in the
body frame of the estimated pose (indices 0-5, see the env docstring), and the rotation is
linear, so no world-frame pose is needed.

How the command becomes an action depends on the env's ``action`` mode:

========================  ===============================================================
``"twist"``               the limited twist divided by the robot limits
``"wheel_speed"``         ``wheel_speeds(twist) / max_wheel_speed``, scaled down as a whole
                          (direction kept) if a wheel would exceed its nominal speed
``"residual"``            zeros: the env runs the cascade itself (with the config's ``k_p``);
                          PathFollowing's fourth component (clock rate) is 0 as well
``"voltage"``             the policy closes the inner wheel-speed loop itself at the control
                          rate: set-point wheel speeds from the cascade twist, measured wheel
                          speeds from the observed measured twist (kinematics, 2.11), a
                          :class:`~robotino_gym.model.DiscretePID` (its memory is the SB3
                          ``state``) or the firmware P + feed-forward law
========================  ===============================================================

For ``PathFollowing-v1`` the policy follows the planned profile, exactly as for tracking: the
reference in its observation is the time-indexed plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robotino_gym.control import (
    IDENTIFIED_K,
    IDENTIFIED_T,
    THESIS_K_P,
    CascadeGains,
    cascade_twist_body,
    closed_loop_damping,
    closed_loop_poles,
    design_gain,
)
from robotino_gym.envs.config import ACTIONS
from robotino_gym.envs.core import Scales, observation_layout
from robotino_gym.model import DiscretePID, FirmwareController, PIDState, RobotinoParams
from robotino_gym.model.kinematics import wheel_speeds

__all__ = [
    "INNER_LOOPS",
    "BaselineGains",
    "CascadePolicy",
    "closed_loop_damping",
    "closed_loop_poles",
    "design_gain",
    "observation_parts",
]

#: Inner-loop laws of the voltage mode.
INNER_LOOPS = ("pid", "firmware")
#: Memory of the voltage-mode PID per robot: integral, derivative, previous error, per wheel.
PID_STATE_SIZE = 9


@dataclass(frozen=True)
class BaselineGains:
    """Gains of the baseline policy.

    Attributes
    ----------
    k_p:
        Position-loop gain [1/s] (x, y); the thesis tuned 8 on the robot at dt = 0.02 s,
        ``design_gain(1.0)`` = 5.56 is the aperiodic design (4.17, corrected).
    k_p_heading:
        Heading-loop gain [1/s]; ``None`` uses ``k_p`` (the thesis uses one gain).
    inner:
        Voltage mode only: ``"pid"`` (bilinear PI with filtered derivative and anti-windup, one
        per wheel) or ``"firmware"`` (the EA05 structure: P + set-point feed-forward per mode).
    inner_time_constant:
        Voltage mode: time constant the inner loop is designed for [s] (4.7: 0.05 s).
    inner_gain:
        Voltage mode, firmware law: static gain of the inner loop (4.7: 0.9). The PI has
        integral action and reaches 1.
    """

    k_p: float = THESIS_K_P
    k_p_heading: float | None = None
    inner: str = "pid"
    inner_time_constant: float = IDENTIFIED_T
    inner_gain: float = IDENTIFIED_K

    def __post_init__(self) -> None:
        if self.inner not in INNER_LOOPS:
            raise ValueError(f"inner must be one of {list(INNER_LOOPS)}, got {self.inner!r}")
        for name in ("k_p", "inner_time_constant", "inner_gain"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.k_p_heading is not None and not (
            math.isfinite(self.k_p_heading) and self.k_p_heading > 0
        ):
            raise ValueError(
                f"k_p_heading must be None or a finite number > 0, got {self.k_p_heading!r}"
            )

    @classmethod
    def from_damping(
        cls,
        damping: float,
        time_constant: float = IDENTIFIED_T,
        gain: float = IDENTIFIED_K,
        **kwargs: Any,
    ) -> BaselineGains:
        """Gains whose position loop has damping ``D`` on ``k / (s (1 + T s))`` (4.17)."""
        return cls(k_p=float(design_gain(damping, time_constant, gain)), **kwargs)

    @property
    def damping(self) -> float:
        """Damping ``D = 1 / (2 sqrt(k_p k T))`` of the position loop on the identified plant."""
        return float(closed_loop_damping(self.k_p))

    @property
    def poles(self) -> NDArray[np.complex128]:
        """Closed-loop poles of the position loop on the identified plant [1/s] ((4.18) corr.)."""
        return closed_loop_poles(self.k_p)

    def cascade(self, scales: Scales) -> CascadeGains:
        """The library's outer-loop gains, with the robot limits of ``scales``."""
        return CascadeGains(
            k_p=self.k_p,
            k_p_heading=self.k_p_heading,
            max_speed=scales.speed,
            max_yaw_rate=scales.yaw_rate,
        )


def observation_parts(
    obs: ArrayLike, scales: Scales
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The cascade's inputs in physical units from a (batch of) observation(s) ``(..., n)``.

    Returns ``(pose_error_body, feedforward_body, measured_twist)``, each ``(..., 3)``: the
    reference minus the estimated pose in the body frame [m, m, rad] (indices 0-2), the
    reference velocity in the body frame [m/s, m/s, rad/s] (3-5) and the measured body twist
    (6-8). Observations are float32 and clipped to +-10 by the env; the clip only bites for
    position errors beyond 10 ``max_deviation``, where the episode has already ended.
    """
    o = np.asarray(obs, dtype=float)
    at = observation_layout(0, 0)  # the fields read here come before the preview points
    n = at["measured_twist"].stop
    if o.ndim == 0 or o.shape[-1] < n:
        raise ValueError(f"obs must have shape (..., n) with n >= {n}, got shape {o.shape}")
    twist = scales.twist
    pose = slice(at["position_error"].start, at["heading_error"].stop)
    error = o[..., pose] * np.array([scales.position, scales.position, np.pi])
    return error, o[..., at["feedforward"]] * twist, o[..., at["measured_twist"]] * twist


class CascadePolicy:
    """The thesis' cascade controller behind SB3's ``predict`` interface.

    Build it with :meth:`for_env` (reads the env's config, scales, parameters and action mode),
    or from explicit arguments.

    Parameters
    ----------
    action:
        The env's action mode: ``"twist"``, ``"wheel_speed"``, ``"voltage"`` or ``"residual"``.
    scales:
        The env's observation/action scales (``env.unwrapped.scales``); default: the nominal
        robot limits and the default ``max_deviation`` of 0.25 m.
    params:
        Nominal robot parameters (kinematics, wheel speed limit, inner-loop design).
    dt:
        Control period [s] (the voltage-mode inner loop runs at ``1 / dt``).
    gains:
        :class:`BaselineGains`.
    action_dim:
        Length of the action; 4 only for PathFollowing's residual mode. Default 3.
    observation_dim:
        If given, observations of another length raise ``ValueError``.
    """

    def __init__(
        self,
        action: str = "twist",
        *,
        scales: Scales | None = None,
        params: RobotinoParams | None = None,
        dt: float = 0.02,
        gains: BaselineGains | None = None,
        action_dim: int = 3,
        observation_dim: int | None = None,
    ) -> None:
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {list(ACTIONS)}, got {action!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0 (seconds), got {dt!r}")
        allowed_dims = (3, 4) if action == "residual" else (3,)
        if action_dim not in allowed_dims:
            raise ValueError(
                f"action_dim must be one of {list(allowed_dims)} for action={action!r}, "
                f"got {action_dim!r}"
            )
        self.action = action
        self.params = RobotinoParams() if params is None else params
        self.scales = scales or Scales(
            position=0.25, speed=self.params.max_speed, yaw_rate=self.params.max_yaw_rate
        )
        self.dt = float(dt)
        self.gains = BaselineGains() if gains is None else gains
        self.action_dim = int(action_dim)
        self.observation_dim = observation_dim
        self._cascade = self.gains.cascade(self.scales)
        self._pid = DiscretePID.for_wheel_loop(
            self.params, rate=1.0 / self.dt, time_constant=self.gains.inner_time_constant
        )
        self._firmware = FirmwareController.calibrated(
            self.params,
            rate=1.0 / self.dt,
            time_constant=self.gains.inner_time_constant,
            gain=self.gains.inner_gain,
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def for_env(cls, env: Any, gains: BaselineGains | None = None) -> CascadePolicy:
        """The policy for ``env``: a Gymnasium env (possibly wrapped), a Robotino vector env or
        an SB3 ``VecEnv`` of them.

        Reads ``config`` (action mode, ``dt``, ``k_p``), ``scales``, ``params``, the action and
        the observation length. ``gains`` default to ``BaselineGains(k_p=config.k_p)``. In
        residual mode the env applies its own ``config.k_p`` and ``gains`` are unused.
        """
        base = robotino_base(env)
        cfg = base.config
        core: Any = getattr(base, "core", None)
        scales = base.scales if hasattr(base, "scales") else core.scales
        params = base.params if hasattr(base, "params") else core.params
        act = getattr(base, "single_action_space", base.action_space)
        obs = getattr(base, "single_observation_space", base.observation_space)
        return cls(
            cfg.action,
            scales=scales,
            params=params,
            dt=cfg.dt,
            gains=BaselineGains(k_p=cfg.k_p) if gains is None else gains,
            action_dim=int(act.shape[-1]),
            observation_dim=int(obs.shape[-1]),
        )

    def __repr__(self) -> str:
        return (
            f"CascadePolicy(action={self.action!r}, dt={self.dt}, gains={self.gains}, "
            f"action_dim={self.action_dim})"
        )

    # ------------------------------------------------------------------ the law
    @property
    def state_size(self) -> int:
        """Length of the per-robot SB3 ``state`` (0: stateless, ``state`` passes through)."""
        return PID_STATE_SIZE if self.action == "voltage" and self.gains.inner == "pid" else 0

    def twist_command(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Limited body-twist set-point ``(..., 3)`` [m/s, m/s, rad/s] of the outer loop."""
        error, feedforward, _ = observation_parts(obs, self.scales)
        return cascade_twist_body(error, feedforward, self._cascade)

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: ArrayLike | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Action for one observation ``(n,)`` or a batch ``(n_envs, n)``, SB3 style.

        ``state``: voltage mode with the PID, the inner loop's memory ``(..., 9)`` as returned
        by the previous call (``None`` = zeros); rows where ``episode_start`` is true are reset.
        Otherwise ``state`` is returned unchanged. ``deterministic`` is accepted for SB3
        compatibility; the law is deterministic.
        """
        obs = np.asarray(observation, dtype=float)
        if obs.ndim not in (1, 2):
            raise ValueError(
                f"observation must have shape (n,) or (n_envs, n), got shape {obs.shape}"
            )
        if self.observation_dim is not None and obs.shape[-1] != self.observation_dim:
            raise ValueError(
                f"observation must have {self.observation_dim} components (the env's), "
                f"got shape {obs.shape}"
            )
        batch = obs.shape[:-1]
        if self.action == "residual":
            return np.zeros((*batch, self.action_dim), dtype=np.float32), state
        twist = self.twist_command(obs)
        if self.action == "twist":
            action = twist / self.scales.twist
        elif self.action == "wheel_speed":
            action = _desaturate(wheel_speeds(twist, self.params) / self.params.max_wheel_speed)
        else:
            action, state = self._voltage_action(obs, twist, state, episode_start, batch)
        return np.clip(action, -1.0, 1.0).astype(np.float32), state

    def _voltage_action(
        self,
        obs: NDArray[np.float64],
        twist: NDArray[np.float64],
        state: Any,
        episode_start: ArrayLike | None,
        batch: tuple[int, ...],
    ) -> tuple[NDArray[np.float64], Any]:
        supply = float(np.asarray(self.params.supply_voltage))
        _, _, measured = observation_parts(obs, self.scales)
        if self.gains.inner == "firmware":
            q = wheel_speeds(measured, self.params)
            volts = self._firmware.voltages(twist, q, self.params)
            return volts / supply, state
        memory = self._pid_memory(state, episode_start, batch)
        error = wheel_speeds(twist, self.params) - wheel_speeds(measured, self.params)
        pid_state = PIDState(memory[..., 0:3], memory[..., 3:6], memory[..., 6:9])
        volts, new = self._pid.step(pid_state, error, output_limits=(-supply, supply))
        new_memory = np.concatenate([new.integral, new.derivative, new.error], axis=-1)
        return volts / supply, new_memory

    def _pid_memory(
        self, state: Any, episode_start: ArrayLike | None, batch: tuple[int, ...]
    ) -> NDArray[np.float64]:
        shape = (*batch, PID_STATE_SIZE)
        if state is None:
            return np.zeros(shape)
        memory = np.array(state, dtype=float)
        if memory.shape != shape:
            raise ValueError(f"state must have shape {shape} (or be None), got {memory.shape}")
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool)
            if batch:
                memory[np.broadcast_to(start.reshape(-1) if start.ndim else start, batch)] = 0.0
            elif start.any():
                memory[:] = 0.0
        return memory


def _desaturate(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Scale each row of normalised wheel speeds so that no wheel exceeds 1 (direction kept)."""
    peak = np.max(np.abs(q), axis=-1, keepdims=True)
    return q / np.maximum(peak, 1.0)


def robotino_base(env: Any) -> Any:
    """The unwrapped Robotino env of a (wrapped) env, a vector env or an SB3 ``VecEnv``."""
    if not hasattr(env, "config") and hasattr(env, "get_attr"):
        env = env.get_attr("unwrapped")[0]  # SB3 VecEnv (VecNormalize forwards to its venv)
    base = getattr(env, "unwrapped", env)
    if not hasattr(base, "config"):
        raise ValueError(f"env must be a robotino_gym environment (with a config), got {env!r}")
    return base
