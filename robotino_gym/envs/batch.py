"""The episode machinery of the Robotino environments, for a batch of robots.

:class:`BatchCore` holds the state of ``N`` robots, each on its own episode, as arrays, and
advances them all with one call of the compiled step (:mod:`robotino_gym.envs.kernels`) per
control step: action to plant input, plant, sensors, reference, errors, termination, reward,
metrics, observation. The single environment is a batch of one; the vector environment a batch
of ``N``; both therefore run the same kernels. Resets (task planning, spline fitting, table
building) stay in Python and loop over the robots being reset only.

All randomness of an episode (task, clean or disturbed, parameters, odometry calibration, start
offset, localisation noise) is drawn at its reset from that robot's own ``np.random.Generator``,
so robot ``i`` of a batch seeded with ``seed + i`` behaves exactly like a single environment
seeded with ``seed + i``.

With ``EnvConfig.clean_fraction`` some episodes are *clean* (``clean`` is true for the robot):
they run as with ``disturbances="none"`` (nominal plant, true pose and twist observed, no
latency), selected per robot in the step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robotino_gym.envs import core, kernels
from robotino_gym.envs.config import NONE, EnvConfig, check_task_settings, default_reward_weights
from robotino_gym.envs.kernels import (
    F_COLLISION,
    F_SUCCESS,
    F_TERMINATED,
    F_TRUNCATED,
    I_CLEAN,
    I_COLLISION,
    I_DONE,
    I_FIXES,
    I_ROW,
    I_STEPS,
    O_DEVIATION,
    O_REWARD,
    O_TRACKING,
    R_ARRIVAL,
    R_DEV,
    R_EST,
    R_ODO_SCALE,
    R_REF,
    R_S_TRUE,
    R_TAU,
    R_TRACKING,
    R_TWIST,
)
from robotino_gym.envs.tables import EpisodeTables
from robotino_gym.envs.tasks import Episode, TaskSource
from robotino_gym.metrics import METRIC_UNITS
from robotino_gym.model import RobotinoParams
from robotino_gym.model.kernels import PLANT_VECTOR_SIZE, plant_code, plant_vector, prepare_step
from robotino_gym.model.odometry import LaserLocalisation
from robotino_gym.model.plants import POSE, make_plant, randomise_plant

KINDS = ("tracking", "path")
#: Largest arc-length step of one Newton iteration of the nearest-point search [m]: the
#: search follows the robot along its own branch of a self-crossing path.
PROJECTION_WINDOW = 0.15
#: Pool rows drawn at a time from a robot's generator, when they are all its resets draw.
ROW_DRAWS = 32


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
        self.params = p = RobotinoParams()
        self.disturbances = d = config.resolved_disturbances
        defaults = default_reward_weights(config.reward, kind)
        self.weights = {**defaults, **dict(config.reward_weights or {})}
        self.bounded = config.reward == "bounded"
        check_task_settings(config, kind)
        self.step_max = core.bounded_step_max(self.weights) if self.bounded else 0.0
        #: names of the columns of ``terms``, the reward terms of the last step
        self.term_names = kernels.BOUNDED_TERMS if self.bounded else kernels.COST_TERMS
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
        self.scales = core.Scales(
            position=config.max_deviation, speed=p.max_speed, yaw_rate=p.max_yaw_rate
        )
        options: dict[str, Any] = {}
        if config.plant == "motor":
            options = {"inner_rate": config.inner_rate, "slip": d.wheel_slip}
        self.nominal_plant = make_plant(config.plant, p, **options)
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
        # whether a disturbed episode draws anything at reset
        self.draws_disturbances = (
            self.randomised or d.odometry_scale_error > 0 or self.localisation is not None
        )
        n_boxes = len(self.tasks.field.obstacles)
        # fresh tasks: one table row per robot; a pool: one row per task, shared by robots
        self.tables = EpisodeTables(self.task_pool or n, config.dt, n_boxes)
        self._pool_filled = False
        self.rngs = [np.random.default_rng() for _ in range(n)]
        # a pool row is the only draw of a reset: each robot's rows are drawn in blocks
        self._rows_only = (
            self.task_pool > 0
            and not self.mixing
            and not config.start_noise > 0
            and not self.draws_disturbances
        )
        self._row_draws = np.zeros((n, ROW_DRAWS if self._rows_only else 0), dtype=np.int64)
        self._rows_used = np.full(n, self._row_draws.shape[1], dtype=np.int64)
        self._layouts: list[Any] = [None] * n  # current field layout of each robot (llsf)
        self._layout_age = np.zeros(n, dtype=np.int64)
        self._configure()
        self._allocate()

    # ------------------------------------------------------------------ state
    def _configure(self) -> None:
        """The kernels' configuration vectors, resolved once (:data:`kernels.ICFG`, ``CFG``)."""
        cfg, p, d = self.config, self.params, self.disturbances
        loc = self.localisation
        icfg = {
            "kind": kernels.KIND_CODES[self.kind],
            "action": kernels.ACTION_CODES[cfg.action],
            "action_dim": self.action_dim,
            "plant": plant_code(self.nominal_plant),
            "bounded": int(self.bounded),
            "odometry": int(self.uses_odometry),
            "exact_encoders": int(not d.encoder_quantisation),
            "localisation": int(loc is not None),
            "latency": d.latency_steps,
            "preview_points": cfg.preview_points,
            "prefetch": kernels.PREFETCH_AHEAD,
            "path_reward": int(cfg.path_reward == "path"),
        }
        window = max(PROJECTION_WINDOW, 3.0 * self.scales.speed * cfg.dt)
        values = {
            "dt": cfg.dt,
            "max_speed": p.max_speed,
            "max_yaw_rate": p.max_yaw_rate,
            "max_wheel_speed": p.max_wheel_speed,
            "supply_voltage": p.supply_voltage,
            "wheel_distance": p.wheel_distance,
            "k_p": cfg.k_p,
            "k_p_heading": cfg.k_p,
            "residual_scale": cfg.residual_scale,
            "time_warp": cfg.time_warp,
            "max_deviation": cfg.max_deviation,
            "goal_tolerance": cfg.goal_tolerance,
            "rest_speed": cfg.rest_speed,
            "preview_time": cfg.preview_time,
            "preview_distance": cfg.preview_distance,
            "window": window,
            "radius": p.chassis_radius,
            "encoder_resolution": p.encoder_resolution,
            "per_count": 2.0 * math.pi / p.encoder_resolution * p.wheel_radius / p.gear_ratio,
            "fix_rate": loc.rate if loc is not None else 0.0,
            "fix_blend": loc.blend if loc is not None else 0.0,
            "step_max": self.step_max,
        }
        self.icfg = np.array([icfg[k] for k in kernels.ICFG], dtype=np.int64)
        self.cfg = np.array([float(values[k]) for k in kernels.CFG])
        self.weight_vector = np.array([float(self.weights[k]) for k in self.term_names])

    def _allocate(self) -> None:
        n, d = self.n, self.disturbances
        size = self.nominal_plant.state_size
        self.state = np.zeros((n, size))
        self.robot = np.zeros((n, kernels.ROBOT_SIZE))
        self.robot[:, R_ODO_SCALE : R_ODO_SCALE + 3] = 1.0
        self.robot[:, R_ARRIVAL] = np.nan
        self.ints = np.zeros((n, kernels.INT_SIZE), dtype=np.int64)
        self.ints[:, I_DONE] = 1
        self.ints[:, I_ROW] = np.arange(n)  # table row of each robot
        # episodes without disturbances: every one when there are none, else drawn at reset
        self.ints[:, I_CLEAN] = int(d == NONE)
        self.prev_action = np.zeros((n, self.action_dim))
        self.pending = np.zeros((n, d.latency_steps, 3))
        self.fix_noise = np.zeros((n, 1, 3))
        # the plant vector of each robot (its randomised parameters, drawn at reset), or the
        # nominal one shared by all: one row the step reads from cache, not one per robot
        self._nominal_vector = plant_vector(self.nominal_plant)
        self.plant_params = np.zeros((n if self.randomised else 1, PLANT_VECTOR_SIZE))
        self.plant_params[:] = self._nominal_vector
        if not self.randomised:
            dt = self.cfg[kernels.C_DT]  # the step's own dt, so that STEP_DT matches it
            prepare_step(plant_code(self.nominal_plant), self.plant_params, 0, dt)
        # the plant at rest at the origin: a new episode's state with its start pose put in
        # (the rest of a plant's initial state does not depend on the pose)
        self._rest_state = self.nominal_plant.initial_state(np.zeros(3))
        self._unit_scale = np.ones((n, 3))  # the odometry calibration of undisturbed episodes
        self._no_offsets = np.zeros((0, 3))  # and their start offsets (none)
        # the frames of the last history + 1 steps, most recent first
        self.frames = np.zeros((n, self.config.history + 1, self.frame_dim), dtype=np.float32)
        self.terms = np.zeros((n, len(self.term_names)))
        self._scratch = np.zeros((n, size))  # the new plant state
        # the single env's report, reused every step (the batch step writes a new one, whose
        # rows it returns as they are)
        self._report = np.zeros((kernels.REPORT_SIZE, 1))
        self._flags = np.zeros((kernels.FLAG_SIZE, 1), dtype=bool)
        # the report of the last step (its rows are the step's infos), or of the state after a
        # reset, once status() has read it; None until then
        self._last: tuple[NDArray[np.float64], NDArray[np.bool_]] | None = None

    # views of the state arrays (writes go through)
    @property
    def rows(self) -> NDArray[np.int64]:
        """Table row of each robot."""
        return self.ints[:, I_ROW]

    @property
    def steps(self) -> NDArray[np.int64]:
        return self.ints[:, I_STEPS]

    @property
    def fix_count(self) -> NDArray[np.int64]:
        """Localisation fixes used by each robot's episode."""
        return self.ints[:, I_FIXES]

    @property
    def clean(self) -> NDArray[np.bool_]:
        """Whether each robot's episode runs without disturbances."""
        return self.ints[:, I_CLEAN] != 0

    @property
    def done(self) -> NDArray[np.bool_]:
        return self.ints[:, I_DONE] != 0

    @property
    def collision(self) -> NDArray[np.bool_]:
        return self.ints[:, I_COLLISION] != 0

    @property
    def tau(self) -> NDArray[np.float64]:
        """Reference clock of each robot [s]."""
        return self.robot[:, R_TAU]

    @property
    def path_deviation(self) -> NDArray[np.float64]:
        return self.robot[:, R_DEV]

    @property
    def est_pose(self) -> NDArray[np.float64]:
        return self.robot[:, R_EST : R_EST + 3]

    @property
    def odo_scale(self) -> NDArray[np.float64]:
        return self.robot[:, R_ODO_SCALE : R_ODO_SCALE + 3]

    @property
    def measured_twist(self) -> NDArray[np.float64]:
        return self.robot[:, R_TWIST : R_TWIST + 3]

    @property
    def ref_pose(self) -> NDArray[np.float64]:
        return self.robot[:, R_REF : R_REF + 3]

    @property
    def arrival_time(self) -> NDArray[np.float64]:
        """Time of each robot's arrival [s], NaN before."""
        return self.robot[:, R_ARRIVAL]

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

    def seed(self, seeds: list[int | None], idx: NDArray[np.intp] | None = None) -> None:
        """Give robot ``i`` a generator seeded with ``seeds[i]`` (``None``: fresh entropy): every
        robot, or only those in ``idx`` (the others keep theirs)."""
        idx = np.arange(self.n) if idx is None else idx
        rngs = list(self.rngs)
        for i in idx.tolist():
            rngs[i] = np.random.default_rng(seeds[i])
        self._set_generators(rngs, idx)

    def set_generators(self, rngs: list[np.random.Generator]) -> None:
        """Use these generators from now on; the next resets also draw new field layouts."""
        self._set_generators(rngs, np.arange(self.n))

    def _set_generators(self, rngs: list[np.random.Generator], idx: NDArray[np.intp]) -> None:
        """Use ``rngs``, of which the robots ``idx`` have new ones: those robots' next resets
        draw a new field layout, and their pool rows anew."""
        self.rngs = list(rngs)
        for i in idx.tolist():
            self._layouts[i] = None
        self._rows_used[idx] = self._row_draws.shape[1]  # drawn from the old generators

    # ------------------------------------------------------------------ reset
    def reset(self, mask: NDArray[np.bool_], track: Any = None) -> None:
        """Start new episodes for the robots where ``mask`` is true."""
        self._reset(np.flatnonzero(mask), track)

    def _reset(self, idx: NDArray[np.intp], track: Any = None) -> None:
        """:meth:`reset` of the robots ``idx`` (ascending)."""
        if idx.size == 0:
            return
        cfg = self.config
        if self.task_pool:
            if track is not None:
                raise ValueError("option 'track' is not available with a task pool")
            if not self._pool_filled:
                self._fill_pool()
        ints, rows = self.ints, self.rows
        pool, start_noise = self.task_pool, cfg.start_noise
        # start offsets and odometry calibrations, where drawn (else none, and the calibration
        # shared by every reset)
        offsets = np.zeros((idx.size, 3)) if start_noise > 0 else self._no_offsets
        odo_scale = np.ones((idx.size, 3)) if self.draws_disturbances else self._unit_scale
        if self._rows_only:  # a pool row is every draw
            new_rows = self._draw_rows(idx)
        else:
            new_rows = rows[idx]
            for n_i, i in enumerate(idx.tolist()):
                # per-robot draws, in a fixed order, from the robot's own generator
                rng = self.rngs[i]
                if pool:
                    new_rows[n_i] = rng.integers(pool)
                else:
                    self.tables.write(i, self._sample_task(i, rng, track))
                if self.mixing:
                    ints[i, I_CLEAN] = clean = bool(rng.random() < cfg.clean_fraction)
                else:
                    clean = bool(ints[i, I_CLEAN])
                if offsets.shape[0]:
                    offsets[n_i] = rng.normal(0.0, start_noise, 3)
                if self.draws_disturbances and not clean:
                    self._draw_disturbances(i, rng, int(new_rows[n_i]), odo_scale[n_i])
                elif self.randomised:
                    self.plant_params[i] = self._nominal_vector
        # every draw has succeeded: the new episodes replace the old ones
        rows[idx] = new_rows
        t = self.tables
        kernels.reset_robots(
            idx, self._rest_state, offsets, odo_scale, self._time_limits(new_rows), self.icfg,
            self.cfg, self.state, self.robot, ints, self.pending, self.prev_action, t.ref, t.coef,
            t.meta, t.counts, self.frames, self.terms,
        )  # fmt: skip
        self._last = None

    def _time_limits(self, rows: NDArray[np.int64]) -> NDArray[np.float64]:
        """The time limit [s] of an episode on each table row of ``rows``."""
        cfg = self.config
        return cfg.time_limit_factor * self.tables.duration[rows] + cfg.settle_time

    def restart(self, indices: NDArray[np.intp], obs: NDArray[np.float32]) -> dict[str, NDArray]:
        """The autoreset of robots ``indices`` (ascending), whose episodes have ended: their
        episodes' metrics (as :meth:`episode_metrics` with their mask), then new episodes
        (:meth:`reset`), their first observations written into their rows of ``obs``
        ``(N, obs_dim)``. Where every reset draw is a pool row, metrics and new episodes are one
        compiled call (:func:`kernels.restart_robots`), with the same numbers."""
        if self._rows_only:
            self._refill_rows(indices)
            values = np.zeros((len(METRIC_UNITS), self.n))
            t = self.tables
            kernels.restart_robots(
                indices, self._row_draws, self._rows_used, self._pool_limits, self._rest_state,
                self._no_offsets, self._unit_scale, self.icfg, self.cfg, self.state, self.robot,
                self.ints, self.pending, self.prev_action, t.ref, t.coef, t.meta, t.counts,
                self.frames, self.terms, values,
            )  # fmt: skip
            self._last = None
            metrics = dict(zip(METRIC_UNITS, values, strict=True))
        else:
            metrics = self._metrics(indices)
            self._reset(indices)
        obs[indices] = self.frames[indices].reshape(-1, self.obs_dim)
        return metrics

    def _draw_rows(self, idx: NDArray[np.intp]) -> NDArray[np.int64]:
        """The next pool row of each robot in ``idx``, from its generator: the numbers of one
        ``rng.integers(task_pool)`` per reset, drawn :data:`ROW_DRAWS` at a time (NumPy's
        bounded integers give the same sequence in blocks as one by one)."""
        self._refill_rows(idx)
        rows = np.empty(idx.size, dtype=np.int64)
        kernels.take_rows(idx, self._row_draws, self._rows_used, rows)
        return rows

    def _refill_rows(self, idx: NDArray[np.intp]) -> None:
        """Draw a new block of pool rows for the robots in ``idx`` that have used theirs."""
        draws, used = self._row_draws, self._rows_used
        block = draws.shape[1]
        for i in idx[used[idx] == block].tolist():
            draws[i] = self.rngs[i].integers(self.task_pool, size=block)
            used[i] = 0

    def _draw_disturbances(
        self, i: int, rng: np.random.Generator, row: int, odo_scale: NDArray[np.float64]
    ) -> None:
        """Robot ``i``'s disturbed episode on table row ``row``: randomised plant, odometry
        calibration (into ``odo_scale``, its row of the reset's calibrations) and localisation
        noise, drawn from ``rng`` in this order."""
        d, cfg = self.disturbances, self.config
        if self.randomised:
            plant = randomise_plant(self.nominal_plant, rng, d.param_spread, d.battery_voltage)
            self.plant_params[i] = plant_vector(plant)
        if d.odometry_scale_error > 0:
            e = d.odometry_scale_error
            odo_scale[:] = 1.0 + rng.uniform(-e, e, 3)
        if self.localisation is not None:
            limit = cfg.time_limit_factor * self.tables.duration[row]
            fixes = math.ceil((limit + cfg.settle_time) * self.localisation.rate) + 2
            if fixes > self.fix_noise.shape[1]:
                grown = np.zeros((self.n, fixes, 3))
                grown[:, : self.fix_noise.shape[1]] = self.fix_noise
                self.fix_noise = grown
            self.fix_noise[i, :fixes] = rng.normal(0.0, 1.0, (fixes, 3)) * np.asarray(
                self.localisation.noise_std
            )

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
        self._pool_limits = self._time_limits(np.arange(self.task_pool))
        self._pool_filled = True

    # ------------------------------------------------------------------ step
    def step(self, actions: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Advance every robot by one control period (:func:`kernels.step_robots`, or
        :func:`kernels.step_batch` on the thread pool from :data:`kernels.PARALLEL_MIN` robots).

        ``actions`` ``(N, n)`` float64 in [-1, 1], as :func:`~robotino_gym.envs.core.check_action`
        returns them: the public ``step`` of the single and the batch env validates the action
        once, this inner step does not. Robots whose episode has ended must be reset first.
        Returns ``(obs, reward, terminated, truncated)``, new arrays the step wrote (rows of its
        report, which :meth:`status` reads until the next reset).
        """
        if kernels.any_done(self.ints):
            raise RuntimeError("step() on a finished episode; reset it first")
        n = self.n
        report = np.empty((kernels.REPORT_SIZE, n))
        flags = np.empty((kernels.FLAG_SIZE, n), dtype=bool)
        arrays = self._kernel_arrays(actions)
        if n >= kernels.PARALLEL_MIN:
            step_batch: Callable[..., None] = kernels.step_batch  # a compiled dispatcher
            step_batch(*arrays, report, flags)
        else:
            step_robots: Callable[..., None] = kernels.step_robots
            step_robots(0, n, *arrays, report, flags)
        self._last = (report, flags)
        obs = self.frames.reshape(n, self.obs_dim).copy()
        return obs, report[O_REWARD], flags[F_TERMINATED], flags[F_TRUNCATED]

    def _kernel_arrays(self, actions: NDArray) -> tuple[NDArray, ...]:
        """The arguments of the step kernels, in their order (the arrays are read anew: the
        tables and the localisation noise grow by replacement)."""
        t = self.tables
        return (
            self.icfg, self.cfg, self.weight_vector, self.plant_params, self.state, self.robot,
            self.ints, self.pending, self.prev_action, self.fix_noise, t.ref, t.coef, t.meta,
            t.counts, t.boxes, actions, self.frames, self.terms, self._scratch,
        )  # fmt: skip

    def step_single(self, action: NDArray) -> tuple[NDArray[np.float32], float, bool, bool]:
        """:meth:`step` of a batch of one, ``action`` ``(1, n)``: ``(obs, reward, terminated,
        truncated)`` with the observation ``(obs_dim,)`` and plain Python scalars."""
        if self.ints[0, I_DONE]:
            raise RuntimeError("step() on a finished episode; reset it first")
        report, flags = self._report, self._flags
        step_robots: Callable[..., None] = kernels.step_robots  # a compiled dispatcher
        step_robots(0, 1, *self._kernel_arrays(action), report, flags)
        self._last = (report, flags)
        return (
            self.frames[0].reshape(self.obs_dim).copy(),
            report.item(O_REWARD),
            flags.item(F_TERMINATED),
            flags.item(F_TRUNCATED),
        )

    # ------------------------------------------------------------------ observation, reports
    def observe(self) -> NDArray[np.float32]:
        """The observation ``(N, obs_dim)`` of every robot: the current frame (layout: env
        docstring) followed by the ``history`` frames before it, most recent first, as stored
        by the last :meth:`step` or :meth:`reset`; observing does not move them on."""
        return self.frames.reshape(-1, self.obs_dim).copy()

    def episode_metrics(self, mask: NDArray[np.bool_] | None = None) -> dict[str, NDArray]:
        """Metrics of every robot's episode so far (:data:`robotino_gym.metrics.METRIC_UNITS`),
        each ``(N,)``; with ``mask`` only those robots' are computed (the others are 0)."""
        return self._metrics(np.arange(self.n) if mask is None else np.flatnonzero(mask))

    def _metrics(self, idx: NDArray[np.intp]) -> dict[str, NDArray]:
        """:meth:`episode_metrics` of the robots ``idx``."""
        values = np.zeros((len(METRIC_UNITS), self.n))
        kernels.episode_metrics(
            idx, self.config.dt, self.state, self.robot, self.ints, self.tables.meta, values
        )
        return dict(zip(METRIC_UNITS, values, strict=True))

    def status(self) -> dict[str, NDArray]:
        """Every robot's ``tracking_error`` and ``path_deviation`` [m] (float64), ``collision``
        and ``success`` (bool) after its last step or reset, each ``(N,)``: rows of the last
        step's report or, after a reset, of a new report read from the state
        (:func:`kernels.report_robots`)."""
        if self._last is None:
            report = np.empty((kernels.REPORT_SIZE, self.n))
            flags = np.empty((kernels.FLAG_SIZE, self.n), dtype=bool)
            kernels.report_robots(self.robot, self.ints, report, flags)
            self._last = (report, flags)
        report, flags = self._last
        return {
            "tracking_error": report[O_TRACKING],
            "path_deviation": report[O_DEVIATION],
            "collision": flags[F_COLLISION],
            "success": flags[F_SUCCESS],
        }

    def info(self, i: int) -> dict[str, Any]:
        """The ``info`` dict of robot ``i`` (single-env style).

        Keys: ``task`` (name), ``time`` and ``reference_time`` [s], ``pose``,
        ``pose_estimate`` (the pose the controller sees) and ``pose_reference``,
        ``tracking_error`` and ``path_deviation`` [m], ``arc_length`` [m], ``collision``,
        ``is_success``, ``clean`` (the episode runs without disturbances: drawn with
        probability ``clean_fraction``, or always when there are none) and ``reward_terms``.
        """
        robot, ints = self.robot[i], self.ints[i].tolist()
        values = robot.tolist()
        episode = self.tables.episodes[ints[I_ROW]]
        pose = self.state[i, :3].copy()
        ref = robot[R_REF : R_REF + 3].copy()
        return {
            "task": episode.name if episode is not None else "",
            "time": ints[I_STEPS] * self.config.dt,
            "reference_time": values[R_TAU],
            "pose": pose,
            "pose_estimate": robot[R_EST : R_EST + 3].copy() if self.uses_odometry else pose.copy(),
            "pose_reference": ref,
            "tracking_error": values[R_TRACKING],
            "path_deviation": values[R_DEV],
            "arc_length": values[R_S_TRUE],
            "collision": bool(ints[I_COLLISION]),
            "is_success": not math.isnan(values[R_ARRIVAL]),
            "clean": bool(ints[I_CLEAN]),
            "reward_terms": dict(zip(self.term_names, self.terms[i].tolist(), strict=True)),
        }


__all__ = ["KINDS", "BatchCore"]
