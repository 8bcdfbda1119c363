"""Configuration of the Robotino environments: one dataclass, validated at construction."""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotino_gym.control.cascade import THESIS_K_P
from robotino_gym.field.tracks import A_MAX_RANGE, V_MAX_RANGE

PLANTS = ("kinematic", "first_order", "motor")
ACTIONS = ("twist", "wheel_speed", "voltage", "residual")
#: Every valid (plant, action) pair: the voltage action drives the motor plant only.
MODES = tuple((p, a) for p in PLANTS for a in ACTIONS if a != "voltage" or p == "motor")
PROFILES = ("sinoid", "ramp", "curvature")
TASK_SOURCES = ("llsf", "examples", "thesis", "validation")
DISTURBANCE_PRESETS = ("none", "realistic")
RENDER_MODES = ("human", "rgb_array")
#: Reward schemes: ``"cost"`` (v0: unbounded costs, failing charged by the forfeit term) and
#: ``"bounded"`` (v1: every step earns between 0 and its weights' sum, success completes it).
REWARDS = ("cost", "bounded")
#: What PathFollowing's bounded reward follows (``EnvConfig.path_reward``).
PATH_REWARDS = ("reference", "path")

#: Default reward weights; every term is reported in ``info["reward_terms"]``.
DEFAULT_REWARD_WEIGHTS: dict[str, float] = {
    "tracking": 1.0,
    "heading": 0.2,
    "action_rate": 0.05,
    "progress": 0.0,
    "time": 0.0,
    "success": 10.0,
    "failure": 10.0,
    "forfeit": 1.0,
}
#: PathFollowing's defaults. The progress term sums to its weight on every successful episode,
#: whatever the speed; what it changes is *when* it is paid, which is what a discounted return
#: (gamma 0.99, a horizon of about 2 s) sees. At 100 the baseline driven with its reference
#: clock at 1.5 has a higher discounted return than at 1.0; at 20 it had a lower one, because
#: the larger tracking cost of the faster clock outweighed the earlier progress.
PATH_FOLLOWING_REWARD_WEIGHTS: dict[str, float] = {
    **DEFAULT_REWARD_WEIGHTS,
    "progress": 100.0,
    "time": 1.0,
}
#: Default weights of the bounded reward (``reward="bounded"``), SplineTracking. A step earns at
#: most 1.7; ``completion`` pays that for every step left when the episode succeeds.
BOUNDED_REWARD_WEIGHTS: dict[str, float] = {
    "tracking": 0.5,
    "precision": 0.5,
    "heading": 0.4,
    "rest": 0.2,
    "smoothness": 0.1,
    "progress": 0.0,
    "completion": 1.0,
}


def default_reward_weights(reward: str, kind: str) -> dict[str, float]:
    """The default weights of reward scheme ``reward`` for task ``kind`` (tracking or path).

    The bounded scheme has one set for both tasks: PathFollowing pays its per-step terms by the
    path covered (see the env docstring) and ``completion`` pays for the time saved."""
    if reward == "bounded":
        return dict(BOUNDED_REWARD_WEIGHTS)
    return dict(PATH_FOLLOWING_REWARD_WEIGHTS if kind == "path" else DEFAULT_REWARD_WEIGHTS)


@dataclass(frozen=True)
class Disturbances:
    """Resolved disturbance switches (see :func:`resolve_disturbances`).

    Attributes
    ----------
    param_spread:
        Relative half-width of the uniform randomisation of mass, inertia and motor constants
        (motor plant) or of the identified T and k per axis (first-order plant); 0 switches it off.
    battery_voltage:
        ``(low, high)`` range of the battery voltage drawn per episode [V], or ``None`` for the
        nominal 24 V (motor plant only).
    wheel_slip:
        Wheel slip above the traction limit (motor plant), and for the other plants a per-wheel
        calibration error of the odometry (effective wheel radius off by up to
        ``odometry_scale_error``) so that the estimate drifts.
    odometry_scale_error:
        Relative half-width of the per-wheel effective radius error seen by the odometry.
    encoder_quantisation:
        Odometry from encoder increments (2000 per motor revolution) instead of exact angles.
    localisation_noise:
        Absolute position fixes (laser-like localisation): ``(rate [Hz], noise std [m],
        noise std [rad], blend)``; each fix moves the estimate the fraction ``blend`` (0 to 1)
        of the way to the fix (1: the estimate is replaced). ``None`` switches them off.
    latency_steps:
        Actuation latency in control periods (0: the command acts in the step it is given).
    """

    param_spread: float = 0.0
    battery_voltage: tuple[float, float] | None = None
    wheel_slip: bool = False
    odometry_scale_error: float = 0.0
    encoder_quantisation: bool = False
    localisation_noise: tuple[float, float, float, float] | None = None
    latency_steps: int = 0

    @property
    def uses_odometry(self) -> bool:
        """Whether the controller sees an odometry estimate rather than the true pose."""
        return (
            self.wheel_slip
            or self.encoder_quantisation
            or self.odometry_scale_error > 0
            or self.localisation_noise is not None
        )


REALISTIC = Disturbances(
    param_spread=0.1,
    battery_voltage=(22.5, 24.0),  # [V], motors stop below 22.5 V (REC controld2.conf)
    wheel_slip=True,
    # calibrated odometry: wheel radius known to 0.2 % (a 1 % error drifts 0.1 m over a few m)
    odometry_scale_error=0.002,
    encoder_quantisation=True,
    # a laser scan matcher at 10 Hz with 5 mm / 0.01 rad noise, fused by a complementary
    # filter (blend 0.1) rather than by resetting the estimate to each noisy fix
    localisation_noise=(10.0, 0.005, 0.01, 0.1),
    latency_steps=1,  # one control period of WLAN/driver delay
)
NONE = Disturbances()

DISTURBANCE_ITEMS = tuple(f.name for f in dataclasses.fields(Disturbances))


@dataclass(frozen=True)
class EnvConfig:
    """Every setting of the Robotino environments, with defaults.

    All fields can be passed to ``gym.make(id, **kwargs)``; ``gym.make(id, config=EnvConfig(...))``
    works too. Values are checked here, so a bad setting fails at construction with a
    ``ValueError`` that names the field and the allowed values or range; a misspelt name gets
    the closest field suggested. Ranges below are inclusive.

    Parameters
    ----------
    plant : str, default "first_order"
        Plant model: ``"kinematic"`` (the command acts at once), ``"first_order"`` (the
        identified response of the robot's speed controller, k / (1 + T s), T = 0.05 s, k = 0.9)
        or ``"motor"`` (rigid body and DC motors with the inner wheel-speed loop).
    dt : float, default 0.02
        Control period [s], in [0.001, 0.1]; the thesis' controller runs at 0.02 s. Rendering
        follows it: ``metadata["render_fps"]`` is ``1 / dt``.
    inner_rate : float, default 900.0
        Rate of the motor plant's inner wheel-speed loop and integration [Hz], in [100.0,
        20000.0] (the EA05 firmware's 900 Hz).
    tasks : str, path or list, default "llsf"
        ``"llsf"`` (random transport tasks planned on a visibility graph), ``"examples"``,
        ``"thesis"``, ``"validation"`` (10 planned tasks from a fixed seed, for model
        selection), the path of a track file, or a non-empty list of tracks
        (:class:`~robotino_gym.field.Track` or mappings with ``name``, ``waypoints``, ``v_max``,
        ``a_max``). Every track is checked against the walls and machines at construction.
    randomize_facings : bool, default True
        For ``tasks="llsf"``: draw the machines' facing directions at random (multiples of 90°).
    layout_episodes : int, default 10
        For ``tasks="llsf"`` with random facings: episodes driven on one layout before a new one
        is drawn, in [1, 1000000] (the league redraws facings per match, and a robot drives
        many tasks per match; a new layout costs about 10 ms of planning-graph set-up). A seeded
        reset always draws anew.
    clearance : float, default 0.05
        For ``tasks="llsf"``: extra clearance of planned paths beyond the robot radius [m], in
        [0.0, 0.5].
    v_max : float, (low, high) or None, default None
        Peak path speed of the velocity profile [m/s], in [0.001, 1.0] (the range of a track
        file's ``v_max``), a number or a ``(low, high)`` range drawn per episode; ``None``: the
        track's own (0.5 m/s for planned LLSF tasks, the thesis' setting).
    a_max : float, (low, high) or None, default None
        Peak path acceleration [m/s^2], in [0.001, 5.0] (as a track file's ``a_max``), a number
        or a range; ``None``: the track's own (0.35 m/s^2 for planned tasks).
    profile : str, default "sinoid"
        Velocity profile: ``"sinoid"`` (the thesis'), ``"ramp"`` or ``"curvature"`` (also bounds
        lateral acceleration, wheel speeds and yaw rate; the transport time stays exact).
    a_lat_max : float or None, default None
        Lateral-acceleration limit of the ``"curvature"`` profile [m/s^2], in [0.001, 20.0];
        ``None``: the profile's default (0.5). Only valid with ``profile="curvature"``.
    reparam : str, default "exact"
        Arc-length re-parametrisation of the spline: ``"exact"`` or ``"thesis"`` (the thesis'
        approximation).
    action : str, default "twist"
        ``"twist"`` (body-twist set-point), ``"wheel_speed"``, ``"voltage"`` (``plant="motor"``
        only) or ``"residual"`` (a bounded correction of the cascade controller; zero action is
        the baseline). The env docstring's Action Space gives the scales.
    residual_scale : float, default 0.2
        Bound of the residual correction as a fraction of the robot's speed limits, in [1e-06,
        1.0] (``action="residual"``).
    k_p : float, default 8.0
        Gain of the cascade controller behind the residual action [1/s], in [1e-06, 100.0]
        (the thesis' tuned value 8).
    time_warp : float, default 0.5
        PathFollowing with ``action="residual"``: the reference clock runs at
        ``1 + time_warp * a[3]``; in [0.0, 1.0].
    preview_points : int, default 5
        Number of upcoming reference points in the observation, in [0, 50].
    preview_time : float, default 0.2
        Spacing of the preview points in time [s], in [0.001, 10.0] (SplineTracking).
    preview_distance : float, default 0.1
        Spacing of the preview points in arc length [m], in [0.001, 10.0] (PathFollowing).
    history : int, default 0
        Previous observations appended to the current one (frame stacking), in [0, 16]: with
        ``history=k`` the observation is the current one followed by the ``k`` before it, most
        recent first, ``k + 1`` times as long; at a reset the past slots hold the reset
        observation. 0: the current observation only.
    disturbances : str, default "none"
        Disturbance preset, ``"none"`` or ``"realistic"``; the seven items below override it one
        by one (``None``: the preset's value; :class:`Disturbances` describes each).
    param_spread : float or None, default None
        Relative half-width of the per-episode randomisation of the plant's parameters, in
        [0.0, 0.5] (realistic: 0.1).
    battery_voltage : float, (low, high), False or None, default None
        Battery voltage drawn per episode [V], in [18.0, 24.0], a number or a range (realistic:
        22.5 to 24); ``False``: the nominal 24 V. Motor plant only.
    wheel_slip : bool or None, default None
        Wheel slip above the traction limit (motor plant; the other plants get a drifting
        odometry instead). Realistic: True.
    odometry_scale_error : float or None, default None
        Relative half-width of the per-wheel effective radius error seen by the odometry, in
        [0.0, 0.2] (realistic: 0.002).
    encoder_quantisation : bool or None, default None
        Odometry from encoder increments (2000 per motor revolution) instead of exact angles.
        Realistic: True.
    localisation_noise : tuple, bool or None, default None
        Laser-like absolute position fixes ``(rate [Hz], std [m], std [rad][, blend])``: rate
        in [0.01, 1000.0], the standard deviations in [0.0, 1.0], blend (the fraction of the way
        each fix moves the estimate) in [1e-06, 1.0], default 1; ``True``: the realistic
        ``(10, 0.005, 0.01, 0.1)``; ``False``: no fixes.
    latency_steps : int or None, default None
        Actuation latency in control periods, in [0, 10] (realistic: 1).
    clean_fraction : float, default 0.0
        Probability, in [0.0, 1.0], that an episode is *clean*: run exactly as with
        ``disturbances="none"`` (nominal plant, true pose and twist observed, no latency, no
        wheel slip) instead of with the disturbances configured above. Drawn per robot and
        episode at reset (``info["clean"]``). For training agents that work with and without
        disturbances, e.g. ``disturbances="realistic", clean_fraction=0.5``. 0: every episode
        has the configured disturbances; without disturbances it has no effect. Not available
        together with ``plant="motor"`` and ``wheel_slip`` (the slip model is a setting of the
        plant, shared by a batch).
    max_deviation : float, default 0.25
        Path deviation that ends the episode as a failure [m], in [0.001, 10.0].
    goal_tolerance : float, default 0.01
        Distance to the goal for success [m], in [0.0001, 1.0].
    rest_speed : float, default 0.005
        Speed below which the robot counts as at rest [m/s], in [1e-05, 1.0] (yaw rate: 10
        times that in rad/s).
    start_noise : float, default 0.0
        Standard deviation of the random offset of the start pose from the reference start
        [m] (and [rad] for the heading), in [0.0, 1.0].
    time_limit_factor : float, default 1.5
        Truncation after ``time_limit_factor * planned_time + settle_time``, in [1.0, 100.0].
    settle_time : float, default 3.0
        Extra time allowed after the planned transport time [s], in [0.0, 600.0].
    reward : str, default "bounded"
        Reward scheme: ``"bounded"`` (the v1 envs: per-step terms in [0, 1], success completes
        the episode's earnings) or ``"cost"`` (the v0 envs: costs, with the ``forfeit`` term).
    path_reward : str, default "reference"
        What PathFollowing's bounded reward measures against: ``"reference"`` (v1): its
        ``heading`` term the heading of the time-indexed reference, and its pace floor the
        reference clock (which the residual action's ``a[3]`` can slow); ``"path"``: the path's
        heading at the robot's projection on it, and the time since the start. Only with
        ``reward="bounded"`` and PathFollowing (SplineTracking's reference is its target).
    reward_weights : mapping or None, default None
        Weights of the reward terms by name, finite numbers (names missing keep the scheme's
        defaults; an unknown name is refused). The env docstring's Rewards lists the terms.
    render_mode : str or None, default None
        ``None``, ``"rgb_array"`` (``render()`` returns a 480 x 480 x 3 ``uint8`` frame) or
        ``"human"`` (a matplotlib window paced at ``render_fps``).
    """

    plant: str = "first_order"
    dt: float = 0.02
    inner_rate: float = 900.0
    tasks: Any = "llsf"
    randomize_facings: bool = True
    layout_episodes: int = 10
    clearance: float = 0.05
    v_max: Any = None
    a_max: Any = None
    profile: str = "sinoid"
    a_lat_max: float | None = None
    reparam: str = "exact"
    action: str = "twist"
    residual_scale: float = 0.2
    k_p: float = THESIS_K_P
    time_warp: float = 0.5
    preview_points: int = 5
    preview_time: float = 0.2
    preview_distance: float = 0.1
    history: int = 0
    disturbances: str = "none"
    param_spread: float | None = None
    battery_voltage: Any = None
    wheel_slip: bool | None = None
    odometry_scale_error: float | None = None
    encoder_quantisation: bool | None = None
    localisation_noise: Any = None
    latency_steps: int | None = None
    clean_fraction: float = 0.0
    max_deviation: float = 0.25
    goal_tolerance: float = 0.01
    rest_speed: float = 0.005
    start_noise: float = 0.0
    time_limit_factor: float = 1.5
    settle_time: float = 3.0
    reward: str = "bounded"
    path_reward: str = "reference"
    reward_weights: Mapping[str, float] | None = None
    render_mode: str | None = None

    def __post_init__(self) -> None:
        _one_of("plant", self.plant, PLANTS)
        _one_of("action", self.action, ACTIONS)
        _one_of("profile", self.profile, PROFILES)
        _one_of("reparam", self.reparam, ("exact", "thesis"))
        _one_of("disturbances", self.disturbances, DISTURBANCE_PRESETS)
        _one_of("reward", self.reward, REWARDS)
        _one_of("path_reward", self.path_reward, PATH_REWARDS)
        if self.path_reward != "reference" and self.reward != "bounded":
            raise ValueError(
                f"path_reward={self.path_reward!r} is a setting of reward='bounded', got "
                f"reward={self.reward!r}; leave path_reward 'reference' or use reward='bounded'"
            )
        if self.render_mode is not None:
            _one_of("render_mode", self.render_mode, RENDER_MODES)
        if (self.plant, self.action) not in MODES:
            raise ValueError(
                f"action='voltage' needs plant='motor', got plant={self.plant!r}; "
                f"allowed plants for voltage: ['motor']"
            )
        _in_range("dt", self.dt, 0.001, 0.1)
        _in_range("inner_rate", self.inner_rate, 100.0, 20000.0)
        _in_range("residual_scale", self.residual_scale, 1e-6, 1.0)
        _in_range("k_p", self.k_p, 1e-6, 100.0)
        _in_range("time_warp", self.time_warp, 0.0, 1.0)
        _in_range("clearance", self.clearance, 0.0, 0.5)
        if not _is_int(self.layout_episodes) or not 1 <= self.layout_episodes <= 10**6:
            raise ValueError(
                f"layout_episodes must be an int in [1, 1000000], got {self.layout_episodes!r}"
            )
        if not _is_int(self.preview_points) or not 0 <= self.preview_points <= 50:
            raise ValueError(
                f"preview_points must be an int in [0, 50], got {self.preview_points!r}"
            )
        if not _is_int(self.history) or not 0 <= self.history <= 16:
            raise ValueError(f"history must be an int in [0, 16], got {self.history!r}")
        _in_range("preview_time", self.preview_time, 1e-3, 10.0)
        _in_range("preview_distance", self.preview_distance, 1e-3, 10.0)
        if self.v_max is not None:
            _range_or_number("v_max", self.v_max, *V_MAX_RANGE)
        if self.a_max is not None:
            _range_or_number("a_max", self.a_max, *A_MAX_RANGE)
        if self.a_lat_max is not None:
            _in_range("a_lat_max", self.a_lat_max, 1e-3, 20.0)
            if self.profile != "curvature":
                raise ValueError(
                    f"a_lat_max is a setting of profile='curvature' only, got "
                    f"profile={self.profile!r}; leave a_lat_max None or use profile='curvature'"
                )
        _in_range("max_deviation", self.max_deviation, 1e-3, 10.0)
        _in_range("goal_tolerance", self.goal_tolerance, 1e-4, 1.0)
        _in_range("rest_speed", self.rest_speed, 1e-5, 1.0)
        _in_range("start_noise", self.start_noise, 0.0, 1.0)
        _in_range("time_limit_factor", self.time_limit_factor, 1.0, 100.0)
        _in_range("settle_time", self.settle_time, 0.0, 600.0)
        if self.reward_weights is not None:
            names = default_reward_weights(self.reward, "tracking")
            unknown = set(self.reward_weights) - set(names)
            if unknown:
                raise ValueError(
                    f"reward_weights has unknown terms {sorted(unknown)} for "
                    f"reward={self.reward!r}; allowed: {sorted(names)}"
                )
            for k, w in self.reward_weights.items():
                if not (_is_number(w) and math.isfinite(w)):
                    raise ValueError(f"reward_weights[{k!r}] must be finite, got {w!r}")
        _in_range("clean_fraction", self.clean_fraction, 0.0, 1.0)
        self._check_tasks()
        d = resolve_disturbances(self)  # validates the disturbance items
        if self.clean_fraction > 0 and self.plant == "motor" and d.wheel_slip:
            raise ValueError(
                f"clean_fraction={self.clean_fraction!r} cannot be combined with plant='motor' "
                "and wheel_slip=True (wheel slip is a setting of the motor plant, not per "
                "episode); set wheel_slip=False, clean_fraction=0 or another plant"
            )

    def _check_tasks(self) -> None:
        t = self.tasks
        if isinstance(t, str):
            if t in TASK_SOURCES:
                return
            if not os.path.isfile(t):
                close = difflib.get_close_matches(t, list(TASK_SOURCES), n=1)
                hint = f"did you mean {close[0]!r}?" if close else "no such file"
                raise ValueError(
                    f"tasks must be one of {list(TASK_SOURCES)}, a path to a track file or a "
                    f"list of tracks; got {t!r} ({hint})"
                )
        elif isinstance(t, os.PathLike):
            if not os.path.isfile(t):
                raise ValueError(f"tasks: no track file at {os.fspath(t)!r}")
        elif not isinstance(t, Sequence) or len(t) == 0:
            raise ValueError(
                f"tasks must be one of {list(TASK_SOURCES)}, a path to a track file or a "
                f"non-empty list of tracks; got {t!r}"
            )

    @property
    def resolved_disturbances(self) -> Disturbances:
        """The disturbance preset with this config's per-item overrides applied."""
        return resolve_disturbances(self)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        """Build a config from keyword arguments; an unknown name raises ``ValueError``
        suggesting the closest field."""
        _check_names(kwargs)
        return cls(**kwargs)

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with ``changes`` applied and validated (unknown names as in
        :meth:`from_kwargs`)."""
        _check_names(changes)
        return dataclasses.replace(self, **changes)


def _check_names(kwargs: Mapping[str, Any]) -> None:
    allowed = [f.name for f in dataclasses.fields(EnvConfig)]
    unknown = [k for k in kwargs if k not in allowed]
    if not unknown:
        return
    hints = []
    for name in unknown:
        close = difflib.get_close_matches(name, allowed, n=1)
        hints.append(f"{name!r} (did you mean {close[0]!r}?)" if close else repr(name))
    if all("did you mean" in h for h in hints):
        rest = "help(robotino_gym.envs.EnvConfig) describes every field"
    else:
        rest = f"the fields are {allowed}"
    noun = "field" if len(unknown) == 1 else "fields"
    raise ValueError(f"unknown config {noun} {', '.join(hints)}; {rest}")


def resolve_disturbances(config: EnvConfig) -> Disturbances:
    """The preset named by ``config.disturbances`` with the config's per-item overrides."""
    base = REALISTIC if config.disturbances == "realistic" else NONE
    changes: dict[str, Any] = {}
    for name in DISTURBANCE_ITEMS:
        value = getattr(config, name)
        if value is not None:
            changes[name] = value
    d: Any = dataclasses.replace(base, **changes)  # holds the raw overrides until checked below
    _in_range("param_spread", d.param_spread, 0.0, 0.5)
    _in_range("odometry_scale_error", d.odometry_scale_error, 0.0, 0.2)
    if not _is_int(d.latency_steps) or not 0 <= d.latency_steps <= 10:
        raise ValueError(f"latency_steps must be an int in [0, 10], got {d.latency_steps!r}")
    if d.battery_voltage is not None:
        if d.battery_voltage is False:
            d = dataclasses.replace(d, battery_voltage=None)
        else:
            _range_or_number("battery_voltage", d.battery_voltage, 18.0, 24.0)
            lo, hi = _as_range(d.battery_voltage)
            d = dataclasses.replace(d, battery_voltage=(lo, hi))
    if d.localisation_noise is not None:
        if d.localisation_noise is False:
            d = dataclasses.replace(d, localisation_noise=None)
        elif d.localisation_noise is True:
            d = dataclasses.replace(d, localisation_noise=REALISTIC.localisation_noise)
        else:
            try:
                values = [float(x) for x in d.localisation_noise]
                rate, sxy, sphi = values[:3]
                blend = values[3] if len(values) == 4 else 1.0
                if len(values) not in (3, 4):
                    raise ValueError
            except (TypeError, ValueError):
                raise ValueError(
                    "localisation_noise must be None/False, True or (rate_hz, std_m, std_rad"
                    f"[, blend]), got {d.localisation_noise!r}"
                ) from None
            _in_range("localisation_noise rate", rate, 0.01, 1000.0)
            _in_range("localisation_noise std_m", sxy, 0.0, 1.0)
            _in_range("localisation_noise std_rad", sphi, 0.0, 1.0)
            _in_range("localisation_noise blend", blend, 1e-6, 1.0)
            d = dataclasses.replace(d, localisation_noise=(rate, sxy, sphi, blend))
    for name in ("wheel_slip", "encoder_quantisation"):
        if not isinstance(getattr(d, name), bool):
            raise ValueError(f"{name} must be True or False, got {getattr(d, name)!r}")
    return d


def check_task_settings(config: EnvConfig, kind: str) -> None:
    """Refuse the settings of ``config`` that belong to the other task than ``kind``
    (``"tracking"``: SplineTracking, ``"path"``: PathFollowing), raising ``ValueError`` naming
    the field."""
    if kind != "path" and config.path_reward != "reference":
        raise ValueError(
            f"path_reward={config.path_reward!r} is a setting of PathFollowing; "
            "SplineTracking's reward follows its reference: leave path_reward 'reference'"
        )


def _one_of(name: str, value: Any, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _in_range(name: str, value: Any, low: float, high: float) -> None:
    ok = _is_number(value) and math.isfinite(value)
    if not (ok and low <= value <= high):
        raise ValueError(f"{name} must be a finite number in [{low}, {high}], got {value!r}")


def _as_range(value: Any) -> tuple[float, float]:
    if _is_number(value):
        return float(value), float(value)
    lo, hi = value
    return float(lo), float(hi)


def _range_or_number(name: str, value: Any, low: float, high: float) -> None:
    if _is_number(value):
        _in_range(name, value, low, high)
        return
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a number in [{low}, {high}] or a (low, high) pair, got {value!r}"
        ) from None
    _in_range(f"{name}[0]", lo, low, high)
    _in_range(f"{name}[1]", hi, low, high)
    if lo > hi:
        raise ValueError(f"{name} range must have low <= high, got {value!r}")
