"""The native batch environment: equivalence with the single env, autoreset, SB3 adapter."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import robotino_gym
from robotino_gym.envs import batch
from robotino_gym.envs.vector import SplineTrackingVectorEnv

IDS = robotino_gym.ENV_IDS


def test_make_vec_uses_native_batch_env():
    envs = gym.make_vec(IDS[0], num_envs=4)
    assert isinstance(envs.unwrapped, SplineTrackingVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, _info = envs.reset(seed=0)
    assert obs.shape == (4, *envs.single_observation_space.shape)
    assert envs.observation_space.contains(obs)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(
    "kwargs",
    [
        {"tasks": "examples"},
        {"tasks": "llsf", "disturbances": "realistic"},
        {"tasks": "examples", "plant": "motor", "disturbances": "realistic", "action": "residual"},
        {"tasks": "examples", "disturbances": "realistic", "history": 3},
        {"tasks": "examples", "disturbances": "realistic", "clean_fraction": 0.5},
    ],
)
def test_sub_env_equals_single_env(env_id, kwargs):
    n, seed, steps = 3, 21, 250
    batch = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs).unwrapped for _ in range(n)]
    obs_b, _ = batch.reset(seed=seed)
    obs_s = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs_b, np.stack(obs_s))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(steps):
        actions = rng.uniform(-0.3, 0.3, batch.action_space.shape).astype(np.float32)
        obs_b, rew_b, term_b, trunc_b, info_b = batch.step(actions)
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(actions[i])
            assert te == term_b[i] and tr == trunc_b[i]
            assert r == rew_b[i]  # bit for bit
            if te or tr:
                ended += 1
                np.testing.assert_array_equal(info_b["final_obs"][i], o)
                o, _ = env.reset()
            np.testing.assert_array_equal(obs_b[i], o)


def test_sub_env_equals_single_env_with_the_path_reward():
    """PathFollowing's ``path_reward="path"`` (an option of PathFollowing only)."""
    kwargs = {"tasks": "examples", "disturbances": "realistic", "action": "residual"}
    test_sub_env_equals_single_env(
        "robotino_gym/PathFollowing-v1", kwargs | {"path_reward": "path"}
    )


def test_autoreset_same_step_reports_final_info():
    envs = gym.make_vec(IDS[0], num_envs=2, tasks="examples", max_deviation=0.01)
    envs.reset(seed=1)
    for _ in range(100):
        obs, _, term, trunc, info = envs.step(np.ones((2, 3), dtype=np.float32))
        if np.any(term | trunc):
            done = term | trunc
            assert np.array_equal(info["_final_obs"], done)
            assert set(info["final_info"]["episode_metrics"]) >= {"max_path_error_mm", "success"}
            # the returned observation is already the new episode's first
            assert np.all(np.abs(obs[done][:, 0:3]) < 1e-6)
            return
    pytest.fail("no episode ended")


def test_batch_env_bad_actions():
    envs = gym.make_vec(IDS[0], num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(gym.error.ResetNeeded):
        envs.step(np.zeros((2, 3), dtype=np.float32))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        envs.step(np.full((2, 3), np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((3, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="reset options"):
        envs.reset(options={"bogus": 1})


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_one_non_finite_value_anywhere_in_a_large_batch_is_refused(dtype):
    """The action check runs as one vectorised pass: a single NaN or inf is found as its first,
    middle and last element."""
    from robotino_gym.envs.core import check_action

    rng = np.random.default_rng(0)
    good = rng.uniform(-2.0, 2.0, (301, 3)).astype(dtype)
    np.testing.assert_array_equal(check_action(good, good.shape), np.clip(good, -1.0, 1.0))
    for bad in (np.nan, np.inf, -np.inf):
        for k in (0, 1, 450, good.size - 1):
            a = good.copy()
            a.flat[k] = bad
            with pytest.raises(ValueError, match="finite"):
                check_action(a, a.shape)


def test_task_pool_large_batch():
    envs = gym.make_vec(IDS[0], num_envs=64, vectorization_mode="vector_entry_point", task_pool=8)
    obs, _ = envs.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        obs, rew, _term, _trunc, _ = envs.step(rng.uniform(-1, 1, (64, 3)).astype(np.float32))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
    assert len(set(envs.unwrapped.core.rows.tolist())) > 1


def test_sb3_adapter_trains_and_reports_terminal_observation():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from robotino_gym.envs.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env(IDS[0], num_envs=4, seed=0, tasks="examples", max_deviation=0.02)
    obs = venv.reset()
    assert obs.shape == (4, venv.observation_space.shape[0])
    seen_terminal = False
    for _ in range(200):
        venv.step_async(np.ones((4, 3), dtype=np.float32))
        obs, _rew, done, infos = venv.step_wait()
        for i in np.flatnonzero(done):
            assert "terminal_observation" in infos[i] and "TimeLimit.truncated" in infos[i]
            seen_terminal = True
    assert seen_terminal
    model = PPO("MlpPolicy", VecMonitor(venv), n_steps=64, batch_size=64, n_epochs=1, seed=0)
    model.learn(256)
    assert model.num_timesteps >= 256


def test_localisation_fixes_with_a_task_pool_larger_than_the_batch():
    """Each robot's fixes draw on its own noise, whatever the pool row of its task."""
    envs = SplineTrackingVectorEnv(num_envs=2, task_pool=16, disturbances="realistic")
    envs.reset(seed=3)
    core = envs.core
    core.rows[:] = [15, 14]  # pool rows beyond the batch size
    for _ in range(30):  # fixes at 10 Hz: six of them
        envs.step(np.zeros((2, 3), dtype=np.float32))
    assert np.all(core.fix_count >= 5)
    np.testing.assert_array_less(np.abs(core.est_pose - core.pose), 0.05)


def test_sb3_adapter_env_method_and_get_attr_reach_each_sub_env():
    """``env_method`` calls the method on every sub-env, not once with the result copied."""
    pytest.importorskip("stable_baselines3")
    from robotino_gym.envs.sb3 import make_sb3_vec_env

    n = 3
    venv = make_sb3_vec_env(IDS[0], num_envs=n, seed=4, tasks="examples")
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        venv.step_async(rng.uniform(-1, 1, (n, 3)).astype(np.float32))
        venv.step_wait()
    core = venv.env.core
    metrics = venv.env_method("episode_metrics")
    expected = core.episode_metrics()
    for i in range(n):
        assert metrics[i] == {k: float(v[i]) for k, v in expected.items()}
    assert len({m["max_path_error_mm"] for m in metrics}) == n  # each robot's own
    poses = [info["pose"] for info in venv.env_method("info")]
    np.testing.assert_array_equal(np.stack(poses), core.pose)
    assert venv.env_method("info", indices=[2])[0]["time"] == float(core.time[2])
    names = venv.get_attr("episode")
    assert [e.name for e in names] == [core.tables.episodes[r].name for r in core.rows]
    assert venv.get_attr("config") == [venv.env.config] * n  # shared settings read through
    with pytest.raises(AttributeError, match="acts on every robot"):
        venv.env_method("reset")


def test_sb3_adapter_reset_takes_options_and_fills_reset_infos_as_dummy_vec_env():
    """``set_options`` reaches the next ``reset()`` and ``reset_infos`` holds each sub-env's
    info of it, as in SB3's ``DummyVecEnv`` over single envs with the same seeds; options that
    differ between sub-envs are refused."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from robotino_gym.envs.sb3 import make_sb3_vec_env

    n, kw = 3, {"tasks": "examples"}
    venv = make_sb3_vec_env(IDS[0], num_envs=n, seed=3, **kw)
    dummy = DummyVecEnv([lambda: gym.make(IDS[0], **kw) for _ in range(n)])
    dummy.seed(3)
    for options in ({"track": "around_m9"}, {"track": 0}):
        venv.set_options(options)
        dummy.set_options(options)
        np.testing.assert_array_equal(venv.reset(), dummy.reset())
        assert [e.name for e in venv.get_attr("episode")] == [
            e.name for e in dummy.get_attr("episode")
        ]
        for got, expected in zip(venv.reset_infos, dummy.reset_infos, strict=True):
            assert got.keys() == expected.keys()
            for key, value in expected.items():
                if key == "reward_terms":
                    assert got[key] == value
                else:
                    np.testing.assert_array_equal(got[key], value, err_msg=key)
    np.testing.assert_array_equal(venv.reset(), dummy.reset())  # the options are used once
    assert [e.name for e in venv.get_attr("episode")] == [e.name for e in dummy.get_attr("episode")]
    venv.set_options([{"track": 0}, {"track": 1}, {"track": 0}])
    with pytest.raises(ValueError, match="same options"):
        venv.reset()


@pytest.mark.parametrize("disturbances", ["realistic", "none"])
@pytest.mark.parametrize("plant", ["first_order", "motor"])
def test_parallel_batch_equals_each_robot_stepped_alone(plant, disturbances):
    """From ``kernels.PARALLEL_MIN`` robots on the batch is stepped on the thread pool; each
    robot's numbers equal those of the same robot stepped alone, bit for bit (with randomised
    plants, a plant vector per robot; without, one that every robot reads)."""
    from robotino_gym.envs import kernels

    n = kernels.PARALLEL_MIN
    envs = SplineTrackingVectorEnv(
        num_envs=n, tasks="examples", plant=plant, disturbances=disturbances, action="residual"
    )
    envs.reset(seed=0)
    core = envs.core
    per_robot = ("plant_params", "state", "robot", "ints", "pending", "prev_action", "fix_noise",
                 "frames", "terms", "_scratch")  # fmt: skip
    alone = {name: getattr(core, name).copy() for name in per_robot}
    report = np.zeros((kernels.REPORT_SIZE, n))
    flags = np.zeros((kernels.FLAG_SIZE, n), dtype=bool)
    t = core.tables
    rng = np.random.default_rng(1)
    for _ in range(30):
        actions = rng.uniform(-1.0, 1.0, (n, 3))
        batch_obs, *_ = core.step(actions)
        for i in range(n):
            rows = {name: value[i : i + 1] for name, value in alone.items()}
            if alone["plant_params"].shape[0] == 1:  # the shared plant vector
                rows["plant_params"] = alone["plant_params"]
            kernels.step_robots(
                0, 1, core.icfg, core.cfg, core.weight_vector, rows["plant_params"], rows["state"],
                rows["robot"], rows["ints"], rows["pending"], rows["prev_action"],
                rows["fix_noise"], t.ref, t.coef, t.meta, t.counts, t.boxes, actions[i : i + 1],
                rows["frames"], rows["terms"], rows["_scratch"], report[:, i : i + 1],
                flags[:, i : i + 1],
            )  # fmt: skip
        assert core._last is not None
        np.testing.assert_array_equal(report, core._last[0])
        np.testing.assert_array_equal(flags, core._last[1])
        np.testing.assert_array_equal(alone["frames"].reshape(n, -1), batch_obs)
        if core.done.any():
            break
    for name in per_robot:
        np.testing.assert_array_equal(alone[name], getattr(core, name), err_msg=name)


def test_prefetch_hint_compiles_to_llvm_prefetch_and_reads_nothing_wrong():
    """The batch step prefetches the next robots' table lines (``kernels.prefetch``): the hint
    compiles to ``llvm.prefetch`` for any array rank and changes no value (the batch above
    equals each robot stepped alone, which prefetches nothing)."""
    from numba import njit

    from robotino_gym.envs import kernels

    @njit
    def touch(ref, coef, row, j):
        kernels.prefetch(ref, (row, j, 0))
        kernels.prefetch(coef, (row, j, 3, 2))
        return ref[row, j, 0] + coef[row, j, 3, 2]

    ref, coef = np.arange(60.0).reshape(2, 5, 6), np.arange(120.0).reshape(2, 5, 4, 3)
    assert touch(ref, coef, 1, 4) == ref[1, 4, 0] + coef[1, 4, 3, 2]
    assert "llvm.prefetch" in touch.inspect_llvm(touch.signatures[0])


def test_seeded_masked_reset_reseeds_only_the_sub_envs_it_resets():
    """``reset(seed=s, options={"reset_mask": m})`` seeds only the sub-envs it resets, as
    ``SyncVectorEnv`` does: the others go on with their generators. Each sub-env equals a single
    env given the same seeds and resets."""
    kw = dict(tasks="examples")
    envs = gym.make_vec(
        IDS[0], num_envs=3, task_pool=0, vectorization_mode="vector_entry_point", **kw
    )
    envs.reset(seed=0)
    envs.reset(seed=10, options={"reset_mask": np.array([False, True, False])})
    obs, _ = envs.reset(options={"reset_mask": np.array([True, True, True])})
    # each sub-env's resets, with their seeds
    for i, seeds in enumerate([(0, None), (1, 11, None), (2, None)]):
        single = gym.make(IDS[0], **kw)
        for seed in seeds:
            last, _ = single.reset(seed=seed)
        np.testing.assert_array_equal(obs[i], last, err_msg=f"sub-env {i}")


def test_pool_rows_drawn_in_blocks_are_the_one_by_one_draws():
    """With a task pool and nothing else to draw, each robot's rows come from its generator in
    blocks: the numbers of one ``rng.integers(task_pool)`` per reset, also across a re-seed."""
    from robotino_gym.envs.batch import ROW_DRAWS

    n, pool = 5, 7
    envs = gym.make_vec(IDS[0], num_envs=n, task_pool=pool, vectorization_mode="vector_entry_point")
    core = envs.unwrapped.core
    assert core._rows_only
    masks = np.random.default_rng(2).random((3 * ROW_DRAWS, n)) < 0.6
    for seed in (11, 40):
        oracles = [np.random.default_rng(seed + i) for i in range(n)]
        envs.reset(seed=seed)
        expected = [oracle.integers(pool) for oracle in oracles]
        np.testing.assert_array_equal(core.rows, expected)
        for mask in masks:
            envs.reset(options={"reset_mask": mask})
            for i in np.flatnonzero(mask):
                expected[i] = oracles[i].integers(pool)
            np.testing.assert_array_equal(core.rows, expected)
    # any other draw at reset: the rows are drawn one by one, between the other draws
    noisy = gym.make_vec(IDS[0], num_envs=2, task_pool=pool, start_noise=0.01,
                         vectorization_mode="vector_entry_point")  # fmt: skip
    assert not noisy.unwrapped.core._rows_only


@pytest.mark.parametrize("draws", [batch.ROW_DRAWS, 2])
def test_compiled_restart_equals_metrics_then_reset(draws, monkeypatch):
    """Where every reset draw is a pool row, the autoreset is one compiled call
    (``kernels.restart_robots``); its observations, rewards, final observations and episode
    metrics equal those of the general path (metrics, then ``reset``), bit for bit. Half the
    robots stand still, so their episodes run into the time limit; midway every robot gets a
    new generator and half of them are reset, so that the others' next autoresets draw their
    pool rows from the new generators too. With blocks of 2 drawn rows, the robots' rows are
    used up and drawn again many times (the same numbers as drawn one by one)."""
    monkeypatch.setattr(batch, "ROW_DRAWS", draws)
    refills = []
    refill = batch.BatchCore._refill_rows

    def counted(self, idx):
        refills.append(int((self._rows_used[idx] == self._row_draws.shape[1]).sum()))
        refill(self, idx)

    monkeypatch.setattr(batch.BatchCore, "_refill_rows", counted)

    def rollout(compiled):
        envs = gym.make_vec(
            IDS[0], num_envs=40, task_pool=5, vectorization_mode="vector_entry_point"
        )
        assert envs.unwrapped.core._rows_only
        envs.unwrapped.core._rows_only = compiled  # False: the general path
        envs.reset(seed=7)
        rng = np.random.default_rng(2)
        out = []
        for k in range(900):
            if k == 450:
                envs.unwrapped.core.seed([11 + i for i in range(40)])
                envs.reset(options={"reset_mask": np.arange(40) % 4 < 2})
            actions = rng.uniform(-1, 1, (40, 3)) * (np.arange(40) % 2)[:, None]
            obs, reward, terminated, truncated, infos = envs.step(actions)
            final = infos.get("final_info", {}).get("episode_metrics", {})
            last = [o for o in infos.get("final_obs", []) if o is not None]
            out.append(
                (obs, reward, terminated, truncated, final, last, envs.unwrapped.core.rows.copy())
            )
        return out

    ends = 0
    for a, b in zip(rollout(True), rollout(False), strict=True):
        for x, y in zip(a[:4] + a[5:], b[:4] + b[5:], strict=True):
            np.testing.assert_array_equal(x, y)
        assert a[4].keys() == b[4].keys()
        for key in a[4]:
            np.testing.assert_array_equal(a[4][key], b[4][key], err_msg=key)
        ends += bool(a[4])
    assert ends > 10
    # blocks were drawn at the robots' first resets (40) and after the new generators (76 in
    # all with blocks of 32); with blocks of 2 also after every second episode
    assert sum(refills) > (80 if draws == 2 else 40)


def test_infos_report_each_robots_state_after_step_and_reset():
    """``infos`` come from the kernels' report: the robots' own values after a step and after
    the autoreset's resets alike."""
    from robotino_gym.envs import kernels

    envs = gym.make_vec(
        IDS[0], num_envs=6, tasks="examples", vectorization_mode="vector_entry_point"
    ).unwrapped
    core = envs.core

    def expected():
        return {
            "tracking_error": core.robot[:, kernels.R_TRACKING],
            "path_deviation": core.robot[:, kernels.R_DEV],
            "collision": core.ints[:, kernels.I_COLLISION] != 0,
            "is_success": ~np.isnan(core.robot[:, kernels.R_ARRIVAL]),
        }

    _, infos = envs.reset(seed=4)
    for key, value in expected().items():
        np.testing.assert_array_equal(infos[key], value, err_msg=key)
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(400):
        obs, _, terminated, truncated = envs.advance(rng.uniform(-1, 1, (6, 3)))
        infos = envs._infos()
        for key, value in expected().items():
            np.testing.assert_array_equal(infos[key], value, err_msg=key)
        _, ended = envs.autoreset(obs, terminated, truncated)
        if ended is not None:
            resets += 1
            for key, value in expected().items():
                np.testing.assert_array_equal(envs._infos()[key], value, err_msg=key)
    assert resets > 0


def test_step_kernel_counts_no_references():
    """The step kernel, compiled afresh, calls no reference counting (``NRT_incref`` and
    ``NRT_decref``): every array-taking function it calls is inlined into it. Only the
    first-order plant's sum of many quadrature nodes, which allocates its stack, counts."""
    import re

    from numba import njit

    from robotino_gym.envs import kernels

    envs = gym.make_vec(IDS[0], num_envs=2, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    core = envs.unwrapped.core
    fresh = njit(error_model="numpy", _nrt=False)(kernels.step_robots.py_func)
    outputs = (
        np.zeros((kernels.REPORT_SIZE, 2)),
        np.zeros((kernels.FLAG_SIZE, 2), dtype=bool),
    )
    fresh(0, core.n, *core._kernel_arrays(np.zeros((2, 3))), *outputs)
    (signature,) = fresh.signatures
    code = fresh.inspect_llvm(signature)
    counting = set()
    for match in re.finditer(r"^define [^\n]*?@([\w.$]+)\(", code, re.MULTILINE):
        body = code[match.end() : code.find("\n}\n", match.end())]
        if re.search(r"call void @NRT_(incref|decref)\(", body):
            counting.add(match.group(1))
    assert "step_robots" in code
    assert all("_gl_sum" in name for name in counting), counting
