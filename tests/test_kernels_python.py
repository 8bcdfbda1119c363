"""The compiled kernels run as plain Python under ``NUMBA_DISABLE_JIT=1`` (for debugging and
coverage) and give the compiled numbers: a few golden cases recorded in a subprocess without
the JIT, compared with the same cases compiled."""

from pathlib import Path

from tests import golden

ROOT = Path(__file__).resolve().parents[1]
#: One case per plant, with odometry, localisation and latency in the first.
CASES = (
    "SplineTracking-v1:first_order:residual:realistic",
    "PathFollowing-v1:kinematic:twist:none",
    "PathFollowing-v1:motor:voltage:realistic",
)


def test_the_kernels_run_as_python_and_agree_with_the_compiled_ones(tmp_path):
    python = golden.record_in_process(
        CASES, tmp_path / "python.npz", ROOT, env={"NUMBA_DISABLE_JIT": "1"}
    )
    compiled = golden.record(CASES)
    assert set(python) == set(compiled)
    assert golden.differences(python, compiled) == []
