"""The contract reachable through ``help()``: every EnvConfig field with its meaning and range,
every ``info`` key and the render modes in the env docstrings, and references that point the
right way."""

from __future__ import annotations

import dataclasses
import pydoc
import re

import numpy as np
import pytest

from robotino_gym.envs import EnvConfig, PathFollowingEnv, SplineTrackingEnv
from robotino_gym.metrics import METRIC_UNITS

FIELDS = [f.name for f in dataclasses.fields(EnvConfig)]
ENVS = (SplineTrackingEnv, PathFollowingEnv)
SHORT = {"name": "short", "waypoints": [[0.6, 1.12], [0.9, 1.1]], "v_max": 0.5, "a_max": 0.35}


def _parameters(doc: str) -> dict[str, str]:
    """The numpydoc ``Parameters`` entries of ``doc``: name -> its type line and text."""
    section = doc.split("Parameters\n    ----------\n", 1)[1]
    entries = re.split(r"\n    (?=\w+ : )", "\n" + section)
    out = {}
    for entry in entries:
        if not entry.strip():
            continue
        name, rest = entry.strip().split(" : ", 1)
        out[name] = " ".join(rest.split())
    return out


def _section(doc: str, heading: str) -> str:
    return doc.split(f"## {heading}\n", 1)[1].split("\n    ## ", 1)[0]


def test_help_of_envconfig_describes_every_field_in_field_order():
    entries = _parameters(EnvConfig.__doc__)
    assert list(entries) == FIELDS
    rendered = pydoc.render_doc(EnvConfig, renderer=pydoc.plaintext)
    for name, text in entries.items():
        assert f"{name} : " in rendered
        assert len(text.split()) >= 8, name  # a type, a default and a sentence
        default = next(f for f in dataclasses.fields(EnvConfig) if f.name == name).default
        assert f"default {default!r}".replace("'", '"') in text, name


def _ranged_fields():
    for name, text in _parameters(EnvConfig.__doc__).items():
        default = EnvConfig.__dataclass_fields__[name].default
        if name == "localisation_noise" or isinstance(default, str):
            continue  # a tuple of ranges; choices, not ranges
        match = re.search(r"in \[([-+0-9.e]+), ([-+0-9.e]+)\]", text)
        if match:
            yield name, float(match.group(1)), float(match.group(2))


RANGED = list(_ranged_fields())
#: Settings a field is only valid with.
NEEDS = {"a_lat_max": {"profile": "curvature"}}


def test_every_numeric_field_states_its_range():
    ranged = {name for name, _, _ in RANGED}
    numeric = {
        "dt", "inner_rate", "layout_episodes", "clearance", "v_max", "a_max", "a_lat_max",
        "residual_scale", "k_p", "time_warp", "preview_points", "preview_time",
        "preview_distance", "history", "param_spread", "battery_voltage",
        "odometry_scale_error", "latency_steps", "clean_fraction", "max_deviation",
        "goal_tolerance", "rest_speed", "start_noise", "time_limit_factor", "settle_time",
    }  # fmt: skip
    assert ranged == numeric


@pytest.mark.parametrize(("name", "low", "high"), RANGED)
def test_the_documented_range_is_the_validated_one(name, low, high):
    """Both ends are accepted and just beyond them is refused, naming the field."""
    integer = isinstance(EnvConfig.__dataclass_fields__[name].default, int) or name in (
        "latency_steps",
    )
    extra = NEEDS.get(name, {})
    for value in (low, high):
        value = int(value) if integer else value
        EnvConfig(**{name: value}, **extra)
    beyond = (low - 1, high + 1) if integer else (low - 1e-9 * max(1.0, abs(low)), high * 1.000001)
    for value in beyond:
        value = int(value) if integer else value
        if name in ("battery_voltage",) and value < 0:
            continue
        with pytest.raises(ValueError, match=name):
            EnvConfig(**{name: value}, **extra)


def _emitted_info_keys(env_cls) -> tuple[set[str], set[str]]:
    env = env_cls(tasks=[SHORT])
    _, info = env.reset(seed=0)
    keys = set(info)
    last: dict = {}
    for _ in range(2000):
        _, _, term, trunc, last = env.step(np.zeros(3, dtype=np.float32))
        keys |= set(last)
        if term or trunc:
            break
    assert term or trunc
    return keys, set(last["episode_metrics"])


@pytest.mark.parametrize("env_cls", ENVS)
def test_the_env_docstring_lists_every_info_key_it_emits(env_cls):
    keys, metric_keys = _emitted_info_keys(env_cls)
    info = _section(env_cls.__doc__, "Info")
    documented = set(re.findall(r"^\s*\| ``(\w+)`` \|", info, flags=re.MULTILINE))
    assert documented == keys  # none missing, none stale
    assert "episode_metrics" in keys
    assert metric_keys == set(METRIC_UNITS)
    for key in metric_keys:
        assert f"``{key}``" in info
    rendered = pydoc.render_doc(env_cls, renderer=pydoc.plaintext)
    assert "## Info" in rendered and "## Rendering" in rendered


@pytest.mark.parametrize("env_cls", ENVS)
def test_the_env_docstring_names_the_render_modes_and_the_frame_rate(env_cls):
    rendering = _section(env_cls.__doc__, "Rendering")
    for mode in env_cls.metadata["render_modes"]:
        assert f'``"{mode}"``' in rendering
    assert 'metadata["render_fps"]' in rendering and "1 / dt" in rendering
    assert "RecordVideo" in rendering


@pytest.mark.parametrize("env_cls", ENVS)
def test_references_to_other_sections_point_the_right_way(env_cls):
    doc = env_cls.__doc__
    headings = {m.group(1): m.start() for m in re.finditer(r"## (\w[\w ]*)\n", doc)}
    references = list(re.finditer(r"see (\w[\w ]*?), (below|above)", doc))
    assert references  # the Episode End section refers to Info
    for ref in references:
        target, way = ref.group(1), ref.group(2)
        assert target in headings, target
        assert (headings[target] > ref.start()) == (way == "below"), ref.group(0)
    assert "see below" not in doc and "see above" not in doc
    # the success condition stands in Episode End itself
    assert "goal_tolerance" in _section(doc, "Episode End").split("* failure")[0]
