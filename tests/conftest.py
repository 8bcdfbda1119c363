"""Test-suite configuration: reproducible property tests under CI, shared fixtures."""

import json
import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs every property test on the same examples (derandomized), so a red run can be
# reproduced and a green one means the same thing each time; locally examples stay random.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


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
