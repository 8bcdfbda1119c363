"""rl-baselines3-zoo hyperparameter files: read an env's entry and turn it into SB3 arguments.

``train/configs/{algo}.yml`` has one entry per env id in the zoo's syntax: ``n_timesteps``,
``n_envs``, ``env_kwargs``, ``normalize`` (VecNormalize), schedules as ``"lin_3e-4"``, Python
strings such as ``policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh)"`` (parsed,
never executed) and ``noise_type`` / ``noise_std`` for off-policy action noise.
"""

from __future__ import annotations

import ast
import inspect
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.utils import LinearSchedule

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3}
CONFIG_DIR = Path(__file__).resolve().parent / "configs"


def load_hyperparams(config: str | os.PathLike, env_id: str) -> dict[str, Any]:
    """The entry for ``env_id`` of a zoo-layout YAML file, unprocessed."""
    path = Path(config)
    if not path.is_file():
        raise ValueError(f"config: no file {str(path)!r}")
    try:
        with path.open() as f:
            table = yaml.safe_load(f) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"config: {str(path)!r} is not valid YAML ({exc})") from None
    if not isinstance(table, dict):
        raise ValueError(f"config: {str(path)!r} must map env ids to entries")
    if env_id not in table:
        raise ValueError(f"config {str(path)!r} has no entry for {env_id!r}; has {list(table)}")
    return dict(table[env_id])


#: Names allowed in zoo-style Python strings (``policy_kwargs: "dict(activation_fn=nn.ReLU)"``).
_NAMES: dict[str, Any] = {
    f"{prefix}{name}": getattr(torch.nn, name)
    for prefix in ("nn.", "th.nn.", "torch.nn.")
    for name in ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Identity")
} | {
    f"{prefix}{name}": getattr(torch.optim, name)
    for prefix in ("th.optim.", "torch.optim.", "optim.")
    for name in ("Adam", "AdamW", "RMSprop", "SGD")
}


def parse_python_literal(text: str, name: str) -> Any:
    """Evaluate a zoo-style string like ``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``.

    Only literals, ``dict(...)`` calls with keyword arguments and the names of :data:`_NAMES`
    are accepted (nothing is executed); anything else raises ``ValueError`` naming ``name``.
    """

    def value(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -value(node.operand)
        if isinstance(node, (ast.List, ast.Tuple)):
            items = [value(e) for e in node.elts]
            return items if isinstance(node, ast.List) else tuple(items)
        if isinstance(node, ast.Dict):
            if any(k is None for k in node.keys):  # {**other}
                raise ValueError(f"{name}: unsupported dict unpacking in {text!r}")
            return {
                value(k): value(v)
                for k, v in zip(node.keys, node.values, strict=True)
                if k is not None
            }
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id == "dict"
            and not node.args
        ):
            return {kw.arg: value(kw.value) for kw in node.keywords}
        dotted = ast.unparse(node)
        if dotted in _NAMES:
            return _NAMES[dotted]
        raise ValueError(
            f"{name}: unsupported expression {dotted!r} in {text!r}; allowed: literals, "
            f"dict(key=value, ...) and the names {sorted(_NAMES)}"
        )

    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"{name} must be a Python literal expression, got {text!r}") from exc
    return value(tree.body)


def schedule(value: Any, name: str) -> Any:
    """Zoo schedule syntax: ``"lin_3e-4"`` decays linearly to 0; numbers stay constant."""
    if not isinstance(value, str):
        return value
    match = re.fullmatch(r"lin_([0-9.eE+-]+)", value)
    if match is None:
        raise ValueError(f"{name} must be a number or 'lin_<initial value>', got {value!r}")
    return LinearSchedule(float(match.group(1)), 0.0, 1.0)


def normalize_kwargs(normalize: Any, gamma: float | None) -> dict[str, Any] | None:
    """VecNormalize keyword arguments from the zoo's ``normalize`` entry (None: no wrapper)."""
    if isinstance(normalize, str):
        normalize = parse_python_literal(normalize, "normalize")
    if normalize is False or normalize is None:
        return None
    kwargs = {} if normalize is True else dict(normalize)
    if gamma is not None:
        kwargs["gamma"] = gamma  # as rl_zoo3: the return normalisation uses the algorithm's gamma
    return kwargs


#: Zoo keys this script does not implement (it would silently ignore them otherwise).
_UNSUPPORTED = ("frame_stack", "env_wrapper", "vec_env_wrapper", "callback", "monitor_kwargs")


def algo_kwargs(
    hyperparams: Mapping[str, Any], n_actions: int
) -> tuple[str, dict[str, Any], dict[str, Any] | None]:
    """Turn zoo-syntax hyperparameters into ``(policy, algorithm kwargs, VecNormalize kwargs)``.

    ``hyperparams`` must no longer hold ``n_envs``, ``n_timesteps`` or ``env_kwargs``.
    """
    hp = dict(hyperparams)
    bad = sorted(set(hp) & set(_UNSUPPORTED))
    if bad:
        raise ValueError(f"hyperparameters {bad} are not supported by train.train")
    policy = hp.pop("policy", "MlpPolicy")
    normalize = normalize_kwargs(hp.pop("normalize", False), hp.get("gamma"))
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in hp:
            hp[key] = schedule(hp[key], key)
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(hp.get(key), str):
            hp[key] = parse_python_literal(hp[key], key)
    noise_type, noise_std = hp.pop("noise_type", None), hp.pop("noise_std", None)
    if noise_type is not None:
        sigma = float(noise_std) * np.ones(n_actions)
        noise_classes = {
            "normal": NormalActionNoise,
            "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise,
        }
        if noise_type not in noise_classes:
            raise ValueError(f"noise_type must be one of {list(noise_classes)}, got {noise_type!r}")
        hp["action_noise"] = noise_classes[noise_type](mean=np.zeros(n_actions), sigma=sigma)
    return policy, hp, normalize


#: Arguments of the algorithm that train.train sets itself.
_OWN_ARGUMENTS = ("env", "seed", "tensorboard_log", "verbose", "device", "_init_setup_model")


def check_hyperparams(algo: str, hyperparams: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` if ``algo`` could not be built from ``hyperparams`` (an entry as
    :func:`algo_kwargs` takes it): a value it refuses, or a name the algorithm does not take."""
    _, kwargs, _ = algo_kwargs(hyperparams, 1)  # the number of actions only sizes the noise
    own = sorted(set(kwargs) & set(_OWN_ARGUMENTS))
    if own:
        raise ValueError(
            f"hyperparams: {own} are set by train.train itself (the seed by --seed), not by "
            "hyperparameters"
        )
    known = set(inspect.signature(ALGOS[algo]).parameters) - set(_OWN_ARGUMENTS)
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise ValueError(
            f"hyperparams: {unknown} are not arguments of {ALGOS[algo].__name__}; it takes "
            f"{sorted(known)}"
        )
