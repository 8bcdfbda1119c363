"""Gymnasium environments: Robotino trajectory tracking and path following on the LLSF field."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from robotino_gym.control.cascade import CascadeGains, cascade_twist, limit_twist
from robotino_gym.envs import core
from robotino_gym.envs.config import (
    DEFAULT_REWARD_WEIGHTS,
    PATH_FOLLOWING_REWARD_WEIGHTS,
    Disturbances,
    EnvConfig,
)
from robotino_gym.envs.tasks import Episode, TaskSource
from robotino_gym.metrics import MetricsAccumulator
from robotino_gym.model import RobotinoParams, body_twist, wrap_angle
from robotino_gym.model.kinematics import integrate_pose
from robotino_gym.model.odometry import (
    LaserLocalisation,
    encoder_counts,
    odometry_displacement,
)
from robotino_gym.model.plants import POSE, TWIST, WHEEL_ANGLES, make_plant, randomise_plant

_RESET_OPTIONS = ("track",)


class RobotinoEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Common machinery of :class:`SplineTrackingEnv` and :class:`PathFollowingEnv`.

    Subclasses choose how the reference clock advances, what the tracking error is measured
    against, what counts as having arrived, and the default reward weights.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 25,
    }
    _default_weights: ClassVar[dict[str, float]] = DEFAULT_REWARD_WEIGHTS
    _time_warp_action: ClassVar[bool] = False

    def __init__(self, config: EnvConfig | None = None, **kwargs: Any) -> None:
        if config is not None and kwargs:
            config = dataclasses.replace(config, **kwargs)
        elif config is None:
            config = EnvConfig.from_kwargs(**kwargs)
        self.config = config
        self.render_mode = config.render_mode
        self.params = RobotinoParams()
        self.disturbances: Disturbances = config.resolved_disturbances
        self.weights = {**self._default_weights, **dict(config.reward_weights or {})}
        self.tasks = TaskSource(
            config.tasks,
            v_max=config.v_max,
            a_max=config.a_max,
            profile=config.profile,
            reparam=config.reparam,
            randomize_facings=config.randomize_facings,
            clearance=config.clearance,
        )
        self.gains = CascadeGains(
            k_p=config.k_p, max_speed=self.params.max_speed, max_yaw_rate=self.params.max_yaw_rate
        )
        self.scales = core.Scales(
            position=config.max_deviation,
            speed=self.params.max_speed,
            yaw_rate=self.params.max_yaw_rate,
        )
        self._nominal_plant = self._make_plant(self.params)
        self.action_dim = 4 if (self._time_warp_action and config.action == "residual") else 3
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        n_obs = core.observation_size(config.preview_points, self.action_dim)
        self.observation_space = spaces.Box(-core.OBS_BOUND, core.OBS_BOUND, (n_obs,), np.float32)
        self._episode: Episode | None = None
        self._done = True
        self._renderer: Any = None

    # ------------------------------------------------------------------ set-up helpers
    def _make_plant(self, params: RobotinoParams) -> Any:
        options: dict[str, Any] = {}
        if self.config.plant == "motor":
            options["inner_rate"] = self.config.inner_rate
            options["slip"] = self.disturbances.wheel_slip
        return make_plant(self.config.plant, params, **options)

    def _episode_plant(self) -> Any:
        d = self.disturbances
        if d.param_spread == 0 and d.battery_voltage is None:
            return self._nominal_plant
        return randomise_plant(
            self._nominal_plant, self.np_random, d.param_spread, d.battery_voltage
        )

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - set(_RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; allowed: {list(_RESET_OPTIONS)}")
        rng = self.np_random
        cfg = self.config
        self._episode = ep = self.tasks.sample(rng, track=options.get("track"))
        self._plant = self._episode_plant()
        start = ep.reference.pose(0.0)
        if cfg.start_noise > 0:
            start = start + rng.normal(0.0, cfg.start_noise, 3)
        self._state = self._plant.initial_state(start)
        self._t = 0.0
        self._tau = 0.0
        self._steps = 0
        self._time_limit = cfg.time_limit_factor * ep.duration + cfg.settle_time
        self._prev_action = np.zeros(self.action_dim)
        self._pending = np.zeros((self.disturbances.latency_steps, 3))
        self._s_true = 0.0
        self._s_est = 0.0
        self._progress = 0.0
        self._metrics = MetricsAccumulator()
        self._arrival_time: float | None = None
        self._done = False
        # sensors: odometry from encoder increments, optional absolute fixes
        d = self.disturbances
        self._est_pose = start.copy() if d.uses_odometry else None
        self._odo_scale = (
            1.0 + rng.uniform(-d.odometry_scale_error, d.odometry_scale_error, 3)
            if d.odometry_scale_error > 0
            else np.ones(3)
        )
        self._wheel_prev = self._state[WHEEL_ANGLES].copy()
        self._localisation = (
            LaserLocalisation(
                rate=d.localisation_noise[0],
                noise_std=(
                    d.localisation_noise[1],
                    d.localisation_noise[1],
                    d.localisation_noise[2],
                ),
            )
            if d.localisation_noise is not None
            else None
        )
        self._measured_twist = self._state[TWIST].copy()
        self._trail = [self._state[POSE][:2].copy()]
        self._update_path_progress()
        self._update_reference()
        obs = self._observation()
        info = self._info(reward_terms=None)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._done:
            raise gym.error.ResetNeeded("the episode has ended; call reset() before step()")
        a = core.check_action(action, (self.action_dim,))
        cfg = self.config
        dt = cfg.dt
        plant_input, rate = self._plant_input(a)
        if self._pending.shape[0]:
            applied = self._pending[0].copy()
            self._pending = np.vstack([self._pending[1:], plant_input])
        else:
            applied = plant_input
        if cfg.action == "voltage":
            self._state = self._plant.step_voltage(self._state, applied, dt)
        else:
            self._state = self._plant.step(self._state, applied, dt)
        self._t += dt
        self._tau = min(self._tau + rate * dt, self._episode.duration)
        self._steps += 1
        self._update_sensors()
        progress_before = self._progress
        self._update_path_progress()
        self._update_reference()

        pose = self._state[POSE]
        ref_pose = self._ref_pose
        tracking_error = float(np.hypot(*(ref_pose[:2] - pose[:2])))
        heading_error = float(wrap_angle(ref_pose[2] - pose[2]))
        self._metrics.update(self._path_deviation, tracking_error, heading_error)
        collision = bool(
            self._episode.field.collides(pose[None, :2], self.params.chassis_radius)[0]
        )
        deviated = self._path_deviation > cfg.max_deviation
        arrived = self._arrived()
        terminated = collision or deviated or arrived
        truncated = (not terminated) and self._t >= self._time_limit - 1e-9
        if arrived:
            self._arrival_time = self._t

        terms = core.reward_terms(
            self._error_for_reward(tracking_error),
            heading_error,
            a,
            self._prev_action,
            self._progress - progress_before,
            dt / self._episode.duration,
            arrived,
            collision or deviated,
        )
        reward = float(core.total_reward(terms, self.weights))
        self._prev_action = a
        self._trail.append(pose[:2].copy())
        self._done = terminated or truncated
        obs = self._observation()
        info = self._info(reward_terms=terms, collision=collision)
        if self._done:
            info["episode_metrics"] = self.episode_metrics(arrived, collision)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to gym.make")
            return None
        if self._renderer is None:
            from robotino_gym.envs.render import FieldRenderer

            self._renderer = FieldRenderer(self.render_mode, fps=self.metadata["render_fps"])
        return self._renderer.draw(self._render_frame())

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    # ------------------------------------------------------------------ episode pieces
    def _plant_input(self, a: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
        """Map a validated action to the plant's input, and the reference clock rate."""
        cfg = self.config
        s = self.scales
        if cfg.action == "twist":
            return a * s.twist, 1.0
        if cfg.action == "wheel_speed":
            return body_twist(a * self.params.max_wheel_speed, self.params), 1.0
        if cfg.action == "voltage":
            return a * self.params.supply_voltage, 1.0
        rate = 1.0 + cfg.time_warp * a[3] if self.action_dim == 4 else 1.0
        base = cascade_twist(
            self._measured_pose, self._ref_pose, rate * self._ref_velocity, self.gains
        )
        cmd = base + cfg.residual_scale * a[:3] * s.twist
        return limit_twist(cmd, s.speed, s.yaw_rate), rate

    @property
    def _measured_pose(self) -> NDArray[np.float64]:
        """The pose the controller sees: the odometry estimate, or the true pose."""
        return self._state[POSE] if self._est_pose is None else self._est_pose

    def _update_sensors(self) -> None:
        wheels = self._state[WHEEL_ANGLES]
        if self._est_pose is None:
            self._measured_twist = self._state[TWIST].copy()
            self._wheel_prev = wheels.copy()
            return
        d = self.disturbances
        prev = self._wheel_prev
        if d.encoder_quantisation:
            c_prev, c_now = encoder_counts(prev), encoder_counts(wheels)
        else:
            c_prev, c_now = encoder_counts(prev, exact=True), encoder_counts(wheels, exact=True)
        # a per-wheel calibration error (effective radius) scales the increments the odometry sees
        c_seen = c_prev + (c_now - c_prev) * self._odo_scale
        displacement = odometry_displacement(c_prev, c_seen, self.params)
        new_est = integrate_pose(self._est_pose, displacement, 1.0)
        self._wheel_prev = wheels.copy()
        self._measured_twist = displacement / self.config.dt
        loc = self._localisation
        if loc is not None and loc.is_due(self._t, self.config.dt):
            new_est = loc.update(new_est, self._state[POSE], self.np_random)
        self._est_pose = new_est

    def _update_path_progress(self) -> None:
        path = self._episode.path
        window = max(0.3, 3.0 * self.params.max_speed * self.config.dt)
        pose = self._state[POSE]
        d, s = path.deviation(pose[:2], self._s_true, window)
        self._path_deviation, self._s_true = float(d), float(s)
        est = self._measured_pose
        if self._est_pose is None:
            self._s_est = self._s_true
        else:
            _, s_est = path.deviation(est[:2], self._s_est, window)
            self._s_est = float(s_est)
        self._progress = self._s_true / path.length

    def _update_reference(self) -> None:
        ref = self._episode.reference
        self._ref_pose = ref.pose(self._tau)
        self._ref_velocity = ref.velocity(self._tau)

    def _observation(self) -> NDArray[np.float32]:
        ep = self._episode
        est = self._measured_pose
        k = self.config.preview_points
        preview = self._preview(k)
        p = ep.path.position(self._s_est)
        tangent = ep.path.tangent(self._s_est)
        off = est[:2] - p
        lateral = (tangent[0] * off[1] - tangent[1] * off[0]) / np.hypot(*tangent)
        path_error = np.array([lateral, wrap_angle(ep.path.heading(self._s_est) - est[2])])
        return core.build_observation(
            est,
            self._measured_twist,
            self._ref_pose,
            self._ref_velocity,
            preview,
            path_error,
            self._obs_progress(),
            self._prev_action,
            self.scales,
        )

    # ------------------------------------------------------------------ task-specific parts
    def _preview(self, k: int) -> NDArray[np.float64]:
        raise NotImplementedError

    def _obs_progress(self) -> float:
        raise NotImplementedError

    def _arrived(self) -> bool:
        raise NotImplementedError

    def _error_for_reward(self, tracking_error: float) -> float:
        raise NotImplementedError

    def _at_goal_and_rest(self) -> bool:
        cfg = self.config
        pose = self._state[POSE]
        goal = self._episode.path.position(self._episode.path.length)
        twist = self._state[TWIST]
        return bool(
            np.hypot(*(pose[:2] - goal)) <= cfg.goal_tolerance
            and np.hypot(twist[0], twist[1]) <= cfg.rest_speed
            and abs(twist[2]) <= 10.0 * cfg.rest_speed
        )

    # ------------------------------------------------------------------ reporting
    def episode_metrics(self, success: bool, collision: bool) -> dict[str, float]:
        """The finished episode's metrics (see :mod:`robotino_gym.metrics`)."""
        pose = self._state[POSE]
        goal = self._episode.path.position(self._episode.path.length)
        time = self._arrival_time if self._arrival_time is not None else self._t
        summary = self._metrics.summary(
            np.hypot(*(pose[:2] - goal)), time, self._episode.duration, success, collision
        )
        return {k: float(v) for k, v in summary.items()}

    def _info(self, reward_terms: dict | None, collision: bool = False) -> dict[str, Any]:
        ref_pose = self._ref_pose
        pose = self._state[POSE]
        info: dict[str, Any] = {
            "task": self._episode.name,
            "time": self._t,
            "reference_time": self._tau,
            "pose": pose.copy(),
            "pose_estimate": self._measured_pose.copy(),
            "pose_reference": ref_pose.copy(),
            "tracking_error": float(np.hypot(*(ref_pose[:2] - pose[:2]))),
            "path_deviation": self._path_deviation,
            "arc_length": self._s_true,
            "collision": collision,
            "is_success": self._arrival_time is not None,
        }
        if reward_terms is not None:
            info["reward_terms"] = {k: float(v) for k, v in reward_terms.items()}
        return info

    def _render_frame(self) -> dict[str, Any]:
        ep = self._episode
        return {
            "field": ep.field,
            "path": ep.path,
            "pose": self._state[POSE].copy(),
            "reference": self._ref_pose,
            "trail": np.array(self._trail),
            "time": self._t,
            "tracking_error": float(np.hypot(*(self._ref_pose[:2] - self._state[:2]))),
            "path_deviation": self._path_deviation,
            "radius": self.params.chassis_radius,
            "title": f"{type(self).__name__}: {ep.name}",
        }


_COMMON_DOC = """
    ## Action Space

    ``Box(-1, 1, (n,), float32)``, scaled inside the env; finite values outside [-1, 1] are
    clipped, NaN, inf or a wrong shape raise ``ValueError``. By ``action``:

    | action | n | meaning of ``a`` | scale |
    |---|---|---|---|
    | ``"twist"`` (default) | 3 | body twist set-point ``(u, v, w)`` for the robot's speed controller | 1.0 m/s, 1.0 m/s, 7 rad/s (robot limits) |
    | ``"wheel_speed"`` | 3 | wheel surface speed set-points | the wheels' nominal speed |
    | ``"voltage"`` | 3 | motor voltages (``plant="motor"`` only) | 24 V |
    | ``"residual"`` | 3 | correction added to the cascade controller's command (zero action = baseline) | ``residual_scale`` x robot limits |

    ## Observation Space

    ``Box(-10, 10, (21 + n,), float32)`` with the default ``preview_points=5`` (``6 + 3 K + 3 + n``
    in general), clipped to its bounds. Everything is what the robot could measure: with
    disturbances on, poses and twists are the odometry estimate (with localisation fixes when
    enabled), not the truth. "Reference" is the time-indexed reference at the reference clock.

    | index | quantity | unit before scaling | scaled by |
    |---|---|---|---|
    | 0-1 | reference position minus estimated position, body frame | m | ``max_deviation`` |
    | 2 | reference heading minus estimated heading, wrapped | rad | pi |
    | 3-5 | feed-forward (reference) twist in the body frame | m/s, m/s, rad/s | robot limits |
    | 6-8 | measured body twist | m/s, m/s, rad/s | robot limits |
    | 9 ... 8+3K | K preview points: body-frame offset (x, y) and relative heading | m, m, rad | 1 m, 1 m, pi |
    | 9+3K | signed lateral offset from the path (left positive) | m | ``max_deviation`` |
    | 10+3K | heading error to the path tangent | rad | pi |
    | 11+3K | progress, 0 to 1 | - | - |
    | 12+3K ... | previous action | - | - |

    ## Rewards

    ``r = sum_i w_i r_i`` over the named terms of :func:`robotino_gym.envs.core.reward_terms`,
    each reported in ``info["reward_terms"]``: ``tracking = -e / 0.02 m``, ``heading =
    -|e_phi| / 0.05 rad``, ``action_rate = -mean((a - a_prev)^2)``, ``progress = delta s / L``,
    ``time = -dt / planned_time``, ``success = 1`` and ``failure = -1`` on the ending step. The
    reward uses true (not estimated) errors. Weights: ``reward_weights``.

    ## Starting State

    A task is drawn from ``self.np_random`` (``tasks``: a planned LLSF transport task between
    two random locations with random machine facings, or a track of a track source; reset option
    ``{"track": name_or_index}`` picks one), its spline, profile and reference are built, and the
    robot starts at rest at the reference start, offset by ``N(0, start_noise)`` per coordinate.
    With ``disturbances`` the plant's parameters are drawn per episode.

    ## Episode End

    Termination: success (see below; ``info["is_success"]``), collision of the robot disk with a
    wall or machine, or path deviation beyond ``max_deviation`` (failure). Truncation: after
    ``time_limit_factor * planned_time + settle_time`` seconds. At the end ``info`` carries
    ``episode_metrics`` (:data:`robotino_gym.metrics.METRIC_UNITS`). Stepping a finished episode
    raises ``gymnasium.error.ResetNeeded``.

    ## Arguments

    Every field of :class:`robotino_gym.envs.EnvConfig` as a keyword of ``gym.make``, or
    ``config=EnvConfig(...)``; bad values raise ``ValueError`` naming the allowed values.

    ## Version History

    * v0: initial version.
"""


class SplineTrackingEnv(RobotinoEnv):
    """Follow the time-parametrised reference trajectory (the thesis' task).

    ## Description

    The Robotino drives along a natural cubic spline through waypoints with a velocity profile
    along it (thesis chapter 3); the goal is to be at the reference pose ``(x, y, phi)`` at every
    instant, heading along the path tangent. The reference clock runs with time. The classical
    solution is the cascade controller (P position loop with feed-forward around the robot's own
    speed controller); ``action="residual"`` lets an agent correct it.
    """

    __doc__ = (__doc__ or "") + _COMMON_DOC.replace(
        "## Episode End\n",
        "## Episode End\n\n    Success: the reference has ended and the robot is within "
        "``goal_tolerance`` of the goal and at rest (speed below ``rest_speed``).\n",
    )

    def _preview(self, k: int) -> NDArray[np.float64]:
        times = self._tau + self.config.preview_time * np.arange(1, k + 1)
        return self._episode.reference.pose(times).reshape(k, 3)

    def _obs_progress(self) -> float:
        return self._tau / self._episode.duration

    def _arrived(self) -> bool:
        return self._tau >= self._episode.duration - 1e-12 and self._at_goal_and_rest()

    def _error_for_reward(self, tracking_error: float) -> float:
        return tracking_error


class PathFollowingEnv(RobotinoEnv):
    """Follow the spline path with free timing: arrive quickly and accurately.

    ## Description

    The same robot, field and spline as SplineTracking, but the agent decides how fast to go:
    only the deviation from the *path* (not from a time-indexed point) is penalised and bounded
    by ``max_deviation``, and progress along the path is rewarded against a time penalty. The
    planned reference (the velocity profile) is still observed, so the classical controller can
    follow it; ``action="residual"`` has a fourth component that changes the rate of the
    reference clock to ``1 + time_warp * a[3]``, so a residual agent can also speed the plan up.
    The preview points lie on the path ahead of the robot's projection, ``preview_distance``
    apart.
    """

    __doc__ = (__doc__ or "") + _COMMON_DOC.replace(
        "## Episode End\n",
        "## Episode End\n\n    Success: the robot has reached the end of the path and is within "
        "``goal_tolerance`` of the goal and at rest, whenever that is.\n",
    )
    _default_weights: ClassVar[dict[str, float]] = PATH_FOLLOWING_REWARD_WEIGHTS
    _time_warp_action: ClassVar[bool] = True

    def _preview(self, k: int) -> NDArray[np.float64]:
        path = self._episode.path
        s = self._s_est + self.config.preview_distance * np.arange(1, k + 1)
        xy = path.position(s).reshape(k, 2)
        return np.concatenate([xy, path.heading(s).reshape(k, 1)], axis=1)

    def _obs_progress(self) -> float:
        return self._s_est / self._episode.path.length

    def _arrived(self) -> bool:
        path = self._episode.path
        return self._s_true >= path.length - self.config.goal_tolerance and self._at_goal_and_rest()

    def _error_for_reward(self, tracking_error: float) -> float:
        return self._path_deviation
