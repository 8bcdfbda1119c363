"""Hostile use of both environment ids and the native batch env.

Actions of other types and shapes, NaN and inf, stepping out of order, odd reset options and
seeds, and extreme but valid configurations (dt 0.001 and 0.1 s, v_max at the robot's limit with
a high a_max, every plant and action mode, a 5 cm track and a 10^4-waypoint track, no preview
points, a tiny max_deviation). Each must end in a clear error or in correct behaviour; where it
does not yet, the test is marked ``xfail(strict=True)`` with the observed behaviour.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

import robotino_gym
from baselines.policy import CascadePolicy
from robotino_gym.envs import PathFollowingEnv, SplineTrackingEnv
from robotino_gym.envs.config import MODES
from robotino_gym.envs.core import OBS_BOUND

IDS = robotino_gym.ENV_IDS
CLASSES = {i: SplineTrackingEnv if "SplineTracking" in i else PathFollowingEnv for i in IDS}
SHORT = {"name": "short", "waypoints": [[0.6, 1.12], [1.2, 1.05], [1.6, 1.2]], "v_max": 0.5,
         "a_max": 0.35}  # fmt: skip
TINY = {"name": "tiny", "waypoints": [[1.0, 1.0], [1.05, 1.0]], "v_max": 0.5, "a_max": 0.35}


def zigzag(n: int = 10_000) -> dict:
    """A track of ``n`` waypoints: a 4 m sine wave (amplitude 5 cm, wavelength 1 m) along the
    free lane y = 2.24 m between the machine rows, 0.4 mm between waypoints."""
    x = np.linspace(0.8, 4.8, n)
    y = 2.24 + 0.05 * np.sin(2.0 * np.pi * (x - 0.8))
    return {"name": "zigzag", "waypoints": np.stack([x, y], axis=1).tolist(), "v_max": 0.5,
            "a_max": 0.35}  # fmt: skip


def single(env_id: str, **kwargs) -> gym.Env:
    return gym.make(env_id, **kwargs)


def batch(env_id: str, n: int = 2, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def check_obs(env, obs: np.ndarray) -> None:
    space = getattr(env, "single_observation_space", env.observation_space)
    assert obs.dtype == np.float32 and obs.shape[-1] == space.shape[0]
    assert np.isfinite(obs).all() and np.all(np.abs(obs) <= OBS_BOUND)


def drive(env, policy=None, track=None, seed: int = 0, limit: int = 100_000):
    """One episode with ``policy`` (default: zero actions); returns the last step's results."""
    obs, info = env.reset(seed=seed, options=None if track is None else {"track": track})
    check_obs(env, obs)
    state, steps = None, 0
    while True:
        if policy is None:
            action = np.zeros(env.action_space.shape, dtype=np.float32)
        else:
            action, state = policy.predict(obs, state=state, episode_start=np.array([steps == 0]))
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        check_obs(env, obs)
        assert np.isfinite(reward)
        if terminated or truncated:
            return info, steps, terminated, truncated
        assert steps < limit, "the episode did not end"


def baseline(env) -> CascadePolicy:
    return CascadePolicy.for_env(env)


# ------------------------------------------------------------------------------ actions
KINDS = [("single", env_id) for env_id in IDS] + [("batch", env_id) for env_id in IDS]


def twins(kind: str, env_id: str):
    """Two identical envs after the same seeded reset, and a function widening an action."""
    make = single if kind == "single" else batch
    envs = [make(env_id, tasks="examples"), make(env_id, tasks="examples")]
    for env in envs:
        env.reset(seed=3)
    if kind == "single":
        return envs, lambda a: a
    return envs, lambda a: [a, a]  # the same action for both robots, of the same type


def step_both(envs, a, b):
    out_a, out_b = envs[0].step(a), envs[1].step(b)
    np.testing.assert_array_equal(out_a[0], out_b[0])
    np.testing.assert_array_equal(out_a[1], out_b[1])


@pytest.mark.parametrize(("kind", "env_id"), KINDS)
def test_actions_of_other_types_act_like_float_arrays(kind, env_id):
    envs, widen = twins(kind, env_id)
    values = [1, 0, -1]
    for action in (
        np.array(values, dtype=np.int64),
        np.array(values, dtype=np.int8),
        np.array([True, False, True]),
        np.array([0.5, -0.25, 0.125], dtype=np.float16),
        np.array([0.3, -0.2, 0.1], dtype=np.float32),
        [0.3, -0.2, 0.1],
        (0.3, -0.2, 0.1),
        np.array([7.0, -3.0, 1e300]),  # finite values beyond [-1, 1] are clipped
    ):
        a = widen(action)
        step_both(envs, a, np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0))


BAD_ACTIONS = {
    "nan": lambda a: np.where(np.arange(a.size).reshape(a.shape) == a.size - 1, np.nan, a),
    "inf": lambda a: np.full_like(a, np.inf),
    "-inf": lambda a: np.where(np.arange(a.size).reshape(a.shape) == 0, -np.inf, a),
    "None inside": lambda a: np.array([None] * a.size, dtype=object).reshape(a.shape),
    "too short": lambda a: a[..., :-1],
    "too long": lambda a: np.concatenate([a, a[..., :1]], axis=-1),
    "extra axis": lambda a: a[None],
    "transposed": lambda a: a.T if a.ndim == 2 else a[:, None],
    "scalar": lambda a: 0.0,
    "None": lambda a: None,
    "empty": lambda a: np.zeros((0,)),
}


@pytest.mark.parametrize(("kind", "env_id"), KINDS)
@pytest.mark.parametrize("bad", sorted(BAD_ACTIONS))
def test_bad_actions_are_refused_and_change_nothing(kind, env_id, bad):
    envs, widen = twins(kind, env_id)
    good = np.asarray(widen(np.array([0.2, 0.1, -0.1])), dtype=np.float32)
    with pytest.raises(ValueError, match="action"):
        envs[0].step(BAD_ACTIONS[bad](good.copy()))
    step_both(envs, good, good)  # the refused action left no trace


@pytest.mark.parametrize("bad", ["abc", np.array([0.1 + 1j, 0.0, 0.0])])
def test_non_numeric_actions_are_refused_naming_the_action(bad):
    env = single(IDS[0], tasks="examples")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


# ------------------------------------------------------------------------------ order of calls
@pytest.mark.parametrize("env_id", IDS)
def test_step_before_reset_needs_a_reset(env_id):
    zero = np.zeros(3, dtype=np.float32)
    for env in (single(env_id), CLASSES[env_id]()):
        with pytest.raises(gym.error.ResetNeeded):
            env.step(zero)
    with pytest.raises(gym.error.ResetNeeded):
        batch(env_id).step(np.zeros((2, 3), dtype=np.float32))
    # a first reset that fails leaves the env unstarted
    env = CLASSES[env_id](tasks="examples")
    with pytest.raises(ValueError, match="track"):
        env.reset(options={"track": "nope"})
    with pytest.raises(gym.error.ResetNeeded):
        env.step(zero)


def failed(info: dict) -> bool:
    """The ending step's reward terms say failure: v0's failure term, v1's missing completion."""
    terms = info["reward_terms"]
    return terms.get("failure", -1.0) == -1.0 and terms.get("completion", 0.0) == 0.0


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("ending", ["success", "failure", "truncation"])
def test_step_after_the_end_needs_a_reset(env_id, ending):
    if ending == "success":
        env = single(env_id, tasks=[TINY])
        info, _, terminated, _ = drive(env, baseline(env))
        assert terminated and info["is_success"]
    elif ending == "failure":
        env = single(env_id, tasks="examples", max_deviation=0.001, disturbances="realistic")
        info, _, terminated, _ = drive(env, baseline(env))
        assert terminated and not info["is_success"]
        assert info["path_deviation"] > 0.001 and failed(info)
    else:
        env = single(env_id, tasks=[TINY], time_limit_factor=1.0, settle_time=0.0)
        info, steps, terminated, truncated = drive(env)  # zero actions: never arrives
        assert truncated and not terminated
        planned = info["episode_metrics"]["planned_time_s"]
        assert steps == int(np.ceil(planned / 0.02 - 1e-9))
    assert set(info["episode_metrics"]) >= {"success", "max_path_error_mm", "transport_time_s"}
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(3, dtype=np.float32))
    obs, info = env.reset()
    check_obs(env, obs)
    assert info["time"] == 0.0 and not info["is_success"]


# ------------------------------------------------------------------------------ reset options
@pytest.mark.parametrize("env_id", IDS)
def test_odd_reset_options_are_refused(env_id):
    env = single(env_id, tasks="thesis")
    envs = batch(env_id, tasks="thesis")
    for target in (env, envs):
        with pytest.raises(ValueError, match="allowed"):
            target.reset(seed=0, options={"trak": 0})
        with pytest.raises(ValueError, match="allowed"):
            target.reset(seed=0, options={"track": 0, "seed": 1})
        for bad in (-1, 3, 1.0, True, [1], {}, "nope", "THESIS_1_SLALOM"):
            with pytest.raises(ValueError, match="'track'"):
                target.reset(seed=0, options={"track": bad})
    _, info = env.reset(seed=0, options={"track": np.int64(2)})
    assert info["task"] == "thesis_3_double_hairpin"
    _, info = env.reset(seed=0, options={"track": None})  # None: a random track
    assert info["task"].startswith("thesis_")
    planned = single(env_id)  # tasks="llsf": there is no track to pick
    with pytest.raises(ValueError, match="only valid for track sources"):
        planned.reset(seed=0, options={"track": 0})


@pytest.mark.parametrize("env_id", IDS)
def test_a_failed_reset_leaves_the_running_episode_intact(env_id):
    a, b = single(env_id, tasks="examples"), single(env_id, tasks="examples")
    for env in (a, b):
        env.reset(seed=4)
        for _ in range(5):
            env.step(np.full(3, 0.1, dtype=np.float32))
    with pytest.raises(ValueError, match="track"):
        a.reset(options={"track": 99})
    for _ in range(5):
        step_both([a, b], np.full(3, 0.1, dtype=np.float32), np.full(3, 0.1, dtype=np.float32))


@pytest.mark.parametrize("env_id", IDS)
def test_seeds(env_id):
    env = single(env_id)
    first = env.reset(seed=2**64 - 1)[0]
    np.testing.assert_array_equal(env.reset(seed=2**64 - 1)[0], first)
    # Gymnasium's rule for the single env: a non-negative Python int or None
    for bad in (-1, 1.5, "7", np.int64(3)):
        with pytest.raises(gym.error.Error, match="Seed must be"):
            env.reset(seed=bad)
    envs = batch(env_id, n=3)
    obs, _ = envs.reset(seed=5)
    np.testing.assert_array_equal(envs.reset(seed=[5, 6, 7])[0], obs)
    assert np.isfinite(envs.reset(seed=[1, None, 2])[0]).all()
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[1, 2])


@pytest.mark.parametrize("bad", [np.int64(3), 1.5, "abc", -5])
def test_batch_env_bad_seeds_are_refused_naming_the_seed(bad):
    envs = batch(IDS[0], n=3)
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=bad)


@pytest.mark.parametrize("kind", ["single", "batch"])
@pytest.mark.parametrize("bad", [[1], "track", 5])
def test_options_that_are_not_a_mapping_are_refused(kind, bad):
    env = single(IDS[0]) if kind == "single" else batch(IDS[0])
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options=bad)


def test_first_batch_reset_with_a_partial_mask():
    envs = batch(IDS[0], n=2)
    try:
        obs, _ = envs.reset(seed=0, options={"reset_mask": np.array([True, False])})
    except ValueError as exc:  # refusing it is fine, if the message says why
        assert "reset_mask" in str(exc)
        return
    assert np.isfinite(obs).all()


# ------------------------------------------------------------------------------ extreme configs
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(("plant", "action"), MODES)
def test_longest_control_period_every_mode(env_id, plant, action):
    env = single(env_id, tasks=[SHORT], plant=plant, action=action, dt=0.1)
    info, steps, terminated, truncated = drive(env, baseline(env))
    assert info["time"] == pytest.approx(0.1 * steps, abs=1e-9)
    if action == "voltage":
        # a voltage loop closed at 10 Hz (the firmware's runs at 900 Hz) cannot settle the
        # motors: the episode runs to its time limit, finite and on the path
        assert truncated and info["episode_metrics"]["max_path_error_mm"] < 100.0
    else:
        assert terminated and info["is_success"], info["episode_metrics"]


@pytest.mark.parametrize(
    ("env_id", "plant", "action"),
    [(IDS[0], "kinematic", "twist"), (IDS[0], "motor", "voltage"),
     (IDS[1], "first_order", "wheel_speed"), (IDS[1], "motor", "residual")],
)  # fmt: skip
def test_shortest_control_period(env_id, plant, action):
    env = single(env_id, tasks=[TINY], plant=plant, action=action, dt=0.001)
    info, steps, terminated, _ = drive(env, baseline(env))
    assert terminated and info["is_success"], info["episode_metrics"]
    assert steps > 900  # the 5 cm track takes about a second


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(("plant", "action"), MODES)
def test_shortest_control_period_every_mode(env_id, plant, action):
    env = single(env_id, tasks=[SHORT], plant=plant, action=action, dt=0.001)
    info, _, terminated, _ = drive(env, baseline(env))
    assert terminated and info["is_success"], info["episode_metrics"]


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("plant", ["kinematic", "first_order", "motor"])
def test_robot_speed_limit_with_a_high_acceleration(env_id, plant):
    kwargs = {"tasks": "examples", "plant": plant, "v_max": 1.0, "a_max": 5.0}
    track = "insertion_to_delivery"  # the example track with the tightest bends
    env = single(env_id, profile="curvature", **kwargs)
    info, _, terminated, _ = drive(env, baseline(env), track=track)
    assert terminated and info["is_success"], info["episode_metrics"]  # slows for the bends
    env = single(env_id, profile="sinoid", **kwargs)
    info, _, terminated, _ = drive(env, baseline(env), track=track)
    assert terminated
    if plant == "kinematic":  # a robot without inertia follows 1 m/s through the bends
        assert info["is_success"], info["episode_metrics"]
    else:  # a real one cannot: an explicit failure, no collision
        assert not info["is_success"] and not info["collision"]
        assert failed(info) and info["path_deviation"] > 0.25


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("plant", ["kinematic", "first_order", "motor"])
def test_five_centimetre_track(env_id, plant):
    env = single(env_id, tasks=[TINY], plant=plant, profile="curvature", reparam="thesis")
    info, _, terminated, _ = drive(env, baseline(env))
    assert terminated and info["is_success"], info["episode_metrics"]
    assert info["episode_metrics"]["goal_error_mm"] < 10.0


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("profile", ["sinoid", "curvature"])
def test_ten_thousand_waypoints(env_id, profile):
    start = time.perf_counter()
    env = single(env_id, tasks=[zigzag()], profile=profile)
    obs, info = env.reset(seed=0)
    built = time.perf_counter() - start
    check_obs(env, obs)
    assert info["task"] == "zigzag"
    episode = env.unwrapped.episode
    assert episode.path.waypoints.shape == (10_000, 2)
    assert episode.path.length == pytest.approx(4.1, abs=0.01)
    policy = baseline(env)
    for _ in range(50):
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        check_obs(env, obs)
        assert not (terminated or truncated)
    assert info["path_deviation"] < 0.01
    # measured on a shared 2-core machine: 0.3 s (sinoid), 1.1 s (curvature) to build and reset
    assert built < 10.0, f"construction and reset took {built:.1f} s"


def test_tiny_and_huge_tracks_in_one_batch_equal_single_envs():
    tracks = [TINY, zigzag()]
    envs = batch(IDS[0], n=2, tasks=tracks)
    singles = [single(IDS[0], tasks=tracks) for _ in range(2)]
    obs, _ = envs.reset(seed=0)  # robot 0 drives the zigzag, robot 1 the 5 cm track
    assert [envs.unwrapped.core.tables.episodes[i].name for i in range(2)] == ["zigzag", "tiny"]
    first = [env.reset(seed=i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(first))
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(100):  # driving off the path ends episodes; new ones may swap the tracks
        actions = rng.uniform(-0.2, 0.8, (2, 3)).astype(np.float32)
        obs, *_ = envs.step(actions)
        expected = []
        for env, a in zip(singles, actions, strict=True):
            o, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                o, _ = env.reset()
                ends += 1
            expected.append(o)
        np.testing.assert_array_equal(obs, np.stack(expected))
    assert ends >= 2


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("points", [0, 50])
def test_preview_points_at_the_ends_of_their_range(env_id, points):
    env = single(env_id, tasks=[SHORT], preview_points=points)
    n = env.action_space.shape[0]
    assert env.observation_space.shape == (12 + 3 * points + n,)
    info, _, terminated, _ = drive(env, baseline(env))
    assert terminated and info["is_success"], info["episode_metrics"]


@pytest.mark.parametrize("env_id", IDS)
def test_tiny_max_deviation(env_id):
    # 1 mm: the observation (scaled by max_deviation) saturates at its bound instead of growing
    env = single(env_id, tasks="examples", max_deviation=0.001, start_noise=0.01)
    info, steps, terminated, _ = drive(env, baseline(env))
    assert terminated and not info["is_success"] and steps <= 3
    assert failed(info)


@pytest.mark.parametrize("rate", [100.0, 20000.0])
def test_motor_inner_rate_at_the_ends_of_its_range(rate):
    env = single(IDS[0], plant="motor", inner_rate=rate, tasks=[SHORT])
    policy = baseline(env)
    obs, _ = env.reset(seed=0)
    for _ in range(25):
        action, _ = policy.predict(obs)
        obs, *_ = env.step(action)
        check_obs(env, obs)
    assert env.unwrapped.core.time[0] == pytest.approx(0.5)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("dt", [0.001, 0.1])
def test_batch_env_every_mode_at_both_ends_of_dt(env_id, dt):
    rng = np.random.default_rng(1)
    for plant, action in MODES:
        envs = batch(env_id, n=2, plant=plant, action=action, dt=dt, disturbances="realistic")
        obs, _ = envs.reset(seed=0)
        for _ in range(8):
            a = rng.uniform(-1.0, 1.0, envs.action_space.shape).astype(np.float32)
            obs, reward, *_ = envs.step(a)
            check_obs(envs, obs)
            assert np.isfinite(reward).all()
