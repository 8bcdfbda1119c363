"""Pose-estimate metrics (robotino_gym.metrics.estimate_metrics) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from robotino_gym.metrics import ESTIMATE_METRICS, estimate_metrics, metric_axis_label
from robotino_gym.trajectory import SplinePath


def test_a_parallel_offset_on_a_straight_path() -> None:
    path = SplinePath([[0.0, 0.0], [2.0, 0.0]])
    s = np.linspace(0.1, 1.9, 50)
    estimate = np.column_stack([s, np.full_like(s, 0.01)])  # 10 mm beside the path
    reference = np.column_stack([s - 0.002, np.zeros_like(s)])  # 2 mm ahead of it
    m = estimate_metrics(path, estimate, reference, s)
    assert set(m) == set(ESTIMATE_METRICS)
    assert m["mse_path_est_mm2"] == pytest.approx(100.0, rel=1e-6)
    assert m["max_path_error_est_mm"] == pytest.approx(10.0, rel=1e-6)
    assert m["mse_tracking_est_mm2"] == pytest.approx(104.0, rel=1e-9)  # 10^2 + 2^2
    assert m["max_tracking_error_est_mm"] == pytest.approx(np.hypot(10.0, 2.0), rel=1e-9)
    assert m["goal_error_est_mm"] == pytest.approx(np.hypot(100.0, 10.0), rel=1e-6)  # at 1.9 m


def test_bad_shapes_are_refused() -> None:
    path = SplinePath([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="estimate_xy and reference_xy"):
        estimate_metrics(path, np.zeros((3, 2)), np.zeros((2, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="arc_length must have shape"):
        estimate_metrics(path, np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(2))


def test_axis_labels_carry_the_unit() -> None:
    assert metric_axis_label("transport_time_s") == "transport time [s]"
    assert metric_axis_label("mse_path_est_mm2") == "mean squared path deviation, estimate [mm^2]"
    assert metric_axis_label("success") == "success rate"


def test_summarise_is_the_metrics_formula_bit_for_bit() -> None:
    """:func:`summarise`, compiled per episode, against its NumPy statement on random sums."""
    from robotino_gym.metrics import METRIC_UNITS, summarise

    rng = np.random.default_rng(0)
    m = 2000
    steps = rng.integers(0, 3000, m)
    sums = rng.uniform(0.0, 5.0, (m, 5)) * rng.choice([1e-6, 1e-3, 1.0, 10.0], (m, 5))
    goal, moved, planned = rng.uniform(0, 1, m), rng.uniform(0, 60, m), rng.uniform(0, 60, m)
    success, collision = rng.random(m) < 0.5, rng.random(m) < 0.3
    n = np.maximum(steps, 1)
    expected = {
        "mse_path_mm2": sums[:, 0] / n * 1e6,
        "rms_path_error_mm": np.sqrt(sums[:, 0] / n) * 1e3,
        "max_path_error_mm": sums[:, 1] * 1e3,
        "goal_error_mm": goal * 1e3,
        "rms_tracking_error_mm": np.sqrt(sums[:, 2] / n) * 1e3,
        "max_tracking_error_mm": sums[:, 3] * 1e3,
        "rms_heading_error_deg": np.degrees(np.sqrt(sums[:, 4] / n)),
        "transport_time_s": moved,
        "planned_time_s": planned,
        "success": success.astype(float),
        "collision": collision.astype(float),
    }
    out = np.zeros((len(METRIC_UNITS), m))
    for j in range(m):
        summarise(out, j, int(steps[j]), sums, j, 0, goal[j], moved[j], planned[j],
                  bool(success[j]), bool(collision[j]))  # fmt: skip
    assert list(expected) == list(METRIC_UNITS)
    for row, (key, value) in zip(out, expected.items(), strict=True):
        np.testing.assert_array_equal(row, value, err_msg=key)
