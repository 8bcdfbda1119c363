"""The toolkit of the repository's scripts (``baselines``, ``train``, ``benchmarks``).

One implementation each of what every script needs around its own work:

* :func:`build_parser` / :func:`parse_dataclass`: a command line from an ``Args`` dataclass, one
  ``--option`` per field with the field's docstring as its help (CleanRL's layout);
  :func:`add_dataclass_options` puts a dataclass's options on a parser or an argument group;
  :func:`script_description` a script's help text from its module docstring;
* :func:`usage_errors`: a bad command line ends the script with one ``error:`` line;
* :func:`git_info`, :func:`package_versions`, :func:`run_metadata`: what a result was made with;
* :func:`canonical_env_id`, :func:`short_env_id`: the registered env ids and their short names;
* :func:`pyplot`: matplotlib on a non-interactive backend;
* :func:`new_folder`: a run's own ``{name}__{time}`` folder;
* :func:`write_json`: an atomic JSON file (NumPy values as their Python equivalents).

The library itself does not use this module.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import inspect
import itertools
import os
import platform
import re
import subprocess
import sys
import time
import types
from collections.abc import Iterator, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar, cast, get_args, get_origin, get_type_hints

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator

import robotino_gym
from robotino_gym._optional import require
from robotino_gym.io import atomic_write_json

ENV_PREFIX = "robotino_gym/"
#: The registered env ids without the ``robotino_gym/`` prefix.
ENV_NAMES = tuple(i.removeprefix(ENV_PREFIX) for i in robotino_gym.ENV_IDS)
#: Distributions whose versions a run records.
PACKAGES = ("numpy", "scipy", "gymnasium", "stable_baselines3", "torch", "robotino_gym")
#: The folder holding the ``robotino_gym`` package (the checkout, in a development install).
SOURCE_ROOT = Path(__file__).resolve().parents[1]

T = TypeVar("T")


# ---------------------------------------------------------------------------- command line
def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (the string literal after each field) of a dataclass, whitespace
    folded and reST literals (````x````) shown as ``x``."""
    tree = ast.parse(inspect.getsource(cls))
    node = tree.body[0]
    if not isinstance(node, ast.ClassDef):
        raise TypeError(f"{cls.__name__} is not a class defined at the top of its source")
    docs = {}
    for item, nxt in itertools.pairwise(node.body):
        if (
            isinstance(item, ast.AnnAssign)
            and isinstance(item.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[item.target.id] = " ".join(nxt.value.value.split()).replace("``", "")
    return docs


def json_object(text: str) -> dict[str, Any]:
    """argparse type of a JSON object option (``--env-kwargs '{"action": "twist"}'``)."""
    import json

    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The description as written; after each option's help its default, unless the help
    already speaks of the default or there is none (``None``, ``False``, empty)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            default is None
            or default is False
            or default is argparse.SUPPRESS
            or (isinstance(default, (list, dict)) and not default)
            or "default" in text.lower()
            or not action.option_strings
        ):
            return text
        if isinstance(default, list):
            default = " ".join(map(str, default))
        return f"{text} (default: {default})"


def build_parser(cls: type, prog: str, description: str | None = None) -> argparse.ArgumentParser:
    """An argparse parser with one ``--option`` per field of the dataclass ``cls``
    (:func:`add_dataclass_options`), the class docstring as its description.

    Abbreviated options are refused (``allow_abbrev=False``): ``--track`` is not ``--tracks``.
    """
    parser = argparse.ArgumentParser(
        prog=prog,
        description=cls.__doc__ if description is None else description,
        formatter_class=HelpFormatter,
        allow_abbrev=False,
    )
    add_dataclass_options(parser, cls)
    return parser


def add_dataclass_options(
    group: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    skip: Sequence[str] = (),
    dest_prefix: str = "",
) -> None:
    """One ``--option`` per field of the dataclass ``cls`` on a parser or argument group.

    The field's docstring is the help, its type the argument type: ``bool`` a switch (``--x``
    / ``--no-x``; ``--x`` alone for fields named ``no_*``), ``dict`` a JSON object, ``list[T]``
    one or more values (``{"repeat": True}`` in the metadata: the option given once per value),
    ``X | None`` an ``X``. ``choices`` and ``required`` in a field's metadata pass on to argparse;
    fields named in ``skip`` or with ``{"cli": False}`` in their metadata get no option. Each
    value is stored under ``dest_prefix + name``, so that two classes can share one parser.
    """
    docs = field_docs(cls)
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.metadata.get("cli", True):
            continue
        hint = hints[f.name]
        if isinstance(hint, types.UnionType):  # X | None
            hint = next(t for t in get_args(hint) if t is not type(None))
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        options: dict[str, Any] = {"default": default, "help": docs.get(f.name, "")}
        if hint is dict:
            options["type"] = json_object
        elif hint is bool:
            negative = f.name.startswith("no_")
            options["action"] = "store_true" if negative else argparse.BooleanOptionalAction
        elif get_origin(hint) is list:
            options["type"] = get_args(hint)[0]
            if f.metadata.get("repeat"):
                options.update(action="append", default=None)
            else:
                options["nargs"] = "+"
        else:
            options["type"] = hint
        if "choices" in f.metadata:
            options["choices"] = f.metadata["choices"]
        elif hint is not bool:
            options["metavar"] = f.name.upper()
        if f.metadata.get("required"):
            options["required"] = True
            del options["default"]
        group.add_argument("--" + f.name.replace("_", "-"), dest=dest_prefix + f.name, **options)


def script_description(doc: str | None, paragraphs: int | None = None) -> str:
    """A script's ``--help`` description: the first ``paragraphs`` paragraphs of its module
    docstring ``doc`` (all if ``None``), reST markup shown plain (````x```` and ``:mod:`x```
    as ``x``, ``::`` as ``:``)."""
    text = inspect.cleandoc(doc or "")
    if paragraphs is not None:
        text = "\n\n".join(text.split("\n\n")[:paragraphs])
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    return re.sub(r"::$", ":", text.replace("``", "").replace("**", ""), flags=re.MULTILINE)


#: Exit status of a bad command line (argparse's).
USAGE_ERROR = 2


@contextlib.contextmanager
def usage_errors() -> Iterator[None]:
    """A ``ValueError`` raised inside ends the script as argparse ends it on a bad option: one
    line ``error: {message}`` on stderr, exit status :data:`USAGE_ERROR`.

    Wrap only the checks of the command line and of what it names (files, folders, settings),
    made before the work starts: a ``ValueError`` of a bug inside the work keeps its traceback.
    """
    try:
        yield
    except ValueError as exc:
        sys.stderr.write(f"error: {exc}\n")  # as argparse's ArgumentParser.exit writes it
        raise SystemExit(USAGE_ERROR) from None


def parse_dataclass(cls: type[T], argv: Sequence[str] | None, parser: argparse.ArgumentParser) -> T:
    """``cls(**parsed)``; repeated options given not at all take the field's default."""
    values = vars(parser.parse_args(argv))
    for f in dataclasses.fields(cast(Any, cls)):
        if f.metadata.get("repeat") and values[f.name] is None:
            values[f.name] = (
                f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            )
    return cls(**values)


# ---------------------------------------------------------------------------- run metadata
def git_info(root: str | os.PathLike[str] = SOURCE_ROOT) -> dict[str, Any]:
    """Commit and dirty flag of the checkout at ``root`` (``None`` outside a git checkout)."""

    def git(*cmd: str) -> str:
        return subprocess.run(
            ["git", *cmd], cwd=root, capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()

    try:
        return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain"))}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def package_versions(names: Sequence[str] = PACKAGES) -> dict[str, str | None]:
    """Python's version and those of the distributions ``names`` (``None``: not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def run_metadata(**extra: Any) -> dict[str, Any]:
    """``{"git": git_info(), "versions": package_versions(), "command": sys.argv, **extra}``."""
    return {"git": git_info(), "versions": package_versions(), "command": list(sys.argv), **extra}


# ---------------------------------------------------------------------------- env ids
def canonical_env_id(name: str) -> str:
    """``"SplineTracking-v1"`` or ``"robotino_gym/SplineTracking-v1"`` -> the registered id."""
    full = name if name.startswith(ENV_PREFIX) else ENV_PREFIX + name
    if full not in robotino_gym.ENV_IDS:
        raise ValueError(f"env must be one of {list(ENV_NAMES)} (prefix optional), got {name!r}")
    return full


def task_kind(env_id: str) -> str:
    """The task of a registered id (with or without its prefix): ``"tracking"``
    (SplineTracking) or ``"path"`` (PathFollowing), the env class's ``kind``."""
    entry_point = gym.spec(canonical_env_id(env_id)).entry_point
    assert isinstance(entry_point, str)  # robotino_gym registers its classes by name
    kind: str = cast(Any, load_env_creator(entry_point)).kind  # the env class's
    return kind


def short_env_id(env_id: str) -> str:
    """``"robotino_gym/SplineTracking-v1"`` -> ``"SplineTracking-v1"``."""
    return env_id.removeprefix(ENV_PREFIX)


# ---------------------------------------------------------------------------- files, pictures
def new_folder(parent: str | os.PathLike[str], name: str) -> Path:
    """Create and return ``parent/{name}__{time}`` (Unix seconds; the next free second if that
    folder exists): a folder of its own for each run of a script."""
    stamp = int(time.time())
    while True:
        folder = Path(parent) / f"{name}__{stamp}"
        try:
            folder.mkdir(parents=True)
            return folder
        except FileExistsError:
            stamp += 1


def jsonable(value: Any) -> Any:
    """``json.dumps`` fallback: NumPy scalars and arrays as Python values, anything else as
    its ``str``."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` as indented JSON, atomically (:func:`robotino_gym.io.atomic_write_json`),
    NumPy values converted (:func:`jsonable`); NaN is written as ``NaN``."""
    return atomic_write_json(path, data, indent=2, default=jsonable, allow_nan=True)


def pyplot() -> Any:
    """``matplotlib.pyplot`` on a file backend (Agg unless a file backend is already set)."""
    matplotlib = require("matplotlib")
    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo"):
        matplotlib.use("Agg")
    return require("matplotlib.pyplot")
