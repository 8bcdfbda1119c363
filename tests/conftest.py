"""Test-suite configuration: fresh kernel caches, reproducible property tests under CI, shared
fixtures."""

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings

import robotino_gym


def _drop_stale_kernel_caches() -> None:
    """Delete the package's Numba caches when any of its sources changed since they were built.

    Numba checks a cached function against its own file only: a kernel that calls a kernel of
    another module (the step calls the plant) keeps its old machine code when only that other
    module is edited. Installs replace every file and so every cache; in a working tree this
    hook does it before the tests run (caches under ``NUMBA_CACHE_DIR`` are left alone).
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    package = Path(robotino_gym.__file__).parent
    sources = sorted(package.rglob("*.py"))
    digest = hashlib.sha256()
    for path in sources:
        digest.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes())
    stamp = package / "__pycache__" / "kernel-sources.sha256"
    try:
        if stamp.read_text() == digest.hexdigest():
            return
    except OSError:
        pass
    for cached in [*package.rglob("*.nbi"), *package.rglob("*.nbc")]:
        cached.unlink(missing_ok=True)
    try:
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:  # a read-only package: Numba caches elsewhere
        pass


_drop_stale_kernel_caches()

# CI runs every property test on the same examples (derandomized), so a red run can be
# reproduced and a green one means the same thing each time; locally examples stay random.
# No per-example deadline: the first example that reaches a compiled kernel with new argument
# types compiles it (or loads it from the cache), which takes far longer than the example.
settings.register_profile("ci", derandomize=True, print_blob=True, deadline=None)
settings.register_profile("local", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "local")


#: A 1.2 m bend on the free lane: a track file's worth of evaluation that finishes in seconds.
SHORT_BEND = {
    "name": "short_bend",
    "waypoints": [[0.6, 1.12], [1.2, 1.05], [1.8, 1.2]],
    "v_max": 0.5,
    "a_max": 0.35,
}


@pytest.fixture(scope="session")
def short_track_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A track file holding :data:`SHORT_BEND` only."""
    path = tmp_path_factory.mktemp("tracks") / "short.json"
    path.write_text(json.dumps({"tracks": [SHORT_BEND]}))
    return path


@pytest.fixture
def usage_error(capsys: pytest.CaptureFixture[str]) -> Callable[..., str]:
    """``usage_error(main, argv)``: run a script's ``main`` on a command line it must refuse as
    argparse refuses a bad option (exit status 2, one ``error:`` line on stderr, no traceback);
    returns that line."""

    def refused(main: Callable[[list[str]], Any], argv: list[str]) -> str:
        capsys.readouterr()
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and len(err.splitlines()) == 1, err
        return err

    return refused


@pytest.fixture
def refused_here(
    usage_error: Callable[..., str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> Callable[..., str]:
    """``refused_here(main, argv)``: :func:`usage_error` run from an empty working folder (the
    test's ``tmp_path``), which the refused command must leave empty, since a script checks its
    command line before it writes anything; returns the error line."""
    monkeypatch.chdir(tmp_path)

    def refused(main: Callable[[list[str]], Any], argv: list[str]) -> str:
        line = usage_error(main, argv)
        assert list(tmp_path.iterdir()) == [], f"{argv} wrote files before refusing"
        return line

    return refused
