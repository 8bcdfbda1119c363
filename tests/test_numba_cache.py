"""Numba's on-disk cache of the compiled kernels (``@njit(cache=True)``) works from a read-only
install: Numba then keeps its cache in the user-wide folder under the user's cache home, and a
second process loads every kernel from there instead of compiling.

Root ignores permission bits, so as root the processes run without that privilege: as the
``nobody`` or ``postgres`` user, or as root without the capabilities that override permission
bits (``setpriv``); the test is skipped if none of these can run this Python.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

import robotino_gym

ENV_ID = "robotino_gym/SplineTracking-v1"

#: Run in each fresh process: the env's step and a model kernel, then the cache counters of
#: every Numba dispatcher in the package's modules, as one JSON line.
CHILD = f"""
import json, sys
import gymnasium as gym
import numpy as np
import robotino_gym
from numba.core.registry import CPUDispatcher
from robotino_gym.model import kernels

env = gym.make({ENV_ID!r})
env.reset(seed=0)
for _ in range(3):
    env.step(env.action_space.sample())
pose = np.zeros(3)
pose[:] = kernels.arc(pose[0], pose[1], pose[2], 0.3, -0.1, 0.5, 0.02)

dispatchers = {{}}
for name, module in list(sys.modules.items()):
    if name.startswith("robotino_gym"):
        for obj in vars(module).values():
            if isinstance(obj, CPUDispatcher):
                dispatchers[id(obj)] = obj
used = [d for d in dispatchers.values() if d.stats.cache_hits or d.stats.cache_misses]
print(json.dumps({{
    "package": robotino_gym.__file__,
    "dispatchers": len(dispatchers),
    "hits": sum(sum(d.stats.cache_hits.values()) for d in used),
    "misses": sum(sum(d.stats.cache_misses.values()) for d in used),
    "cache_paths": sorted({{d.stats.cache_path for d in used}}),
}}))
"""

#: Whether a process can run this Python and is refused a write into a read-only folder.
PROBE = """
import sys
import numba
try:
    open(sys.argv[1] + "/probe", "w")
except PermissionError:
    print("refused")
"""

AS_OTHER_USER = [["runuser", "-m", "-u", user, "--"] for user in ("nobody", "postgres")]
WITHOUT_DAC_CAPABILITIES = [
    "setpriv",
    "--inh-caps=-dac_override,-dac_read_search",
    "--bounding-set=-dac_override,-dac_read_search",
    "--",
]


def _make_read_only(root: Path) -> None:
    for folder, _, files in os.walk(root):
        for f in files:
            os.chmod(os.path.join(folder, f), 0o444)
        os.chmod(folder, 0o555)


def _make_writable(root: Path) -> None:
    for folder, _, files in os.walk(root):
        os.chmod(folder, 0o755)
        for f in files:
            os.chmod(os.path.join(folder, f), 0o644)


def _unprivileged(read_only: Path) -> list[str]:
    """The command prefix that runs a process without permission to write into ``read_only``
    (empty if this process has none already); skips the test if there is none."""
    if os.geteuid() != 0:
        return []
    tried = []
    for prefix in [*AS_OTHER_USER, WITHOUT_DAC_CAPABILITIES]:
        if shutil.which(prefix[0]) is None:
            tried.append(f"{prefix[0]}: not installed")
            continue
        done = subprocess.run(
            [*prefix, sys.executable, "-c", PROBE, str(read_only)],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        if done.returncode == 0 and done.stdout.strip() == "refused":
            return prefix
        tried.append(f"{' '.join(prefix)}: {(done.stderr.strip() or done.stdout.strip())[-200:]}")
    pytest.skip(
        "running as root, which ignores permission bits, and no unprivileged way to run "
        f"{sys.executable} was found: " + "; ".join(tried)
    )


@pytest.fixture
def sandbox() -> Iterator[Path]:
    """A temporary folder that another user can enter (pytest's ``tmp_path`` is private)."""
    base = Path(tempfile.mkdtemp(prefix="robotino_gym_cache_test_"))
    base.chmod(0o755)
    try:
        yield base
    finally:
        _make_writable(base)
        shutil.rmtree(base)


def test_kernels_load_from_the_user_cache_when_the_package_is_read_only(sandbox):
    source = Path(robotino_gym.__file__).parent
    site = sandbox / "site"
    copy = site / "robotino_gym"
    shutil.copytree(source, copy, ignore=shutil.ignore_patterns("__pycache__", "*.nb[ic]"))
    _make_read_only(site)
    home = sandbox / "home"
    home.mkdir()
    home.chmod(0o777)  # the unprivileged process may be another user
    prefix = _unprivileged(site)

    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=str(site), HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))

    def run() -> dict:
        done = subprocess.run(
            [*prefix, sys.executable, "-c", CHILD],
            cwd=home,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    first, second = run(), run()
    assert Path(first["package"]).parent == copy  # the read-only copy, not the checkout
    assert first["dispatchers"] > 0
    assert first["hits"] == 0 and first["misses"] > 0, first  # a fresh cache: compiled
    assert second["hits"] > 0 and second["misses"] == 0, second  # every kernel from the cache
    user_cache = home / ".cache" / "numba"
    for path in first["cache_paths"] + second["cache_paths"]:
        assert Path(path).is_relative_to(user_cache), path
    assert any(user_cache.rglob("*.nbi")) and any(user_cache.rglob("*.nbc"))
    written = [
        p for p in site.rglob("*") if p.name == "__pycache__" or p.suffix in (".nbi", ".nbc")
    ]
    assert written == []
    assert copy.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH) == 0
