"""The episode machinery of the Robotino environments, vectorised over a batch of robots.

:class:`BatchCore` holds the state of ``N`` robots, each on its own episode, and advances them
all with one call per control step: action to plant input, plant, sensors, reference, errors,
termination, reward, metrics, observation. The single environment is a batch of one; the vector
environment a batch of ``N``; both therefore run the same model, trajectory, observation and
reward functions. Per-step work has no Python loop over robots; resets loop over the robots being
reset only.

All randomness of an episode (task, clean or disturbed, parameters, odometry calibration, start
offset, localisation noise) is drawn at its reset from that robot's own ``np.random.Generator``,
so robot ``i`` of a batch seeded with ``seed + i`` behaves exactly like a single environment
seeded with ``seed + i``.

With ``EnvConfig.clean_fraction`` some episodes are *clean* (``clean`` is true for the robot):
they run as with ``disturbances="none"`` (nominal plant, true pose and twist observed, no
latency), selected per robot by masks in the step path.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from robotino_gym.control.cascade import (
    CascadeGains,
    body_frame_errors,
    cascade_twist_body,
    limit_twist,
)
from robotino_gym.envs import core
from robotino_gym.envs.config import NONE, EnvConfig, default_reward_weights
from robotino_gym.envs.tables import EpisodeTables
from robotino_gym.envs.tasks import Episode, TaskSource
from robotino_gym.metrics import MetricsAccumulator
from robotino_gym.model import RobotinoParams, body_twist, wrap_angle
from robotino_gym.model.odometry import LaserLocalisation, dead_reckoning, encoder_counts
from robotino_gym.model.plants import (
    POSE,
    TWIST,
    WHEEL_ANGLES,
    MotorPlant,
    make_plant,
    randomise_plant,
)

KINDS = ("tracking", "path")
#: Largest arc-length step of one Newton iteration of the nearest-point search [m]: the
#: search follows the robot along its own branch of a self-crossing path.
PROJECTION_WINDOW = 0.15


class BatchCore:
    """``num_envs`` Robotino episodes advanced together (see the module docstring).

    Parameters
    ----------
    config:
        The environment configuration (shared by all robots).
    kind:
        ``"tracking"`` (SplineTracking) or ``"path"`` (PathFollowing).
    num_envs:
        Batch size.
    task_pool:
        0: every reset draws a fresh task from the robot's generator (exact per-robot
        equivalence with the single env). ``P > 0``: ``P`` tasks are drawn once at the first
        reset and each reset picks one of them, which keeps resets cheap for large batches.
    """

    def __init__(self, config: EnvConfig, kind: str, num_envs: int, task_pool: int = 0) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {list(KINDS)}, got {kind!r}")
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if not isinstance(task_pool, (int, np.integer)) or task_pool < 0:
            raise ValueError(f"task_pool must be an int >= 0, got {task_pool!r}")
        self.config = config
        self.kind = kind
        self.n = n = int(num_envs)
        self.task_pool = int(task_pool)
        self.params = RobotinoParams()
        self.disturbances = d = config.resolved_disturbances
        defaults = default_reward_weights(config.reward, kind)
        self.weights = {**defaults, **dict(config.reward_weights or {})}
        self.bounded = config.reward == "bounded"
        self.step_max = core.bounded_step_max(self.weights) if self.bounded else 0.0
        self.tasks = TaskSource(
            config.tasks,
            v_max=config.v_max,
            a_max=config.a_max,
            profile=config.profile,
            a_lat_max=config.a_lat_max,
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
        options: dict[str, Any] = {}
        if config.plant == "motor":
            options = {"inner_rate": config.inner_rate, "slip": d.wheel_slip}
        self.nominal_plant = make_plant(config.plant, self.params, **options)
        self.action_dim = 4 if (kind == "path" and config.action == "residual") else 3
        self.frame_dim = core.observation_size(config.preview_points, self.action_dim)
        self.obs_dim = (config.history + 1) * self.frame_dim
        self.uses_odometry = d.uses_odometry
        self.localisation = (
            LaserLocalisation(
                rate=d.localisation_noise[0],
                noise_std=(d.localisation_noise[1],) * 2 + (d.localisation_noise[2],),
                blend=d.localisation_noise[3],
            )
            if d.localisation_noise is not None
            else None
        )
        self.randomised = d.param_spread > 0 or d.battery_voltage is not None
        # whether episodes are drawn clean or disturbed (nothing to mix without disturbances)
        self.mixing = config.clean_fraction > 0 and d != NONE
        n_boxes = len(self.tasks.field.obstacles)
        # fresh tasks: one table row per robot; a pool: one row per task, shared by robots
        self.tables = EpisodeTables(self.task_pool or n, config.dt, n_boxes)
        self._pool_filled = False
        self.rngs = [np.random.default_rng() for _ in range(n)]
        self.rows = np.arange(n)  # table row of each robot
        self._layouts: list[Any] = [None] * n  # current field layout of each robot (llsf)
        self._layout_age = np.zeros(n, dtype=np.int64)
        self._env_plants = [self.nominal_plant] * n
        self.plant = self.nominal_plant
        self._allocate()

    # ------------------------------------------------------------------ state
    def _allocate(self) -> None:
        n, d = self.n, self.disturbances
        size = self.nominal_plant.state_size
        self.state = np.zeros((n, size))
        self.steps = np.zeros(n, dtype=np.int64)
        self.tau = np.zeros(n)
        self.time_limit = np.zeros(n)
        self.prev_action = np.zeros((n, self.action_dim))
        self.pending = np.zeros((n, d.latency_steps, 3))
        self.s_true = np.zeros(n)
        self.s_est = np.zeros(n)
        self.path_deviation = np.zeros(n)
        self.est_pose = np.zeros((n, 3))
        self.wheel_prev = np.zeros((n, 3))
        self.odo_scale = np.ones((n, 3))
        self.measured_twist = np.zeros((n, 3))
        self.fix_noise = np.zeros((n, 1, 3))
        self.fix_count = np.zeros(n, dtype=np.int64)
        self.ref_pose = np.zeros((n, 3))
        self.ref_velocity = np.zeros((n, 3))
        self.progress = np.zeros(n)
        self.arrival_time = np.full(n, np.nan)
        self.collision = np.zeros(n, dtype=bool)
        self.done = np.ones(n, dtype=bool)
        # episodes without disturbances: every one when there are none, else drawn at reset
        self.clean = np.full(n, d == NONE)
        # with a history: the frames of the last history + 1 steps, most recent first
        self.frames = np.zeros((n, self.config.history + 1, self.frame_dim), dtype=np.float32)
        self.metrics = MetricsAccumulator((n,))
        self.reward_terms: dict[str, NDArray] = {k: np.zeros(n) for k in self.weights}
        if self.randomised:  # per-robot copies of the plant's randomised values
            self._rand_arrays = {
                name: np.broadcast_to(value, (n, *value.shape)).copy()
                for name, value in self.nominal_plant.randomised_values().items()
            }

    @property
    def time(self) -> NDArray[np.floating]:
        """Simulated time of each robot's episode [s] (exact multiples of dt)."""
        return self.steps * self.config.dt

    @property
    def pose(self) -> NDArray[np.float64]:
        return self.state[:, POSE]

    @property
    def measured_pose(self) -> NDArray[np.float64]:
        """The pose the controller sees: the odometry estimate, or the true pose (without
        odometry, and for clean robots, whose estimate is kept at the true pose)."""
        return self.est_pose if self.uses_odometry else self.state[:, POSE]

    def seed(self, seeds: list[int | None]) -> None:
        """Give robot ``i`` a generator seeded with ``seeds[i]`` (``None``: fresh entropy)."""
        self.set_generators([np.random.default_rng(s) for s in seeds])

    def set_generators(self, rngs: list[np.random.Generator]) -> None:
        """Use these generators from now on; the next resets also draw new field layouts."""
        self.rngs = list(rngs)
        self._layouts = [None] * self.n

    # ------------------------------------------------------------------ reset
    def reset(self, mask: NDArray[np.bool_], track: Any = None) -> None:
        """Start new episodes for the robots where ``mask`` is true."""
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            return
        cfg, d = self.config, self.disturbances
        if self.task_pool:
            if track is not None:
                raise ValueError("option 'track' is not available with a task pool")
            if not self._pool_filled:
                self._fill_pool()
        starts = np.zeros((idx.size, 3))
        for n_i, i in enumerate(idx.tolist()):
            # per-robot draws, in a fixed order, from the robot's own generator
            rng = self.rngs[i]
            if self.task_pool:
                self.rows[i] = int(rng.integers(self.task_pool))
            else:
                self.tables.write(i, self._sample_task(i, rng, track))
            if self.mixing:
                self.clean[i] = clean = bool(rng.random() < cfg.clean_fraction)
            else:
                clean = bool(self.clean[i])
            starts[n_i] = self.tables.ref[self.rows[i], 0, :3]
            if cfg.start_noise > 0:
                starts[n_i] += rng.normal(0.0, cfg.start_noise, 3)
            if self.randomised:
                plant = self.nominal_plant
                if not clean:
                    plant = randomise_plant(plant, rng, d.param_spread, d.battery_voltage)
                self._env_plants[i] = plant
                for name, value in plant.randomised_values().items():
                    self._rand_arrays[name][i] = value
            if d.odometry_scale_error > 0:
                e = d.odometry_scale_error
                self.odo_scale[i] = 1.0 if clean else 1.0 + rng.uniform(-e, e, 3)
            if self.localisation is not None and not clean:
                limit = cfg.time_limit_factor * self.tables.duration[self.rows[i]]
                fixes = math.ceil((limit + cfg.settle_time) * self.localisation.rate) + 2
                if fixes > self.fix_noise.shape[1]:
                    grown = np.zeros((self.n, fixes, 3))
                    grown[:, : self.fix_noise.shape[1]] = self.fix_noise
                    self.fix_noise = grown
                self.fix_noise[i, :fixes] = rng.normal(0.0, 1.0, (fixes, 3)) * np.asarray(
                    self.localisation.noise_std
                )
        self.state[idx] = self.nominal_plant.initial_state(starts)
        duration = self.tables.duration[self.rows[idx]]
        self.time_limit[idx] = cfg.time_limit_factor * duration + cfg.settle_time
        if self.randomised:
            self._rebuild_plant()
        m = mask
        self.steps[m] = 0
        self.tau[m] = 0.0
        self.prev_action[m] = 0.0
        self.pending[m] = 0.0
        self.s_true[m] = 0.0
        self.s_est[m] = 0.0
        self.est_pose[m] = self.state[m][:, POSE]
        self.wheel_prev[m] = self.state[m][:, WHEEL_ANGLES]
        self.measured_twist[m] = 0.0
        self.fix_count[m] = 0
        self.arrival_time[m] = np.nan
        self.collision[m] = False
        self.done[m] = False
        self.metrics.reset(m)
        for terms in self.reward_terms.values():
            terms[m] = 0.0
        self._update_path(m)
        self._update_reference(m)
        if cfg.history:
            self.frames[idx] = self._frame(idx)[:, None]

    def _sample_task(self, i: int, rng: np.random.Generator, track: Any) -> Episode:
        field = None
        if self.tasks.tracks is None:
            if self._layouts[i] is None or self._layout_age[i] >= self.config.layout_episodes:
                self._layouts[i] = self.tasks.new_layout(rng)
                self._layout_age[i] = 0
            self._layout_age[i] += 1
            field = self._layouts[i]
        return self.tasks.sample(rng, track=track, field=field)

    def _fill_pool(self) -> None:
        """Draw the pool's tasks from a generator spawned from robot 0's."""
        rng = self.rngs[0].spawn(1)[0]
        layout, age = None, 0
        for j in range(self.task_pool):
            if self.tasks.tracks is None and (layout is None or age >= self.config.layout_episodes):
                layout, age = self.tasks.new_layout(rng), 0
            age += 1
            self.tables.write(j, self.tasks.sample(rng, field=layout))
        self._pool_filled = True

    def _rebuild_plant(self) -> None:
        if self.n == 1:
            self.plant = self._env_plants[0]
            return
        arrays = {k: v.copy() for k, v in self._rand_arrays.items()}
        self.plant = self.nominal_plant.with_randomised_values(arrays)

    # ------------------------------------------------------------------ step
    def step(self, actions: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Advance every robot by one control period.

        ``actions`` ``(N, n)`` float64 in [-1, 1], as :func:`~robotino_gym.envs.core.check_action`
        returns them: the public ``step`` of the single and the batch env validates the action
        once, this inner step does not. Robots whose episode has ended must be reset first.
        Returns ``(obs, reward, terminated, truncated)``.
        """
        if np.any(self.done):
            raise RuntimeError("step() on a finished episode; reset it first")
        a = actions
        cfg = self.config
        dt = cfg.dt
        plant_input, rate = self._plant_input(a)
        if self.pending.shape[1]:
            # a clean robot's command acts at once (its buffer is filled but not used)
            applied = np.where(self.clean[:, None], plant_input, self.pending[:, 0])
            self.pending[:, :-1] = self.pending[:, 1:]
            self.pending[:, -1] = plant_input
        else:
            applied = plant_input
        self.state = self._plant_step(applied, dt)
        self.steps += 1
        duration = self.tables.duration[self.rows]
        self.tau = np.minimum(self.tau + rate * dt, duration)
        self._update_sensors()
        progress_before = self.progress.copy()
        everyone = np.ones(self.n, dtype=bool)
        self._update_path(everyone)
        self._update_reference(everyone)

        pose = self.state[:, POSE]
        diff = self.ref_pose - pose
        tracking_error = np.hypot(diff[:, 0], diff[:, 1])
        heading_error = wrap_angle(diff[:, 2])
        self.metrics.update(self.path_deviation, tracking_error, heading_error)
        radius = float(self.params.chassis_radius)
        collision = self.tables.collides(self.rows, pose[:, :2], self.path_deviation, radius)
        deviated = self.path_deviation > cfg.max_deviation
        ended = self._reference_ended()
        arrived = self._arrived(ended)
        terminated = collision | deviated | arrived
        truncated = ~terminated & (self.time >= self.time_limit - 1e-9)
        self.arrival_time = np.where(arrived, self.time, self.arrival_time)
        self.collision = collision

        error = tracking_error if self.kind == "tracking" else self.path_deviation
        failed = collision | deviated
        if self.bounded:
            terms = self._bounded_terms(
                error, heading_error, a, self.progress - progress_before, ended, arrived, duration
            )
        else:
            # the forfeit's factors, needed on failing steps
            steps_left: float | NDArray = 0.0
            step_cost: float | NDArray = 0.0
            if failed.any():
                steps_left = self._steps_left()
                step_cost = core.step_cost_bound(self.weights, cfg.max_deviation, dt / duration)
            terms = core.reward_terms(
                error,
                heading_error,
                a,
                self.prev_action,
                self.progress - progress_before,
                dt / duration,
                arrived,
                failed,
                steps_left,
                step_cost,
            )
        self.reward_terms = terms
        reward = core.total_reward(terms, self.weights)
        self.prev_action = a
        self.done = terminated | truncated
        obs = self._frame(slice(None))
        if cfg.history:
            self.frames[:, 1:] = self.frames[:, :-1]
            self.frames[:, 0] = obs
            obs = self.frames.reshape(self.n, self.obs_dim).copy()
        return obs, reward, terminated, truncated

    def _steps_left(self) -> NDArray[np.float64]:
        """Control steps left until each robot's time limit."""
        return np.maximum(np.ceil((self.time_limit - self.time) / self.config.dt - 1e-9), 0.0)

    def _bounded_terms(
        self,
        error: NDArray,
        heading_error: NDArray,
        a: NDArray,
        progress_delta: NDArray,
        ended: NDArray,
        arrived: NDArray,
        duration: NDArray,
    ) -> dict[str, NDArray]:
        """The bounded reward's terms (:func:`robotino_gym.envs.core.bounded_reward_terms`)."""
        twist = self.state[:, TWIST]
        speed = np.sqrt(
            (twist[:, 0] ** 2 + twist[:, 1] ** 2) / self.scales.speed**2
            + (twist[:, 2] / self.scales.yaw_rate) ** 2
        )
        steps_left = self._steps_left() if arrived.any() else 0.0
        terms = core.bounded_reward_terms(
            error,
            heading_error,
            speed,
            ended,
            a,
            self.prev_action,
            progress_delta,
            self.config.max_deviation,
            arrived,
            steps_left,
            self.step_max,
        )
        if self.kind == "path":
            # on the way, half of each step's terms is paid only at the planned pace or faster
            # (driving slower than planned earns less, not more) and the other half only within
            # the planned time (waiting short of the goal earns nothing then); at the end of the
            # path the terms are paid in full, the rest term asking for a stop at the goal
            pace = np.clip(progress_delta * duration / self.config.dt, 0.0, 1.0)
            floor = np.where(self.tau < duration, 0.5, 0.0)
            factor = np.where(ended, 1.0, floor + 0.5 * pace)
            for name in core.BOUNDED_STEP_TERMS:
                terms[name] = terms[name] * factor
        return terms

    def _plant_step(self, applied: NDArray, dt: float) -> NDArray:
        voltage = self.config.action == "voltage"
        # state, input and dt are valid by construction: the plants' checks are skipped
        if self.n == 1:  # one robot: the plants' scalar fast path
            plant = self._env_plants[0]
            fn = cast(MotorPlant, plant).step_voltage if voltage else plant.step
            return fn(self.state[0], applied[0], dt, check=False)[None]
        fn = cast(MotorPlant, self.plant).step_voltage if voltage else self.plant.step
        return fn(self.state, applied, dt, check=False)

    def _plant_input(self, a: NDArray) -> tuple[NDArray, NDArray | float]:
        """Map validated actions to the plants' inputs, and the reference clock rate."""
        cfg, s = self.config, self.scales
        if cfg.action == "twist":
            return a * s.twist, 1.0
        if cfg.action == "wheel_speed":
            return body_twist(a * self.params.max_wheel_speed, self.params), 1.0
        if cfg.action == "voltage":
            return a * float(self.params.supply_voltage), 1.0
        rate = 1.0 + cfg.time_warp * a[:, 3] if self.action_dim == 4 else 1.0
        velocity = (
            self.ref_velocity * np.asarray(rate)[..., None]
            if self.action_dim == 4
            else (self.ref_velocity)
        )
        error, ff = body_frame_errors(self.measured_pose, self.ref_pose, velocity)
        base = cascade_twist_body(error, ff, self.gains)
        cmd = base + cfg.residual_scale * a[:, :3] * s.twist
        return limit_twist(cmd, s.speed, s.yaw_rate), rate

    def _update_sensors(self) -> None:
        wheels = self.state[:, WHEEL_ANGLES]
        if not self.uses_odometry:
            self.measured_twist = self.state[:, TWIST].copy()
            return
        exact = not self.disturbances.encoder_quantisation
        c_prev = encoder_counts(self.wheel_prev, exact=exact)
        c_now = encoder_counts(wheels, exact=exact)
        est, displacement = dead_reckoning(
            self.est_pose, c_prev, c_now, self.params, scale=self.odo_scale
        )
        self.wheel_prev = wheels.copy()
        clean = self.clean[:, None]
        self.measured_twist = np.where(clean, self.state[:, TWIST], displacement / self.config.dt)
        loc = self.localisation
        if loc is not None:
            due = loc.is_due(self.time, self.config.dt) & ~self.clean
            if np.any(due):
                k = np.minimum(self.fix_count, self.fix_noise.shape[1] - 1)
                fix = self.state[:, POSE] + self.fix_noise[np.arange(self.n), k]
                est = np.where(due[:, None], loc.correct(est, fix), est)
                self.fix_count += due
        # a clean robot sees its true pose
        self.est_pose = np.where(clean, self.state[:, POSE], est)

    def _update_path(self, mask: NDArray[np.bool_]) -> None:
        rows = self.rows[mask]
        window = max(PROJECTION_WINDOW, 3.0 * self.scales.speed * self.config.dt)
        pose = self.state[mask][:, POSE]
        s, d = self.tables.project(rows, pose[:, :2], self.s_true[mask], window)
        self.s_true[mask] = s
        self.path_deviation[mask] = d
        if self.uses_odometry:
            est = self.est_pose[mask]
            s_est, _ = self.tables.project(rows, est[:, :2], self.s_est[mask], window)
            self.s_est[mask] = np.where(self.clean[mask], s, s_est)
        else:
            self.s_est[mask] = s
        self.progress[mask] = s / self.tables.length[rows]

    def _update_reference(self, mask: NDArray[np.bool_]) -> None:
        pose, vel = self.tables.reference_at(self.rows[mask], self.tau[mask])
        self.ref_pose[mask] = pose
        self.ref_velocity[mask] = vel

    def _reference_ended(self) -> NDArray[np.bool_]:
        """Whether each robot's reference is over: its clock at the planned duration
        (SplineTracking), or the robot at the end of the path (PathFollowing)."""
        if self.kind == "tracking":
            return self.tau >= self.tables.duration[self.rows] - 1e-12
        return self.s_true >= self.tables.length[self.rows] - self.config.goal_tolerance

    def _arrived(self, ended: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Success: the reference has ended (``ended``) and the robot is at rest at the goal."""
        cfg = self.config
        pose = self.state[:, POSE]
        twist = self.state[:, TWIST]
        goal = self.tables.goal[self.rows]
        at_goal = np.hypot(pose[:, 0] - goal[:, 0], pose[:, 1] - goal[:, 1]) <= cfg.goal_tolerance
        at_rest = (np.hypot(twist[:, 0], twist[:, 1]) <= cfg.rest_speed) & (
            np.abs(twist[:, 2]) <= 10.0 * cfg.rest_speed
        )
        return ended & at_goal & at_rest

    # ------------------------------------------------------------------ observation, reports
    def observe(self, mask: NDArray[np.bool_] | None = None) -> NDArray[np.float32]:
        """The observation ``(N, obs_dim)`` of every robot, or ``(M, obs_dim)`` of those in
        ``mask``: the current frame (layout: env docstring) followed by the ``history`` frames
        before it, most recent first. With a history these are the frames stored by the last
        :meth:`step` or :meth:`reset`; observing does not move them on."""
        sel = slice(None) if mask is None else np.flatnonzero(mask)
        if not self.config.history:
            return self._frame(sel)
        return self.frames[sel].reshape(-1, self.obs_dim).copy()

    def _frame(self, sel: slice | NDArray[np.intp]) -> NDArray[np.float32]:
        """The current observation frame ``(M, frame_dim)`` of the robots ``sel``."""
        cfg = self.config
        k = cfg.preview_points
        rows = self.rows[sel]
        est = self.measured_pose[sel]
        tau, s_est = self.tau[sel], self.s_est[sel]
        steps = np.arange(1, k + 1)
        if self.kind == "tracking":
            times = tau[:, None] + cfg.preview_time * steps
            preview, _ = self.tables.reference_at(rows[:, None], times)
            progress = tau / self.tables.duration[rows]
        else:
            s = s_est[:, None] + cfg.preview_distance * steps
            xy, phi, _ = self.tables.path_at(rows[:, None], s)
            preview = np.concatenate([xy, phi[..., None]], axis=-1)
            progress = s_est / self.tables.length[rows]
        p, phi_path, tangent = self.tables.path_at(rows, s_est)
        off = est[:, :2] - p
        lateral = tangent[:, 0] * off[:, 1] - tangent[:, 1] * off[:, 0]
        path_error = np.stack([lateral, wrap_angle(phi_path - est[:, 2])], axis=-1)
        return core.build_observation(
            est,
            self.measured_twist[sel],
            self.ref_pose[sel],
            self.ref_velocity[sel],
            preview.reshape(len(rows), k, 3),
            path_error,
            progress,
            self.prev_action[sel],
            self.scales,
        )

    def episode_metrics(self) -> dict[str, NDArray[np.float64]]:
        """Metrics of every robot's episode so far (:data:`robotino_gym.metrics.METRIC_UNITS`)."""
        pose = self.state[:, POSE]
        goal = self.tables.goal[self.rows]
        success = ~np.isnan(self.arrival_time)
        time = np.where(success, self.arrival_time, self.time)
        return self.metrics.summary(
            np.hypot(pose[:, 0] - goal[:, 0], pose[:, 1] - goal[:, 1]),
            time,
            self.tables.duration[self.rows],
            success,
            self.collision,
        )

    def info(self, i: int) -> dict[str, Any]:
        """The ``info`` dict of robot ``i`` (single-env style).

        Keys: ``task`` (name), ``time`` and ``reference_time`` [s], ``pose``,
        ``pose_estimate`` (the pose the controller sees) and ``pose_reference``,
        ``tracking_error`` and ``path_deviation`` [m], ``arc_length`` [m], ``collision``,
        ``is_success``, ``clean`` (the episode runs without disturbances: drawn with
        probability ``clean_fraction``, or always when there are none) and ``reward_terms``.
        """
        pose = self.state[i, POSE]
        ref = self.ref_pose[i]
        return {
            "task": self.tables.episodes[self.rows[i]].name,
            "time": float(self.time[i]),
            "reference_time": float(self.tau[i]),
            "pose": pose.copy(),
            "pose_estimate": self.measured_pose[i].copy(),
            "pose_reference": ref.copy(),
            "tracking_error": float(math.hypot(ref[0] - pose[0], ref[1] - pose[1])),
            "path_deviation": float(self.path_deviation[i]),
            "arc_length": float(self.s_true[i]),
            "collision": bool(self.collision[i]),
            "is_success": bool(not np.isnan(self.arrival_time[i])),
            "clean": bool(self.clean[i]),
            "reward_terms": {k: float(v[i]) for k, v in self.reward_terms.items()},
        }


__all__ = ["KINDS", "BatchCore"]
