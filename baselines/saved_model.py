"""The saved-model contract: the files of a trained agent, written and read in one place.

A model folder (``best/`` or ``final/`` of a ``train.train`` run, or an agent folder of
``train/pretrained/``) holds:

=========================  ==================================================================
``model.zip``              the SB3 model (:meth:`BaseAlgorithm.save`)
``vecnormalize.pkl``       its VecNormalize observation statistics, when it was trained behind them
``env_kwargs.json``        the EnvConfig fields it was trained with (the evaluation's defaults)
``env_id.json``            the env id it was trained on, ``{"env_id": "robotino_gym/..."}``
                           (``train.train``'s best and final models and the agents
                           ``train.card --ship`` copies; a run's checkpoints, earlier runs and
                           the agents in ``train/pretrained/`` have none: see below)
``card.json``              an agent card (``train.card``; shipped agents only)
=========================  ==================================================================

:func:`save_model` writes the first four (``train.train``), :func:`load_policy` reads them
(``baselines.evaluate``, ``train.compare``, ``train.card``); a run folder given in place of a
model resolves to its ``best/`` model, else its ``final/`` one (:func:`resolve_model`).

The env id a model was trained on (:func:`trained_env_id`) is read from ``env_id.json`` beside
it, else from the ``env_id`` of the ``card.json`` in its folder, else, for a model in
``best/``, ``final/`` or ``checkpoints/`` of a ``train.train`` run folder, from the run's
``config.yml``; a bare ``model.zip`` records none. :func:`check_env_id` refuses to run a model
in another env id (another task, or another version of the same task).
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.policy import CascadePolicy
from robotino_gym._optional import require
from robotino_gym.envs.config import DISTURBANCE_ITEMS, EnvConfig
from robotino_gym.io import atomic_path
from robotino_gym.scripting import ENV_NAMES, canonical_env_id, short_env_id, write_json

log = logging.getLogger("baselines.saved_model")

MODEL_FILE = "model.zip"
VECNORMALIZE_FILE = "vecnormalize.pkl"
#: The env settings a model was trained with (see :func:`training_env_kwargs`).
TRAINING_SETTINGS_FILE = "env_kwargs.json"
#: The env id a model was trained on (see :func:`trained_env_id`).
ENV_ID_FILE = "env_id.json"
CARD_FILE = "card.json"
#: The files of a model folder that make the agent (``vecnormalize.pkl`` when present).
AGENT_FILES = (MODEL_FILE, VECNORMALIZE_FILE, TRAINING_SETTINGS_FILE)
#: Model folders of a training run, in the order a run folder is resolved.
RUN_MODELS = ("best", "final")
#: A training run's configuration, in the run folder (``train.run_folder.RunConfig``).
RUN_CONFIG_FILE = "config.yml"
#: A training run's provenance (git commit, versions, command line), in the run folder.
RUN_META_FILE = "meta.json"
#: A training run's checkpoints, in the run folder (``train.run_folder.save_checkpoint``).
CHECKPOINT_FOLDER = "checkpoints"
#: SB3 algorithm names and their classes in ``stable_baselines3``.
ALGOS = {"ppo": "PPO", "sac": "SAC", "td3": "TD3"}
#: EnvConfig fields of a training distribution only: an evaluation leaves them out
#: (``clean_fraction`` would otherwise mix clean episodes into "realistic").
TRAINING_ONLY_FIELDS = ("clean_fraction",)
#: EnvConfig fields that change what an action does or an observation means.
ACTION_MEANING_FIELDS = (
    "action",
    "residual_scale",
    "k_p",
    "time_warp",
    "dt",
    "preview_points",
    "preview_time",
    "preview_distance",
    "max_deviation",
    "history",
)
#: EnvConfig fields that set the conditions of an evaluation only (the plant and the
#: disturbances): an evaluation may change them without changing what the model does.
EVALUATION_FIELDS = ("plant", "disturbances", *DISTURBANCE_ITEMS)


# ============================================================================ saving
def vecnormalize_path(model_path: str | os.PathLike[str]) -> Path:
    """Where the VecNormalize statistics of a saved model live."""
    return Path(model_path).with_name(VECNORMALIZE_FILE)


def save_model(
    model: Any,
    path: str | os.PathLike[str],
    env_kwargs: Mapping[str, Any],
    env_id: str | None = None,
) -> None:
    """Save an SB3 ``model`` to ``path`` (``.../model.zip``) with the env settings it was
    trained with (``env_kwargs.json``), the env id it was trained on (``env_id.json``, see
    :func:`write_env_id`; ``None``: not recorded) and, if its env is normalised, its
    VecNormalize statistics (``vecnormalize.pkl``), each file written whole; the model comes
    last."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path.with_name(TRAINING_SETTINGS_FILE), dict(env_kwargs))
    if env_id is not None:
        write_env_id(path, env_id)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        with atomic_path(vecnormalize_path(path)) as tmp:
            vec_normalize.save(str(tmp))
    with atomic_path(path) as tmp:
        model.save(str(tmp))


def write_env_id(model_path: str | os.PathLike[str], env_id: str) -> Path:
    """Record beside the model at ``model_path`` the env id it was trained on: ``env_id.json``
    in its folder, ``{"env_id": <the registered id>}`` (one file for all the models of a
    folder). Returns the file."""
    return write_json(Path(model_path).with_name(ENV_ID_FILE), {"env_id": canonical_env_id(env_id)})


# ============================================================================ loading
def training_env_kwargs(model_path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The env settings a model was trained with: ``env_kwargs.json`` beside it, or ``None``
    when there is none."""
    beside = Path(model_path).with_name(TRAINING_SETTINGS_FILE)
    return dict(json.loads(beside.read_text())) if beside.is_file() else None


def read_card(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The agent card (``card.json``) of a model folder, or ``None``."""
    path = Path(folder) / CARD_FILE
    return dict(json.loads(path.read_text())) if path.is_file() else None


def trained_env_id(model_path: str | os.PathLike[str]) -> str | None:
    """The registered id of the env the model at ``model_path`` was trained on, or ``None``
    when nothing beside it records one.

    Read from the first of: ``env_id.json`` beside the model (:func:`write_env_id`; what
    ``train.train`` writes), the ``env_id`` of the ``card.json`` in its folder (a shipped
    agent), the ``env_id`` of the ``config.yml`` of the ``train.train`` run folder whose
    ``best/``, ``final/`` or ``checkpoints/`` holds it (checkpoints, and runs saved before
    ``env_id.json``; a
    folder is a run folder when it holds both ``config.yml`` and ``meta.json``, and an
    unreadable ``config.yml`` there records nothing).

    Raises
    ------
    ValueError
        Naming the file, if it cannot be read or records an id that is not registered.
    """
    path = Path(model_path)
    folder = path.parent
    sources = [path.with_name(ENV_ID_FILE), folder / CARD_FILE]
    run = folder.parent
    in_run = folder.name in (*RUN_MODELS, CHECKPOINT_FOLDER) and (run / RUN_META_FILE).is_file()
    if in_run:
        sources.append(run / RUN_CONFIG_FILE)
    for source in sources:
        if not source.is_file():
            continue
        try:
            recorded = _recorded_env_id(source)
        except ValueError as exc:
            if source.name == RUN_CONFIG_FILE:
                continue  # the run's own record, not one beside the model
            raise ValueError(f"policy: cannot read {str(source)!r}: {exc}") from None
        if recorded is None:
            continue
        if not isinstance(recorded, str) or short_env_id(recorded) not in ENV_NAMES:
            raise ValueError(
                f"policy: {str(source)!r} records env_id {recorded!r}, which must be one of "
                f"{list(ENV_NAMES)} (prefix optional)"
            )
        return canonical_env_id(recorded)
    return None


def _recorded_env_id(source: Path) -> Any:
    """The ``env_id`` entry of a JSON file, or of a YAML one (``.yml``), or ``None``."""
    text = source.read_text()
    if source.suffix == ".yml":
        yaml = require("yaml")
        try:
            record = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"not valid YAML ({exc})") from None
    else:
        record = json.loads(text)  # json.JSONDecodeError is a ValueError
    return record.get("env_id") if isinstance(record, dict) else None


@dataclass(frozen=True)
class ModelSpec:
    """A model file named by a ``--policy`` value."""

    path: Path
    """The ``model.zip``."""
    label: str
    """Its name in results: ``{run name}/{best|final}`` for a run's model, else
    ``{folder}/{file stem}``."""
    note: str | None = None
    """Which model a run folder resolved to (``None`` when a file was named)."""


def model_label(path: str | os.PathLike[str]) -> str:
    """``{run name}/{best|final}`` for a run's model, else ``{folder}/{file stem}``."""
    p = Path(path)
    if p.parent.name in RUN_MODELS and p.parent.parent.name:
        return f"{p.parent.parent.name}/{p.parent.name}"
    return f"{p.parent.name}/{p.stem}" if p.parent.name else p.stem


def resolve_model(spec: str | os.PathLike[str]) -> ModelSpec:
    """The model a ``--policy`` value names: a ``.zip`` file as it is; a run folder of
    ``train.train`` by its ``best/`` model, else its ``final/`` one; a model folder by its
    ``model.zip``."""
    p = Path(spec)
    if p.is_file():
        return ModelSpec(p, model_label(p))
    if p.is_dir():
        if (p / MODEL_FILE).is_file():
            return ModelSpec(p / MODEL_FILE, model_label(p / MODEL_FILE))
        for name in RUN_MODELS:
            model = p / name / MODEL_FILE
            if model.is_file():
                other = [n for n in RUN_MODELS if n != name and (p / n / MODEL_FILE).is_file()]
                why = "best on the held-out tracks" if name == "best" else "no best/ model"
                return ModelSpec(
                    model,
                    model_label(model),
                    f"{p}: evaluating {name}/{MODEL_FILE} ({why}"
                    + (f"; {other[0]}/ is there too)" if other else ")"),
                )
        raise ValueError(
            f"policy: folder {str(p)!r} holds no {MODEL_FILE}, nor best/{MODEL_FILE} or "
            f"final/{MODEL_FILE} (is the run finished?)"
        )
    raise ValueError(
        f"policy must be 'baseline', an SB3 .zip file, a model folder or a train.train run "
        f"folder, got {str(spec)!r}"
    )


class NormalizedPolicy:
    """An SB3 model behind VecNormalize observation statistics (frozen, evaluation mode)."""

    def __init__(self, model: Any, vecnormalize: Any) -> None:
        self.model = model
        self.vecnormalize = vecnormalize
        vecnormalize.training = False
        vecnormalize.norm_reward = False

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = self.vecnormalize.normalize_obs(np.asarray(observation, dtype=np.float32))
        action, state = self.model.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic
        )
        return action, state


def guess_algo(path: str | os.PathLike[str]) -> str:
    """The SB3 algorithm named in a model's path (run folders are ``{env}__{algo}__...``)."""
    p = Path(path)
    parts = [s.lower() for s in (*p.parent.parts[-2:], p.stem)]
    found = {a for a in ALGOS for part in parts if a in part.replace("-", "_").split("_")}
    if len(found) != 1:
        raise ValueError(
            f"algo: cannot tell the SB3 algorithm of {str(p)!r} from its path; pass "
            f"--algo (one of {list(ALGOS)})"
        )
    return found.pop()


def saved_algo(path: str | os.PathLike[str]) -> str | None:
    """The algorithm of :data:`ALGOS` that saved the SB3 model at ``path``, read from the
    policy class recorded in the file (PPO's actor-critic policies, SAC's, TD3's); ``None``
    when the file records none of them (or is no SB3 model file)."""
    sb3 = require("stable_baselines3")
    from stable_baselines3.common.save_util import json_to_data

    try:
        with zipfile.ZipFile(path) as archive:
            entry = json.loads(archive.read("data"))["policy_class"]
        policy_class = json_to_data(json.dumps({"policy_class": entry}))["policy_class"]
    except (OSError, ImportError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    if not isinstance(policy_class, type):
        return None
    found = []
    for name, cls in ALGOS.items():
        policies = getattr(sb3, cls).policy_aliases.values()  # MlpPolicy, CnnPolicy, ...
        if any(issubclass(policy_class, p) for p in policies):
            found.append(name)
    return found[0] if len(found) == 1 else None


def load_policy(spec: str, env: Any, algo: str | None = None) -> Any:
    """A predictor (``predict(obs, state, episode_start, deterministic)``) for ``env``.

    Parameters
    ----------
    spec:
        ``"baseline"`` (:meth:`CascadePolicy.for_env`), the path of an SB3 model ``.zip``, or a
        model or run folder (:func:`resolve_model`). A ``vecnormalize.pkl`` beside the model
        is applied to the observations.
    env:
        The environment the policy will act in: its env id (:func:`check_env_id`), its action-
        and observation-defining settings (:data:`ACTION_MEANING_FIELDS`) and its spaces are
        checked against the model's.
    algo:
        ``"ppo"``, ``"sac"`` or ``"td3"``; default: the one recorded in the model file
        (:func:`saved_algo`), else guessed from the path (:func:`guess_algo`). One that
        contradicts the file's record is refused.
    """
    if spec == "baseline":
        return CascadePolicy.for_env(env)
    path = resolve_model(spec).path
    algo = None if algo is None else algo.lower()
    if algo is not None and algo not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    env_spec = getattr(env, "spec", None)
    if env_spec is not None:
        check_env_id(spec, trained_env_id(path), env_spec.id)
    check_training_settings(spec, env, training_env_kwargs(path))
    sb3 = require("stable_baselines3")
    saved = saved_algo(path)
    if algo is None:
        algo = saved or guess_algo(path)
    elif saved is not None and algo != saved:
        raise ValueError(
            f"algo: policy {spec!r} was saved by {ALGOS[saved]}, not {ALGOS[algo]}; pass "
            f"--algo {saved} (or leave --algo out: the model file names its algorithm)"
        )
    model = getattr(sb3, ALGOS[algo]).load(str(path), device="cpu")
    expected = env.observation_space.shape
    if model.observation_space.shape != expected:
        raise ValueError(
            f"policy {spec!r} expects observations of shape {model.observation_space.shape}, "
            f"the env gives {expected}; evaluate it with the env settings it was trained on"
        )
    stats = vecnormalize_path(path)
    if stats.is_file():
        with stats.open("rb") as f:
            return NormalizedPolicy(model, pickle.load(f))
    return model


def check_env_id(spec: str, trained: str | None, env_id: str) -> None:
    """Refuse to run policy ``spec``, trained on the env ``trained`` (:func:`trained_env_id`),
    in the env ``env_id``: another task, or another version of the same task (``-v0`` and
    ``-v1`` reward differently). Ids are compared canonical (:func:`canonical_env_id`);
    ``trained=None`` (no record) is not checked. The ``ValueError`` names both ids and the
    fix, ``--env``."""
    if trained is None or canonical_env_id(trained) == canonical_env_id(env_id):
        return
    was = short_env_id(canonical_env_id(trained))
    raise ValueError(
        f"policy {spec!r} was trained on {was}, not {short_env_id(canonical_env_id(env_id))}; "
        f"pass --env {was}"
    )


def check_training_settings(spec: str, env: Any, trained: Mapping[str, Any] | None) -> None:
    """Refuse to run a model in an env whose actions or observations mean something else
    (:func:`check_action_meaning` of the env's config; nothing to check without a record)."""
    config = getattr(env.unwrapped, "config", None)
    if trained is None or config is None:
        return
    check_action_meaning(spec, trained, config)


def check_action_meaning(
    spec: str, trained: Mapping[str, Any], config: EnvConfig, argument: str = ""
) -> None:
    """Refuse env settings ``config`` under which the actions or observations of policy
    ``spec``, trained with the settings ``trained``, mean something else.

    The settings in :data:`ACTION_MEANING_FIELDS` change what an action does (or what an
    observation component is) without changing the spaces' shapes, so a mismatch would not
    otherwise be caught; fields the record does not name take the ``EnvConfig`` default. The
    ``ValueError`` names each field and the fix, after ``argument:`` if one is given.
    """
    defaults = EnvConfig()
    wrong = {
        name: (trained.get(name, getattr(defaults, name)), getattr(config, name))
        for name in ACTION_MEANING_FIELDS
        if trained.get(name, getattr(defaults, name)) != getattr(config, name)
    }
    if wrong:
        detail = ", ".join(f"{k}={t!r} (env: {e!r})" for k, (t, e) in wrong.items())
        fix = json.dumps({k: t for k, (t, _) in wrong.items()})
        raise ValueError(
            f"{argument + ': ' if argument else ''}policy {spec!r} was trained with {detail}; "
            f"evaluate it in the same setting, e.g. --env-kwargs '{fix}'"
        )
