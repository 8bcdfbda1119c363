"""The rewards: the cost scheme's forfeit bound (v0), the bounded scheme's ranges and completion
(v1), and in both that ending an episode early by failing never pays."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import robotino_gym
from baselines.policy import CascadePolicy
from robotino_gym.envs import core
from robotino_gym.envs.config import (
    BOUNDED_REWARD_WEIGHTS,
    DEFAULT_REWARD_WEIGHTS,
    PATH_FOLLOWING_REWARD_WEIGHTS,
)
from robotino_gym.model import wrap_angle

COSTS = ("tracking", "heading", "action_rate", "time")
unit = st.floats(-1.0, 1.0)


@given(
    weights=st.sampled_from([DEFAULT_REWARD_WEIGHTS, PATH_FOLLOWING_REWARD_WEIGHTS]),
    max_deviation=st.floats(1e-3, 10.0),
    fraction=st.floats(0.0, 1.0, exclude_min=True),
    error=st.floats(0.0, 1.0, exclude_max=True),
    heading=st.floats(-np.pi, np.pi),
    action=st.lists(unit, min_size=4, max_size=4),
    prev=st.lists(unit, min_size=4, max_size=4),
)
def test_no_surviving_step_costs_more_than_the_bound(
    weights, max_deviation, fraction, error, heading, action, prev
):
    terms = core.reward_terms(
        error * max_deviation, heading, np.array(action), np.array(prev), 0.0, fraction, False,
        False,
    )  # fmt: skip
    cost = -sum(weights[k] * float(terms[k]) for k in COSTS)
    bound = float(core.step_cost_bound(weights, max_deviation, fraction))
    assert 0.0 <= cost <= bound * (1 + 1e-12)
    assert terms["forfeit"] == 0.0 and terms["failure"] == 0.0


def test_the_bound_is_reached_and_ignores_negative_weights():
    w = dict(DEFAULT_REWARD_WEIGHTS, time=1.0)
    terms = core.reward_terms(0.25, np.pi, np.ones(3), -np.ones(3), 0.0, 0.01, False, False)
    cost = -sum(w[k] * float(terms[k]) for k in COSTS)
    assert cost == pytest.approx(float(core.step_cost_bound(w, 0.25, 0.01)))
    assert float(core.step_cost_bound(w, 0.25, 0.01)) == pytest.approx(
        12.5 + 0.2 * 20 * np.pi + 0.2 + 0.01
    )
    assert float(core.step_cost_bound(dict(w, heading=-1.0), 0.25, 0.01)) == pytest.approx(12.71)


def test_forfeit_charges_the_steps_left_on_failure_only():
    terms = core.reward_terms(
        np.zeros(3), np.zeros(3), np.zeros((3, 2)), np.zeros((3, 2)), 0.0, 0.1,
        np.zeros(3, bool), np.array([True, False, True]), np.array([10.0, 10.0, 0.0]), 2.5,
    )  # fmt: skip
    np.testing.assert_array_equal(terms["forfeit"], [-25.0, 0.0, 0.0])
    np.testing.assert_array_equal(terms["failure"], [-1.0, 0.0, -1.0])


def veer(env):
    """Full speed sideways: leaves the path within a second."""

    def act(obs):
        a = np.zeros(env.action_space.shape, dtype=np.float32)
        a[1] = 1.0
        return a

    return act


def episode(env, policy, seed):
    obs, info = env.reset(seed=seed)
    ret, state, steps = 0.0, None, 0
    while True:
        if isinstance(policy, CascadePolicy):
            action, state = policy.predict(obs, state=state, episode_start=np.array([steps == 0]))
        else:
            action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        ret, steps = ret + reward, steps + 1
        if terminated or truncated:
            return ret, steps, info


@pytest.mark.parametrize("env_id", robotino_gym.ENV_IDS)
def test_failing_early_never_pays(env_id):
    """Leaving the path at once returns less than following it, with the default weights and
    a plain twist action. v0: the forfeit term is the steps left times the bound; v1: a failing
    step earns no more than any other step and nothing follows it."""
    env = gym.make(env_id, action="twist", tasks="examples", disturbances="realistic")
    base = CascadePolicy.for_env(env)
    for seed in range(3):
        followed, _, info_followed = episode(env, base, seed)
        assert info_followed["is_success"]
        failed, steps, info = episode(env, veer(env), seed)
        assert not info["is_success"] and failed < followed
        cfg = env.unwrapped.config
        weights = env.unwrapped.core.weights
        if cfg.reward == "bounded":
            assert info["reward_terms"]["completion"] == 0.0
            assert failed <= steps * core.bounded_step_max(weights)
            continue
        assert info["reward_terms"]["failure"] == -1.0
        planned = info["episode_metrics"]["planned_time_s"]
        limit = cfg.time_limit_factor * planned + cfg.settle_time
        left = np.ceil((limit - steps * cfg.dt) / cfg.dt - 1e-9)
        bound = float(core.step_cost_bound(weights, cfg.max_deviation, cfg.dt / planned))
        assert info["reward_terms"]["forfeit"] == pytest.approx(-left * bound, rel=1e-9)


@given(
    max_deviation=st.floats(1e-3, 10.0),
    error=st.floats(0.0, 20.0),
    heading=st.floats(-np.pi, np.pi),
    speed=st.floats(0.0, 3.0),
    ended=st.booleans(),
    action=st.lists(unit, min_size=3, max_size=3),
    prev=st.lists(unit, min_size=3, max_size=3),
)
def test_every_bounded_step_term_lies_in_the_unit_interval(
    max_deviation, error, heading, speed, ended, action, prev
):
    terms = core.bounded_reward_terms(
        error * max_deviation, heading, speed, ended, np.array(action), np.array(prev), 0.0,
        max_deviation, False,
    )  # fmt: skip
    for name in core.BOUNDED_STEP_TERMS:
        assert 0.0 <= float(terms[name]) <= 1.0, name
    assert terms["completion"] == 0.0
    step = sum(BOUNDED_REWARD_WEIGHTS[k] * float(terms[k]) for k in core.BOUNDED_STEP_TERMS)
    assert 0.0 <= step <= core.bounded_step_max(BOUNDED_REWARD_WEIGHTS) * (1 + 1e-12)


def test_the_bounded_kernels_against_their_exponentials():
    """The precision and heading terms are the means of their two exponential kernels; the
    narrow kernel is computed as a power of the wide one, a few ulps from its own exponential,
    and far into the tails both reach zero together."""
    e = np.concatenate([np.linspace(0.0, 0.3, 301), [0.5, 1.0, 1.4, 1.6, 5.0, 50.0]])
    phi = np.concatenate([np.linspace(-np.pi, np.pi, 301), np.zeros(6)])
    terms = core.bounded_reward_terms(e, phi, 0.0, False, np.zeros(3), np.zeros(3), 0.0, 0.25,
                                      False)  # fmt: skip
    want = {
        "precision": np.mean([np.exp(-e / w) for w in core.TRACKING_KERNELS], axis=0),
        "heading": np.mean([np.exp(-np.abs(phi) / w) for w in core.HEADING_KERNELS], axis=0),
    }
    for name, value in want.items():
        np.testing.assert_allclose(terms[name], value, rtol=1e-14, atol=1e-300, err_msg=name)
    assert terms["precision"][-1] == 0.0


def test_the_bounded_terms_at_their_ends():
    perfect = core.bounded_reward_terms(0.0, 0.0, 0.0, True, np.zeros(3), np.zeros(3), 0.0, 0.25,
                                        True, 40.0, 1.7)  # fmt: skip
    for name in core.BOUNDED_STEP_TERMS:
        assert float(perfect[name]) == 1.0, name
    assert float(perfect["completion"]) == pytest.approx(68.0)
    # moving while the reference runs costs nothing; once it has ended, rest is asked for
    moving = [core.bounded_reward_terms(0.0, 0.0, 0.5, e, np.zeros(3), np.zeros(3), 0.0, 0.25,
                                        False)["rest"] for e in (False, True)]  # fmt: skip
    assert float(moving[0]) == 1.0 and float(moving[1]) < 1e-20
    worst = core.bounded_reward_terms(0.25, np.pi, 0.0, False, np.ones(3), -np.ones(3), 0.0, 0.25,
                                      False)  # fmt: skip
    assert float(worst["tracking"]) == 0.0 and float(worst["smoothness"]) == 0.0


def test_completion_pays_the_steps_left_at_the_step_maximum():
    """The baseline succeeds on SplineTracking-v1; its last step earns the steps left until the
    time limit at the largest per-step reward, so stopping never pays less than hovering."""
    env = gym.make("robotino_gym/SplineTracking-v1", tasks="examples")
    ret, steps, info = episode(env, CascadePolicy.for_env(env), 0)
    assert info["is_success"]
    cfg = env.unwrapped.config
    planned = info["episode_metrics"]["planned_time_s"]
    left = np.ceil((cfg.time_limit_factor * planned + cfg.settle_time - steps * cfg.dt) / cfg.dt
                   - 1e-9)  # fmt: skip
    step_max = core.bounded_step_max(env.unwrapped.core.weights)
    assert info["reward_terms"]["completion"] == pytest.approx(left * step_max, rel=1e-12)
    assert ret <= (steps + left) * step_max


def discounted_return(clock: float, weights: dict | None, gamma: float = 0.99) -> float:
    """The baseline in PathFollowing with its reference clock held at ``1 + 0.5 * clock``."""
    env = gym.make("robotino_gym/PathFollowing-v0", action="residual", tasks="examples",
                   reward_weights=weights)  # fmt: skip
    env.reset(seed=0, options={"track": "lane_change"})
    ret, discount = 0.0, 1.0
    while True:
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.0, clock]))
        ret, discount = ret + discount * reward, discount * gamma
        if terminated or truncated:
            assert info["is_success"]
            return ret


def test_path_following_weights_make_a_faster_clock_pay_within_the_discount():
    """Why PathFollowing's progress weight is 100: at 20 the discounted return (gamma 0.99) of
    the baseline falls as its clock is sped up to 1.5x, at 100 it rises."""
    old = dict(PATH_FOLLOWING_REWARD_WEIGHTS, progress=20.0)
    assert discounted_return(1.0, old) < discounted_return(0.0, old)
    assert discounted_return(1.0, None) > discounted_return(0.0, None)


def test_path_following_pays_by_the_path_covered_not_by_the_time_spent():
    """PathFollowing-v1: standing still earns at most half a step, and nothing once the planned
    time is over; the baseline's episode earns about one step per planned step, plus the
    completion."""
    env = gym.make("robotino_gym/PathFollowing-v1", tasks="examples")
    env.reset(seed=0)
    core_ = env.unwrapped.core
    step_max = core.bounded_step_max(core_.weights)
    still = np.zeros(3, dtype=np.float32)
    while core_.tau[0] + core_.config.dt < core_.tables.duration[core_.rows[0]]:
        _, reward, terminated, truncated, _ = env.step(still)
        assert 0.0 < reward <= 0.5 * step_max + 1e-12
    for _ in range(20):  # the planned time is over
        _, reward, terminated, truncated, _ = env.step(still)
        assert reward == 0.0 and not (terminated or truncated)
    ret, _, info = episode(env, CascadePolicy.for_env(env), 0)
    assert info["is_success"]
    planned = info["episode_metrics"]["planned_time_s"] / env.unwrapped.config.dt
    paced = ret - info["reward_terms"]["completion"]
    assert 0.8 * planned <= paced / step_max <= 1.05 * planned


def still_episode(path_reward: str, a: np.ndarray, steps_after: int, **kwargs):
    """A PathFollowing-v1 episode on the lane change with the constant action ``a``, until
    ``steps_after`` steps past the planned time: the step infos and rewards."""
    env = gym.make("robotino_gym/PathFollowing-v1", tasks="examples", path_reward=path_reward,
                   **kwargs)  # fmt: skip
    _, info = env.reset(seed=0, options={"track": "lane_change"})
    core_ = env.unwrapped.core
    duration = core_.tables.duration[core_.rows[0]]
    out = []
    while True:
        _, reward, terminated, truncated, info = env.step(a)
        assert not (terminated or truncated)
        out.append((info, reward))
        if info["time"] >= duration + steps_after * core_.config.dt:
            return env, duration, out


def test_the_path_reward_measures_the_heading_against_the_path_at_the_robot():
    """``path_reward="path"``: the heading term compares the robot's heading with the path's at
    its projection (:meth:`SplinePath.heading` at ``info["arc_length"]``); v1's compares it with
    the time-indexed reference's, which turns away from a robot left at the start. (A robot
    that stands still is paid half of each term within the planned time: the smoothness term,
    1 for a constant action, gives that factor.)"""
    env, duration, steps = still_episode("path", np.zeros(3, dtype=np.float32), 0)
    path = env.unwrapped.core.tables.episodes[env.unwrapped.core.rows[0]].path
    heading = []
    for info, _ in steps:
        terms = info["reward_terms"]
        if info["time"] < duration:
            assert terms["smoothness"] == 0.5
            e_phi = wrap_angle(path.heading(info["arc_length"]) - info["pose"][2])
            expected = np.mean([np.exp(-abs(e_phi) / w) for w in core.HEADING_KERNELS])
            assert terms["heading"] / 0.5 == pytest.approx(expected, abs=1e-9)
            heading.append(terms["heading"] / 0.5)
    assert len(heading) > 100 and min(heading) > 0.99  # the robot keeps the path's heading
    _, _, v1 = still_episode("reference", np.zeros(3, dtype=np.float32), 0)
    heading_v1 = [
        info["reward_terms"]["heading"] / 0.5 for info, _ in v1 if info["time"] < duration
    ]
    assert min(heading_v1) < 0.5  # the reference has turned away


def test_the_path_reward_stops_paying_a_waiting_robot_at_the_planned_time():
    """``path_reward="path"``: once the planned time is over, waiting short of the goal earns
    nothing, also when the residual action has stopped the reference clock (``a[3] = -1`` with
    ``time_warp`` 1), which in v1 keeps half of each step's terms paid until the time limit."""
    stop_clock = np.array([0.0, 0.0, 0.0, -1.0], dtype=np.float32)
    kwargs = {"action": "residual", "time_warp": 1.0}
    for path_reward in ("path", "reference"):
        _, duration, steps = still_episode(path_reward, stop_clock, 20, **kwargs)
        assert all(info["reference_time"] == 0.0 for info, _ in steps)
        late = [reward for info, reward in steps if info["time"] >= duration]
        if path_reward == "path":
            assert late and all(reward == 0.0 for reward in late)
        else:
            assert late and all(reward > 0.5 for reward in late)


@pytest.mark.parametrize(
    ("env_id", "kwargs", "match"),
    [
        ("robotino_gym/PathFollowing-v1", {"path_reward": "tangent"}, "path_reward must be one of"),
        ("robotino_gym/PathFollowing-v0", {"path_reward": "path"}, "setting of reward='bounded'"),
        ("robotino_gym/SplineTracking-v1", {"path_reward": "path"}, "setting of PathFollowing"),
    ],
)  # fmt: skip
def test_the_path_reward_is_refused_where_it_has_no_meaning(env_id, kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(env_id, **kwargs)
