"""Gymnasium environments: Robotino trajectory tracking and path following on the LLSF field."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from robotino_gym.envs import core
from robotino_gym.envs.batch import BatchCore
from robotino_gym.envs.config import RENDER_MODES, EnvConfig
from robotino_gym.envs.kernels import I_DONE
from robotino_gym.envs.tasks import Episode, TaskSource
from robotino_gym.model import RobotinoParams

_RESET_OPTIONS = ("track",)


class RobotinoEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Common machinery of :class:`SplineTrackingEnv` and :class:`PathFollowingEnv`.

    A batch of one robot of :class:`~robotino_gym.envs.batch.BatchCore`, so that the single and
    the vector environment share every line of the episode logic.
    """

    #: ``render_fps`` is the default config's ``1 / dt``; each instance's ``metadata`` carries
    #: its own config's (read by ``RecordVideo`` and the ``"human"`` window's pacing).
    metadata: dict[str, Any] = {  # noqa: RUF012 (gym.Env declares it so; instances replace it)
        "render_modes": list(RENDER_MODES),
        "render_fps": 1.0 / EnvConfig.dt,
    }
    kind: ClassVar[str] = "tracking"

    def __init__(self, config: EnvConfig | None = None, **kwargs: Any) -> None:
        if config is not None and kwargs:
            config = config.replace(**kwargs)
        elif config is None:
            config = EnvConfig.from_kwargs(**kwargs)
        self.config = config
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / config.dt}
        self.render_mode = config.render_mode
        self.core = BatchCore(config, self.kind, 1)
        self.action_dim = self.core.action_dim
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self.observation_space = spaces.Box(
            -core.OBS_BOUND, core.OBS_BOUND, (self.core.obs_dim,), np.float32
        )
        self._started = False
        self._trail: list[NDArray[np.float64]] = []
        self._renderer: Any = None

    @property
    def params(self) -> RobotinoParams:
        return self.core.params

    @property
    def scales(self) -> core.Scales:
        return self.core.scales

    @property
    def tasks(self) -> TaskSource:
        return self.core.tasks

    @property
    def episode(self) -> Episode | None:
        """The current episode: its name, field layout, path and reference (``None`` before
        the first reset)."""
        return self.core.tables.episodes[self.core.rows[0]] if self._started else None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"options must be a mapping (dict) or None, got {options!r}")
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - set(_RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; allowed: {list(_RESET_OPTIONS)}")
        if seed is not None or self.core.rngs[0] is not self.np_random:
            self.core.set_generators([self.np_random])
        self.core.reset(np.ones(1, dtype=bool), track=options.get("track"))
        self._started = True
        self._trail = [self.core.pose[0, :2].copy()]
        obs = self.core.observe()[0]
        info = self.core.info(0)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        c = self.core
        if c.ints[0, I_DONE]:
            raise gym.error.ResetNeeded("the episode has ended; call reset() before step()")
        a = core.check_action(action, (self.action_dim,)).reshape(1, -1)
        obs, reward, terminated, truncated = c.step_single(a)
        info = c.info(0)
        if terminated or truncated:
            info["episode_metrics"] = self.episode_metrics()
        if self.render_mode is not None:
            self._trail.append(c.state[0, :2].copy())
            if self.render_mode == "human":
                self.render()
        return obs, reward, terminated, truncated, info

    def episode_metrics(self) -> dict[str, float]:
        """The current episode's metrics (see :mod:`robotino_gym.metrics`)."""
        return {k: float(v[0]) for k, v in self.core.episode_metrics().items()}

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

    def _render_frame(self) -> dict[str, Any]:
        c = self.core
        episode = self.episode
        assert episode is not None, "render() needs a reset() first"
        info = c.info(0)
        return {
            "field": episode.field,
            "path": episode.path,
            "pose": info["pose"],
            "reference": info["pose_reference"],
            "trail": np.array(self._trail),
            "time": info["time"],
            "tracking_error": info["tracking_error"],
            "path_deviation": info["path_deviation"],
            "radius": float(c.params.chassis_radius),
            "title": f"{type(self).__name__}: {info['task']}",
        }


_COMMON_DOC = """
    ## Action Space

    ``Box(-1, 1, (n,), float32)``, scaled inside the env; finite values outside [-1, 1] are
    clipped, NaN, inf or a wrong shape raise ``ValueError``. By ``action``:

    | action | n | meaning of ``a`` | scale |
    |---|---|---|---|
    | ``"twist"`` (default) | 3 | body twist set-point ``(u, v, w)`` for the robot's speed controller | 0.94 m/s, 0.94 m/s, 7.1 rad/s (nominal motor speed) |
    | ``"wheel_speed"`` | 3 | wheel surface speed set-points | the wheels' nominal speed |
    | ``"voltage"`` | 3 | motor voltages (``plant="motor"`` only) | 24 V |
    | ``"residual"`` | 3 (4 in PathFollowing) | correction added to the cascade controller's command (zero action = baseline); in PathFollowing ``a[3]`` sets the reference clock's rate ``1 + time_warp a[3]`` | ``residual_scale`` x robot limits |

    ## Observation Space

    ``Box(-10, 10, (27 + n,), float32)`` with the default ``preview_points=5`` (``12 + 3 K + n``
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

    With ``history=k > 0`` the observation is this vector followed by the ``k`` previous ones,
    most recent first (``k + 1`` times as long; at reset the past slots hold the reset one).

    ## Rewards

    ``r = sum_i w_i r_i`` over named terms, each reported in ``info["reward_terms"]``; the
    weights are ``reward_weights`` over the scheme's defaults. The reward uses true (not
    estimated) errors. ``e`` is the tracking error: to the time-indexed reference in
    SplineTracking, the path deviation in PathFollowing. ``e_phi`` is the heading error to the
    time-indexed reference in both tasks (in PathFollowing too: the reference's heading at the
    reference clock, not the path tangent at the robot's projection, which the observation
    gives as the path heading error); PathFollowing with ``path_reward="path"`` measures it
    against the path's heading at the robot's projection.

    ``reward="bounded"`` (v1, the default): every per-step term lies in [0, 1]
    (:func:`robotino_gym.envs.core.bounded_reward_terms`):

    | term | value | weight |
    |---|---|---|
    | ``tracking`` | ``1 - e / max_deviation`` | 0.5 |
    | ``precision`` | mean of ``exp(-e / 10 mm)`` and ``exp(-e / 2 mm)`` | 0.5 |
    | ``heading`` | mean of ``exp(-abs(e_phi) / 0.2 rad)`` and ``exp(-abs(e_phi) / 0.02 rad)`` | 0.4 |
    | ``rest`` | 1 until the end (SplineTracking: the reference has ended; PathFollowing: the robot is within ``goal_tolerance`` of the path's end), then ``exp(-speed / 0.01)`` (body twist in robot limits) | 0.2 |
    | ``smoothness`` | ``1 - mean((a - a_prev)^2) / 4`` | 0.1 |
    | ``progress`` | fraction of the path length gained | 0 |
    | ``completion`` | on success: the steps left until the time limit times 1.7, the largest step reward | 1 |

    A step thus earns 0 to 1.7: failing (which ends the episode) forfeits the rewards to come
    and never pays, and ``completion`` makes stopping at the goal pay at least as much as
    hovering until the time limit. In PathFollowing the per-step terms are paid by the path
    covered, not by the time spent: on the way, each is multiplied by ``h + p / 2`` with the pace
    ``p = min(delta s / (L dt / planned_time), 1)`` (1 at the planned mean speed or faster) and
    ``h = 1/2`` while the reference clock is within the planned time, 0 after it; once the robot
    has reached the end of the path they are paid in full. Driving slower than planned thus earns
    less, not more, waiting short of the goal after the planned time earns nothing, and
    ``completion`` pays for every step saved. (The residual action's ``a[3]`` sets the clock's
    rate: an agent that slows the clock keeps ``h = 1/2`` past the planned time, and one that
    stops it and waits still earns half of each step's terms until the time limit, less than
    arriving, which ``completion`` pays.) With ``path_reward="path"``, ``h = 1/2`` while the
    time since the start is within the planned time, whatever the clock.

    ``reward="cost"`` (v0): ``tracking = -e / 0.02 m``, ``heading = -abs(e_phi) / 0.05 rad``,
    ``action_rate = -mean((a - a_prev)^2)``, ``progress = delta s / L``, ``time = -dt /
    planned_time``, ``success = 1`` and ``failure = -1`` on the ending step, and ``forfeit``:
    on a failing step, minus the control steps left until the time limit times
    :func:`robotino_gym.envs.core.step_cost_bound`; defaults ``DEFAULT_REWARD_WEIGHTS`` and, for
    PathFollowing, ``PATH_FOLLOWING_REWARD_WEIGHTS`` (progress 100, time 1) in
    :mod:`robotino_gym.envs.config`.

    ## Starting State

    A task is drawn from ``self.np_random`` (``tasks``: a planned LLSF transport task between
    two random locations with random machine facings, or a track of a track source; reset option
    ``{"track": name_or_index}`` picks one), its spline, profile and reference are built, and the
    robot starts at rest at the reference start, offset by ``N(0, start_noise)`` per coordinate.
    With ``disturbances`` the plant's parameters are drawn per episode.

    ## Episode End

    Termination, on success or on failure:

    * success (``info["is_success"]``): {success};
    * failure: a collision of the robot disk with a wall or machine, or a path deviation beyond
      ``max_deviation``.

    Truncation: after ``time_limit_factor * planned_time + settle_time`` seconds. At the end
    ``info`` carries ``episode_metrics`` (see Info, below). Stepping a finished episode raises
    ``gymnasium.error.ResetNeeded``.

    ## Info

    ``reset()`` and every ``step()`` return an ``info`` dict with these keys (poses are
    ``(x [m], y [m], phi [rad])`` arrays in the field frame):

    | key | meaning |
    |---|---|
    | ``task`` | name of the episode's track, or ``"start->goal"`` of a planned LLSF task |
    | ``time`` | time since the start of the episode [s] |
    | ``reference_time`` | the reference clock [s]: ``time`` (or, for PathFollowing's residual action, warped by ``a[3]``), held at the planned transport time once the reference has ended |
    | ``pose`` | true pose of the robot |
    | ``pose_estimate`` | the pose the controller sees (the odometry estimate with disturbances, else ``pose``) |
    | ``pose_reference`` | the time-indexed reference pose |
    | ``tracking_error`` | true distance to the reference position [m] |
    | ``path_deviation`` | true distance to the nearest point of the path [m] |
    | ``arc_length`` | arc length of the robot's true position projected on the path [m] |
    | ``collision`` | the robot disk touches a wall or machine |
    | ``is_success`` | the episode has ended in success |
    | ``clean`` | the episode runs without disturbances (drawn with probability ``clean_fraction``, or always when there are none) |
    | ``reward_terms`` | dict of every reward term's value in this step, before weighting |
    | ``episode_metrics`` | only on the step that ends the episode (terminated or truncated): dict of the episode's metrics, :data:`robotino_gym.metrics.METRIC_UNITS` (``mse_path_mm2``, ``rms_path_error_mm``, ``max_path_error_mm``, ``goal_error_mm``, ``rms_tracking_error_mm``, ``max_tracking_error_mm``, ``rms_heading_error_deg``, ``transport_time_s``, ``planned_time_s``, ``success``, ``collision``) |

    ## Rendering

    ``render_mode`` (``metadata["render_modes"]``): ``"rgb_array"``, where ``render()``
    returns a 480 x 480 x 3 ``uint8`` frame of the field, the path, the robot and its trail, or
    ``"human"``, which draws the same into a matplotlib window on every reset and step. Either
    way ``metadata["render_fps"]`` is ``1 / dt`` (50 at the default 0.02 s), so that a video
    recorded with ``gymnasium.wrappers.RecordVideo`` plays in real time.

    ## Arguments

    Every field of :class:`robotino_gym.envs.EnvConfig` as a keyword of ``gym.make``, or
    ``config=EnvConfig(...)``; ``help(EnvConfig)`` gives each one's meaning, unit and range.
    Bad values raise ``ValueError`` naming the field and the allowed values.

    ## Version History

    * v1: the bounded reward (``reward="bounded"``). With v0's costs a plain agent
      (``action="twist"``) did not learn the task: 2 M steps of PPO gave success 0.59 and
      53 mm RMS path deviation on SplineTracking (realistic), success 0 on PathFollowing. Its
      failing steps cost about -50,000 against -0.3 for a normal one, so rare failures
      dominated the value targets, and agents that ended close to the goal never came to
      rest. Each v1 design choice, measured with plain PPO (256 robots, 12 M steps, seed 0):
      a term rewarding the reference's twist held the agent at the speed controller's lag
      (98 mm behind the reference), so rest is asked for only once the reference has ended;
      PathFollowing's terms paid per step rewarded driving slowly (success 0), paid by the
      pace alone they gave no signal early on (30 mm RMS after 7 M steps, success 0), and with
      half of them paid within the planned time and all of them at the end of the path the
      agent stops at the goal (success 1.00). With v1, plain PPO agents succeed on every
      comparison and held-out episode and track within millimetres (README, Results). The
      task, observation and action are v0's; ``history`` and ``clean_fraction`` are new
      options whose defaults change nothing. Known in v1 and kept, so that its agents' training
      rewards stay reproducible (a later version would change them): PathFollowing's heading
      term compares with the time-indexed reference's heading rather than the path tangent,
      and its ``h`` follows the reference clock, which the residual action can slow, rather
      than the time since the start. ``path_reward="path"`` gives both corrections as an
      option; its default ``"reference"`` keeps v1's reward.
    * v0: the cost reward; the ``forfeit`` term and PathFollowing's progress weight of 100
      (from 20) were added before the first release. Kept so that agents trained on it run
      unchanged (``gym.make`` warns that v1 exists).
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
        "{success}",
        "the reference has ended and the robot is\n      within ``goal_tolerance`` of the "
        "goal and at rest, its speed below ``rest_speed``",
    )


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
        "{success}",
        "the robot has reached the end of the path\n      and is within ``goal_tolerance`` "
        "of the goal and at rest, whenever that is",
    )
    kind: ClassVar[str] = "path"
