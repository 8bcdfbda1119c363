"""Today's environments against golden rollouts of the code at ``golden.PINNED``.

The pinned commit's ``robotino_gym/`` is extracted from git history into a temporary directory
and recorded there by ``tests/golden.py`` in a subprocess (its recording is cached in pytest's
cache, keyed by the commit and the recorder's source); the working tree is recorded in this
process. Both must agree to ``golden.ATOL`` in every field, except where a difference is
intended: :data:`INTENDED` names those cases with the reason, and the test checks that they do
differ, so the exemption cannot outlive its reason.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import tarfile
from pathlib import Path

import numpy as np
import pytest

from tests import golden

ROOT = Path(__file__).resolve().parents[1]
#: Cases run by the default suite (the full matrix is ``-m slow``).
QUICK = (
    "SplineTracking-v1:first_order:twist:realistic",
    "PathFollowing-v1:kinematic:residual:none",
    "SplineTracking-v0:motor:voltage:none",
)
#: Cases whose difference from the pinned code is intended: case name -> reason. None so far:
#: the curvature profile now plans with the robot's limits from RobotinoParams (wheels
#: 0.942 m/s, yaw 7.14 rad/s, instead of copies of 1.0 and 7.0), but in its golden cases
#: (v_max 1, a_max 1, a_lat_max 0.5) the wheel limit never binds, so their rollouts are
#: unchanged; tests/test_trajectory_profiles.py checks the limit where it binds.
INTENDED: dict[str, str] = {}


def _pinned_source(dest: Path) -> Path:
    """The pinned commit's ``robotino_gym/`` package, extracted from git into ``dest``."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("the golden rollouts are recorded from git history; not a git checkout")
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", golden.PINNED, "robotino_gym"],
        capture_output=True,
        check=False,
    )
    if archive.returncode != 0:
        pytest.fail(
            f"commit {golden.PINNED} is not in this clone's history (a shallow clone?): "
            f"{archive.stderr.decode().strip()}"
        )
    archive_path = dest / "pinned.tar"
    archive_path.write_bytes(archive.stdout)
    with tarfile.open(archive_path) as tar:
        tar.extractall(dest, filter="data")
    return dest


def _recorded_at_pin(request: pytest.FixtureRequest, names: tuple[str, ...]) -> dict:
    source = (ROOT / "tests" / "golden.py").read_bytes()
    key = hashlib.sha256(golden.PINNED.encode() + source + "\0".join(names).encode())
    tmp = Path(request.getfixturevalue("tmp_path"))
    store = getattr(request.config, "cache", None)  # None with -p no:cacheprovider
    folder = Path(store.mkdir("golden_rollouts")) if store is not None else tmp
    cache = folder / f"{key.hexdigest()[:24]}.npz"
    if not cache.exists():
        golden.record_in_process(names, tmp / "golden.npz", _pinned_source(tmp))
        if cache != tmp / "golden.npz":
            shutil.copyfile(tmp / "golden.npz", cache)
    with np.load(cache) as data:
        return {k: data[k] for k in data.files}


def _check(request: pytest.FixtureRequest, names: tuple[str, ...]) -> None:
    want = _recorded_at_pin(request, names)
    got = golden.record(names)
    failures = []
    for name in names:
        ends = len(want[f"{name}/single/end_step"]) + len(want[f"{name}/batch/final_at"])
        if ends == 0:
            failures.append(f"{name}: no episode ended; the goldens must cover a reset")
        mine = {k: v for k, v in want.items() if k.startswith(f"{name}/")}
        found = golden.differences(mine, got)
        if name in INTENDED and not found:
            failures.append(f"{name} is listed as intentionally different but matches")
        elif name not in INTENDED and found:
            failures.append(f"{name} departs from the goldens:\n  " + "\n  ".join(found[:20]))
    assert not failures, "\n".join(failures)


def test_quick_cases_match_the_goldens(request):
    _check(request, QUICK)


@pytest.mark.slow
def test_every_case_matches_the_goldens(request):
    _check(request, tuple(golden.cases()))


def test_the_goldens_cover_every_mode_and_id():
    table = golden.cases()
    import robotino_gym
    from robotino_gym.envs.config import MODES

    assert set(golden.MODES) == set(MODES)
    assert set(golden.ENV_IDS) == set(robotino_gym.ENV_IDS)
    for env_id in golden.ENV_IDS:
        for plant, action in MODES:
            for dist in ("none", "realistic"):
                short = env_id.split("/")[1]
                assert f"{short}:{plant}:{action}:{dist}" in table
