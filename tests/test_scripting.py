"""The scripts' toolkit: the command line from a dataclass, run metadata, env ids, JSON files."""

from __future__ import annotations

import dataclasses
import json
import subprocess
from dataclasses import dataclass, field

import numpy as np
import pytest

import robotino_gym
from robotino_gym import scripting


@dataclass
class Options:
    """Options of a test script."""

    name: str = "x"
    """A name."""
    count: int = 0
    """How many (0: none)."""
    limit: float | None = None
    """Largest value; default: no limit."""
    items: list[str] = field(default_factory=lambda: ["a"], metadata={"choices": ("a", "b")})
    """Items from ``a`` and ``b``."""
    policy: list[str] = field(default_factory=lambda: ["p"], metadata={"repeat": True})
    """Repeat to give several."""
    settings: dict = field(default_factory=dict)
    """A JSON object."""
    plots: bool = True
    """Draw pictures."""
    no_progress: bool = False
    """No progress lines."""


def parse(argv: list[str]) -> Options:
    return scripting.parse_dataclass(Options, argv, scripting.build_parser(Options, "prog"))


def test_a_dataclass_becomes_a_command_line() -> None:
    assert parse([]) == Options()
    got = parse(
        ["--name", "y", "--count", "3", "--limit", "1.5", "--items", "a", "b",
         "--policy", "q", "--policy", "r", "--settings", '{"k": 1}', "--no-plots",
         "--no-progress"]
    )  # fmt: skip
    assert got == Options("y", 3, 1.5, ["a", "b"], ["q", "r"], {"k": 1}, False, True)
    for bad in (["--items", "c"], ["--settings", "[1]"], ["--count", "x"], ["--no-no-progress"]):
        with pytest.raises(SystemExit):
            parse(bad)


def test_abbreviations_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--nam", "y"], ["--coun", "1"], ["--setting", "{}"]):
        with pytest.raises(SystemExit):
            parse(argv)
        assert "unrecognized arguments" in capsys.readouterr().err


def test_help_shows_docstrings_and_each_default_once() -> None:
    text = " ".join(scripting.build_parser(Options, "prog").format_help().split())
    assert "Options of a test script." in text and "Repeat to give several." in text
    assert "(default: x)" in text and "(default: 0)" in text and "(default: a)" in text
    assert "(default: None)" not in text and "(default: False)" not in text
    assert "Largest value; default: no limit." in text  # the help's own default, not repeated
    assert "default: no limit. (default" not in text
    docs = scripting.field_docs(Options)
    assert set(docs) == {f.name for f in dataclasses.fields(Options)}
    assert docs["items"] == "Items from a and b."


def test_env_ids() -> None:
    for env_id in robotino_gym.ENV_IDS:
        short = scripting.short_env_id(env_id)
        assert "/" not in short and short in scripting.ENV_NAMES
        assert scripting.canonical_env_id(short) == scripting.canonical_env_id(env_id) == env_id
    with pytest.raises(ValueError, match=r"env must be one of .*CartPole-v1"):
        scripting.canonical_env_id("CartPole-v1")


def test_run_metadata_names_the_checkout_and_versions(tmp_path) -> None:
    info = scripting.git_info()
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=scripting.SOURCE_ROOT, capture_output=True, text=True
    ).stdout.strip()
    assert info["commit"] == head and isinstance(info["dirty"], bool)
    assert scripting.git_info(tmp_path) == {"commit": None, "dirty": None}  # not a checkout
    meta = scripting.run_metadata(extra=1)
    assert meta["versions"]["numpy"] == np.__version__ and meta["versions"]["python"]
    assert meta["extra"] == 1 and isinstance(meta["command"], list)


def test_write_json_is_whole_and_takes_numpy(tmp_path) -> None:
    path = tmp_path / "a" / "out.json"
    scripting.write_json(path, {"x": np.float32(0.5), "n": np.int64(3), "v": np.arange(2)})
    assert json.loads(path.read_text()) == {"x": 0.5, "n": 3, "v": [0, 1]}
    assert [p.name for p in path.parent.iterdir()] == ["out.json"]


def test_a_usage_error_is_one_line_and_status_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info, scripting.usage_errors():
        raise ValueError("episodes must be >= 1, got 0")
    assert exit_info.value.code == scripting.USAGE_ERROR == 2
    assert capsys.readouterr().err == "error: episodes must be >= 1, got 0\n"
    with pytest.raises(KeyError), scripting.usage_errors():  # anything else: its traceback
        raise KeyError("x")


def test_a_script_description_is_its_docstring_as_text() -> None:
    doc = r"""Do ``x`` with :mod:`robotino_gym.envs`::

        python -m prog --a 1 \
            --b 2

    **Details.** See :func:`~robotino_gym.scripting.pyplot`.
    """
    text = scripting.script_description(doc)
    assert text.splitlines()[:3] == [
        "Do x with robotino_gym.envs:",
        "",
        "    python -m prog --a 1 \\",
    ]
    assert text.endswith("Details. See robotino_gym.scripting.pyplot.")
    assert scripting.script_description(doc, 1) == "Do x with robotino_gym.envs:"
