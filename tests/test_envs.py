"""Gymnasium environments: registration, checkers, spaces, determinism, hostile use."""

from __future__ import annotations

import copy
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import robotino_gym
from robotino_gym.control import THESIS_K_P, CascadeGains, cascade_twist_body
from robotino_gym.envs import EnvConfig, PathFollowingEnv, SplineTrackingEnv
from robotino_gym.envs.config import MODES
from robotino_gym.envs.core import OBS_BOUND, OBSERVATION_FIELDS, observation_layout

IDS = robotino_gym.ENV_IDS


def make(env_id: str, **kwargs):
    return gym.make(env_id, **kwargs)


def test_registered_idempotently():
    import importlib

    importlib.reload(robotino_gym)
    for env_id in IDS:
        assert env_id in gym.registry


def test_make_in_fresh_subprocess():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('robotino_gym:robotino_gym/SplineTracking-v0')\n"
        "obs, info = env.reset(seed=1)\n"
        "print(obs.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().startswith("(")


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(("plant", "action"), MODES)
def test_gymnasium_checker(env_id, plant, action):
    from gymnasium.utils.env_checker import check_env

    env = make(env_id, plant=plant, action=action, tasks="examples")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(("plant", "action"), MODES)
def test_sb3_checker(env_id, plant, action):
    from stable_baselines3.common.env_checker import check_env

    env = make(env_id, plant=plant, action=action, tasks="examples")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, warn=True)


@pytest.mark.parametrize("env_id", IDS)
def test_vector_modes(env_id):
    for mode in ("sync", "async"):
        envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, tasks="examples")
        obs, _ = envs.reset(seed=3)
        assert obs.shape == (2, *envs.single_observation_space.shape)
        for _ in range(5):
            obs, rew, _term, _trunc, _ = envs.step(envs.action_space.sample())
            assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
        envs.close()


def _rollout(env_id: str, seed: int, steps: int = 60, **kwargs):
    env = make(env_id, **kwargs)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    out = [obs.tobytes()]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out += [
            obs.tobytes(),
            repr(r),
            repr(term),
            repr(trunc),
            repr(sorted(info["reward_terms"].items())),
        ]
        if term or trunc:
            obs, info = env.reset()
            out.append(obs.tobytes())
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_rollout(env_id):
    a = _rollout(env_id, 7, disturbances="realistic")
    b = _rollout(env_id, 7, disturbances="realistic")
    c = _rollout(env_id, 8, disturbances="realistic")
    assert a == b
    assert a != c


def test_same_rollout_across_processes():
    code = (
        "import hashlib, gymnasium as gym, robotino_gym, numpy as np\n"
        "env = gym.make('robotino_gym/SplineTracking-v0', disturbances='realistic')\n"
        "env.action_space.seed(5); obs, _ = env.reset(seed=5); h = hashlib.sha256(obs.tobytes())\n"
        "for _ in range(50):\n"
        "    obs, r, te, tr, info = env.step(env.action_space.sample())\n"
        "    h.update(obs.tobytes()); h.update(np.float64(r).tobytes())\n"
        "print(h.hexdigest())\n"
    )
    runs = {
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        ).stdout
        for _ in range(2)
    }
    assert len(runs) == 1


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("clone", [pickle.loads, copy.deepcopy])
def test_pickle_and_deepcopy_mid_episode(env_id, clone):
    env = make(env_id, disturbances="realistic", plant="motor")
    env.action_space.seed(0)
    env.reset(seed=11)
    for _ in range(10):
        env.step(env.action_space.sample())
    twin = clone(pickle.dumps(env.unwrapped)) if clone is pickle.loads else clone(env.unwrapped)
    actions = [env.action_space.sample() for _ in range(20)]
    for a in actions:
        o1, r1, t1, u1, _ = env.unwrapped.step(a)
        o2, r2, t2, u2, _ = twin.step(a)
        assert np.array_equal(o1, o2) and r1 == r2 and t1 == t2 and u1 == u2
        if t1 or u1:
            break


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad):
    env = make(IDS[0])
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, bad, 0.0], dtype=np.float32))


def test_wrong_shape_action_raises():
    env = SplineTrackingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4, dtype=np.float32))


def test_out_of_range_action_is_clipped():
    a = SplineTrackingEnv(tasks="examples")
    b = SplineTrackingEnv(tasks="examples")
    a.reset(seed=1)
    b.reset(seed=1)
    oa = a.step(np.array([5.0, -3.0, 2.0], dtype=np.float32))[0]
    ob = b.step(np.array([1.0, -1.0, 1.0], dtype=np.float32))[0]
    assert np.array_equal(oa, ob)


def test_step_before_reset_and_after_end():
    env = SplineTrackingEnv(tasks="examples", max_deviation=0.01)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(3, dtype=np.float32))
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.ones(3, dtype=np.float32))
        done = term or trunc
    assert "episode_metrics" in info
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(3, dtype=np.float32))


def test_reset_options():
    env = SplineTrackingEnv(tasks="examples")
    _, info = env.reset(seed=0, options={"track": "around_m9"})
    assert info["task"] == "around_m9"
    _, info = env.reset(options={"track": 0})
    assert info["task"] == "lane_change"
    with pytest.raises(ValueError, match="allowed"):
        env.reset(options={"trak": 0})
    with pytest.raises(ValueError, match="track"):
        env.reset(options={"track": "nope"})
    with pytest.raises(ValueError, match="index"):
        env.reset(options={"track": 7})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"plant": "dynamic"}, "plant must be one of"),
        ({"action": "force"}, "action must be one of"),
        ({"action": "voltage"}, "voltage"),
        ({"dt": 0.0}, "dt must be"),
        ({"dt": 0.5}, "dt must be"),
        ({"dt": float("nan")}, "dt must be"),
        ({"v_max": -1.0}, "v_max"),
        ({"v_max": (0.6, 0.3)}, "low <= high"),
        ({"profile": "cubic"}, "profile must be one of"),
        ({"tasks": "nowhere.json"}, "tasks"),
        ({"disturbances": "harsh"}, "disturbances must be one of"),
        ({"reward_weights": {"speed": 1.0}}, "unknown terms"),
        ({"colour": "red"}, r"unknown config field 'colour'; the fields are \['plant', "),
        ({"latency_steps": -1}, "latency_steps"),
    ],
)
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SplineTrackingEnv(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"v_mx": 0.3}, "unknown config field 'v_mx' (did you mean 'v_max'?)"),
        ({"disturbance": "realistic"}, "'disturbance' (did you mean 'disturbances'?)"),
        (
            {"plnt": "motor", "timestep": 0.01},
            "fields 'plnt' (did you mean 'plant'?), 'timestep'; the fields are ['plant', ",
        ),
    ],
)
def test_a_misspelt_config_field_suggests_the_closest_name(kwargs, message):
    for make in (
        lambda: SplineTrackingEnv(**kwargs),
        lambda: SplineTrackingEnv(config=EnvConfig(dt=0.01), **kwargs),
        lambda: EnvConfig.from_kwargs(**kwargs),
        lambda: EnvConfig().replace(**kwargs),
    ):
        with pytest.raises(ValueError) as err:
            make()
        assert message in str(err.value)
        if "the fields are" not in message:  # a suggestion instead of all 38 names
            assert "render_mode" not in str(err.value)


def test_a_misspelt_task_source_suggests_the_closest_name(tmp_path):
    cases = [
        ("example", "(did you mean 'examples'?)"),
        ("lsf", "(did you mean 'llsf'?)"),
        (str(tmp_path / "tracks.json"), "(no such file)"),
    ]
    for tasks, hint in cases:
        with pytest.raises(ValueError, match="tasks must be one of") as err:
            EnvConfig(tasks=tasks)
        assert str(err.value).endswith(f"got {tasks!r} {hint}")


def test_config_object_and_kwargs():
    env = SplineTrackingEnv(config=EnvConfig(dt=0.01), plant="kinematic")
    assert env.config.dt == 0.01 and env.config.plant == "kinematic"


def test_observation_within_bounds_and_finite_under_random_actions():
    rng = np.random.default_rng(0)
    for env_id in IDS:
        for plant, action in MODES:
            env = make(env_id, plant=plant, action=action, disturbances="realistic")
            env.action_space.seed(int(rng.integers(1 << 30)))
            obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
            for _ in range(100):
                obs, r, term, trunc, _ = env.step(env.action_space.sample())
                assert np.all(np.isfinite(obs)) and np.isfinite(r)
                assert np.all(np.abs(obs) <= OBS_BOUND)
                if term or trunc:
                    obs, _ = env.reset()


def cascade_from_observation(obs: np.ndarray, env) -> np.ndarray:
    """The cascade command computed from the observation alone (twist action)."""
    s = env.unwrapped.scales
    e = np.array([obs[0] * s.position, obs[1] * s.position, obs[2] * np.pi])
    ff = obs[3:6] * s.twist
    cmd = cascade_twist_body(
        e, ff, CascadeGains(k_p=THESIS_K_P, max_speed=s.speed, max_yaw_rate=s.yaw_rate)
    )
    return (cmd / s.twist).astype(np.float32)


@pytest.mark.parametrize("track", ["lane_change", "around_m9", "insertion_to_delivery"])
def test_cascade_drives_example_tracks_to_success(track):
    env = make(IDS[0], tasks="examples")
    obs, _ = env.reset(seed=0, options={"track": track})
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(cascade_from_observation(obs, env))
        done = term or trunc
    m = info["episode_metrics"]
    assert info["is_success"], m
    assert m["max_path_error_mm"] < 20.0
    assert m["goal_error_mm"] < 1.04


def test_residual_zero_action_equals_cascade():
    a = make(IDS[0], tasks="examples", action="residual")
    b = make(IDS[0], tasks="examples", action="twist")
    a.reset(seed=4, options={"track": 1})
    ob, _ = b.reset(seed=4, options={"track": 1})
    for _ in range(200):
        _oa, _ra, ta, ua, ia = a.step(np.zeros(3, dtype=np.float32))
        ob, _rb, _tb, _ub, ib = b.step(cascade_from_observation(ob, b))
        np.testing.assert_allclose(ia["pose"], ib["pose"], atol=1e-5)
        if ta or ua:
            break


def test_rgb_render():
    env = make(IDS[0], render_mode="rgb_array", tasks="examples")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # not blank
    env.close()


def test_record_video(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = make(IDS[0], render_mode="rgb_array", tasks="examples", max_deviation=0.05)
    folder = tmp_path / "videos"  # RecordVideo warns when the folder exists already
    env = RecordVideo(env, str(folder), episode_trigger=lambda e: True, disable_logger=True)
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(40):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            break
    env.close()
    videos = list(folder.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_thousand_random_episodes_finite_over_all_modes():
    """1,000 random-action episodes over every id, plant and action mode (batch env, the same
    code as the single env): observations and rewards stay finite and inside the space."""
    from robotino_gym.envs.vector import PathFollowingVectorEnv, SplineTrackingVectorEnv

    episodes = 0
    rng = np.random.default_rng(0)
    cases = [
        (cls, p, a) for cls in (SplineTrackingVectorEnv, PathFollowingVectorEnv) for p, a in MODES
    ]
    per_case = 1000 // len(cases) + 1
    for cls, plant, action in cases:
        envs = cls(
            num_envs=32,
            task_pool=4,
            plant=plant,
            action=action,
            disturbances="realistic",
            max_deviation=0.02,  # random actions end episodes soon
        )
        envs.reset(seed=int(rng.integers(1 << 30)))
        done_here = 0
        while done_here < per_case:
            a = rng.uniform(-1, 1, envs.action_space.shape).astype(np.float32)
            obs, rew, term, trunc, _ = envs.step(a)
            assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
            assert np.all(np.abs(obs) <= OBS_BOUND)
            done_here += int(np.sum(term | trunc))
        episodes += done_here
    assert episodes >= 1000


@pytest.mark.parametrize(("env_id", "action", "n"), [(IDS[0], "twist", 3), (IDS[1], "residual", 4)])
@pytest.mark.parametrize("k", [0, 5, 7])
def test_observation_size_matches_the_docstring(env_id, action, n, k):
    # the docstring: Box(-10, 10, (12 + 3 K + n,)); 27 + n with the default K = 5
    env = make(env_id, action=action, preview_points=k)
    assert env.observation_space.shape == (12 + 3 * k + n,)
    assert env.action_space.shape == (n,)


def _index_column(doc: str) -> list[str]:
    """The index column of the docstring's Observation Space table."""
    section = doc.split("## Observation Space", 1)[1].split("##", 1)[0]
    rows = [line.strip() for line in section.splitlines() if line.strip().startswith("|")]
    return [row.split("|")[1].strip() for row in rows[2:]]  # after the header and rule


def test_observation_table_agrees_with_the_layout():
    """The docstring's table of the observation frame lists the layout's fields in order with
    their indices (K preview points, n action components)."""
    base, per_k = observation_layout(0, 0), observation_layout(1, 0)

    def at(index: int, name: str) -> str:
        grow = per_k[name].start - base[name].start  # indices move by 3 per preview point
        return f"{index}+{grow}K" if grow else f"{index}"

    expected = []
    for name, length in OBSERVATION_FIELDS:
        first, last = base[name].start, base[name].stop - 1
        if length.endswith("K"):
            expected.append(f"{first} ... {last}+{int(length[:-1])}K")
        elif length.endswith("n"):
            expected.append(f"{at(first, name)} ...")
        else:
            expected.append(at(first, name) if first == last else f"{first}-{last}")
    assert _index_column(SplineTrackingEnv.__doc__) == expected
    assert _index_column(PathFollowingEnv.__doc__) == expected


def test_single_env_status_follows_each_step_and_reset():
    """The core's ``status()`` of a single env is its last step's report, and after a reset
    the new episode's, as its ``info`` gives them."""
    env = gym.make(IDS[0], tasks="examples")
    core = env.unwrapped.core
    _, info = env.reset(seed=0)
    names = {"tracking_error": "tracking_error", "path_deviation": "path_deviation",
             "collision": "collision", "success": "is_success"}  # fmt: skip
    rng = np.random.default_rng(0)
    for _ in range(40):
        status = core.status()
        for key, name in names.items():
            assert status[key][0] == info[name], key
        _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        if terminated or truncated:
            _, info = env.reset()
