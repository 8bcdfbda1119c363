"""The compiled kernels run as plain Python under ``NUMBA_DISABLE_JIT=1`` (for debugging and
coverage) and give the compiled numbers: a few golden cases recorded in a subprocess without
the JIT, compared with the same cases compiled."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from tests import golden

ROOT = Path(__file__).resolve().parents[1]
#: One case per plant, with odometry, localisation and latency in the first.
CASES = (
    "SplineTracking-v1:first_order:residual:realistic",
    "PathFollowing-v1:kinematic:twist:none",
    "PathFollowing-v1:motor:voltage:realistic",
)


def test_the_kernels_run_as_python_and_agree_with_the_compiled_ones(tmp_path):
    out = tmp_path / "python.npz"
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "golden.py"), str(out), *CASES],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    with np.load(out) as data:
        python = {k: data[k] for k in data.files}
    compiled = golden.record(CASES)
    assert set(python) == set(compiled)
    assert golden.differences(python, compiled) == []
