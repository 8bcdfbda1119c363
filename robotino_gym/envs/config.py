"""Configuration of the Robotino environments: one dataclass, validated at construction."""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotino_gym.control.cascade import THESIS_K_P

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
    ``ValueError`` that lists the allowed values.
    """

    plant: str = "first_order"
    """Plant model: ``"kinematic"``, ``"first_order"`` (identified response) or ``"motor"``."""
    dt: float = 0.02
    """Control period [s], 0.001 to 0.1; the thesis' controller runs at 0.02 s."""
    inner_rate: float = 900.0
    """Rate of the motor plant's inner wheel-speed loop and integration [Hz] (EA05 firmware)."""
    tasks: Any = "llsf"
    """``"llsf"`` (random A*-planned transport tasks), ``"examples"``, ``"thesis"``,
    ``"validation"`` (planned tasks from a fixed seed, for model selection), a path to a track
    file, or a list of tracks (:class:`~robotino_gym.field.Track` or mappings)."""
    randomize_facings: bool = True
    """For ``tasks="llsf"``: draw the machines' facing directions at random (multiples of 90°)."""
    layout_episodes: int = 10
    """For ``tasks="llsf"`` with random facings: episodes driven on one layout before a new one
    is drawn (the league redraws facings per match, and a robot drives many tasks per match; a
    new layout costs about 10 ms of planning-graph set-up). A seeded reset always draws anew."""
    clearance: float = 0.05
    """For ``tasks="llsf"``: extra clearance of planned paths beyond the robot radius [m]."""
    v_max: Any = None
    """Maximum path speed [m/s], a number or a ``(low, high)`` range drawn per episode;
    ``None``: the track's own (0.5 m/s for planned LLSF tasks, the thesis' setting)."""
    a_max: Any = None
    """Maximum path acceleration [m/s^2], number or range; ``None``: the track's own (0.35)."""
    profile: str = "sinoid"
    """Velocity profile: ``"sinoid"`` (thesis), ``"ramp"`` or ``"curvature"``."""
    a_lat_max: float | None = None
    """Lateral-acceleration limit of the ``"curvature"`` profile [m/s^2], 0.001 to 20;
    ``None``: the profile's default (0.5). Only valid with ``profile="curvature"``."""
    reparam: str = "exact"
    """Arc-length re-parametrisation of the spline: ``"exact"`` or ``"thesis"``."""
    action: str = "twist"
    """``"twist"``, ``"wheel_speed"``, ``"voltage"`` (motor plant only) or ``"residual"``."""
    residual_scale: float = 0.2
    """Bound of the residual correction as a fraction of the speed limits (residual action)."""
    k_p: float = THESIS_K_P
    """Gain of the cascade controller behind the residual action [1/s]."""
    time_warp: float = 0.5
    """PathFollowing residual action: the reference clock runs at ``1 + time_warp * a[3]``."""
    preview_points: int = 5
    """Number of upcoming reference points in the observation."""
    preview_time: float = 0.2
    """Spacing of the preview points in time [s] (SplineTracking)."""
    preview_distance: float = 0.1
    """Spacing of the preview points in arc length [m] (PathFollowing)."""
    history: int = 0
    """Previous observations appended to the current one, 0 to 16 (frame stacking): with
    ``history=k`` the observation is the current one followed by the ``k`` before it, most
    recent first, ``k + 1`` times as long; at a reset the past slots hold the reset
    observation. 0 (default): the current observation only."""
    disturbances: str = "none"
    """Disturbance preset, ``"none"`` or ``"realistic"``; items can be overridden one by one."""
    param_spread: float | None = None
    battery_voltage: Any = None
    wheel_slip: bool | None = None
    odometry_scale_error: float | None = None
    encoder_quantisation: bool | None = None
    localisation_noise: Any = None
    latency_steps: int | None = None
    clean_fraction: float = 0.0
    """Probability, 0 to 1, that an episode is *clean*: run exactly as with
    ``disturbances="none"`` (nominal plant, true pose and twist observed, no latency, no wheel
    slip) instead of with the disturbances configured above. Drawn per robot and episode at
    reset (``info["clean"]``). For training agents that work with and without disturbances,
    e.g. ``disturbances="realistic", clean_fraction=0.5``. 0 (default): every episode has the
    configured disturbances; without disturbances it has no effect. Not available together
    with ``plant="motor"`` and ``wheel_slip`` (the slip model is a setting of the plant, shared
    by a batch): a ``ValueError`` asks for ``wheel_slip=False`` or another plant."""
    max_deviation: float = 0.25
    """Path deviation that ends the episode as a failure [m]."""
    goal_tolerance: float = 0.01
    """Distance to the goal for success [m]."""
    rest_speed: float = 0.005
    """Speed below which the robot counts as at rest [m/s] (yaw rate: 10x that in rad/s)."""
    start_noise: float = 0.0
    """Std of the random offset of the start pose from the reference start [m] (and [rad])."""
    time_limit_factor: float = 1.5
    """Truncation after ``time_limit_factor * planned_time + settle_time``."""
    settle_time: float = 3.0
    """Extra time allowed after the planned transport time [s]."""
    reward: str = "bounded"
    """Reward scheme: ``"bounded"`` (the v1 envs: per-step terms in [0, 1], success completes the
    episode's earnings) or ``"cost"`` (the v0 envs: costs, with the ``forfeit`` term)."""
    reward_weights: Mapping[str, float] | None = None
    """Weights of the reward terms (missing names keep the env's defaults)."""
    render_mode: str | None = None
    """``None``, ``"human"`` or ``"rgb_array"``."""

    def __post_init__(self) -> None:
        _one_of("plant", self.plant, PLANTS)
        _one_of("action", self.action, ACTIONS)
        _one_of("profile", self.profile, PROFILES)
        _one_of("reparam", self.reparam, ("exact", "thesis"))
        _one_of("disturbances", self.disturbances, DISTURBANCE_PRESETS)
        _one_of("reward", self.reward, REWARDS)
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
            _range_or_number("v_max", self.v_max, 1e-3, 1.0)
        if self.a_max is not None:
            _range_or_number("a_max", self.a_max, 1e-3, 5.0)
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
                raise ValueError(
                    f"tasks must be one of {list(TASK_SOURCES)}, a path to a track file or a "
                    f"list of tracks; got {t!r} (no such file)"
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
        """Build a config from keyword arguments, rejecting unknown names."""
        allowed = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(kwargs) - set(allowed))
        if unknown:
            raise ValueError(f"unknown config fields {unknown}; allowed: {allowed}")
        return cls(**kwargs)


def resolve_disturbances(config: EnvConfig) -> Disturbances:
    """The preset named by ``config.disturbances`` with the config's per-item overrides."""
    base = REALISTIC if config.disturbances == "realistic" else NONE
    changes: dict[str, Any] = {}
    for name in DISTURBANCE_ITEMS:
        value = getattr(config, name)
        if value is not None:
            changes[name] = value
    d = dataclasses.replace(base, **changes)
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
