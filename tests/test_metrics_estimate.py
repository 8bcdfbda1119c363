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
