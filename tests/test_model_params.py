"""RobotinoParams: SPEC 3 derived numbers, validation, per-robot arrays and randomisation."""

import dataclasses
import math

import numpy as np
import pytest

from robotino_gym.model import RANDOMISED_FIELDS, RobotinoParams


def test_derived_numbers_of_spec_3():
    p = RobotinoParams()
    assert p.J_AS == pytest.approx(1.8176e-3, rel=1e-4)  # 7.1e-6 * 16^2
    assert p.m_t == pytest.approx(12.7, abs=0.01)
    assert p.J_t == pytest.approx(0.209, abs=0.001)
    assert p.beta == pytest.approx(74.6, abs=0.05)
    assert p.gamma == pytest.approx(3.46, abs=0.01)
    assert p.tau_translation == pytest.approx(0.114, abs=0.001)
    assert p.tau_rotation == pytest.approx(0.054, abs=0.001)


def test_steady_forward_speed_at_full_voltage_closed_form():
    # wheels 1 and 3 at -24 V / +24 V: 1.5 beta u = gamma sqrt(3) 24 (SPEC 3 step 4)
    p = RobotinoParams()
    u = p.gamma * math.sqrt(3.0) * 24.0 / (1.5 * p.beta)
    assert u == pytest.approx(1.28, abs=0.005)


def test_speed_limits_and_traction():
    p = RobotinoParams()
    assert p.max_wheel_speed == pytest.approx(3600 / 60 * 2 * math.pi * 0.04 / 16)
    assert p.max_speed == pytest.approx(0.94, abs=0.01)  # "about 1.0 m/s", every direction
    assert p.max_yaw_rate == pytest.approx(7.14, abs=0.01)  # "about 7 rad/s"
    assert p.traction_limit == pytest.approx(0.6 * 11 * 9.81 / 3)


@pytest.mark.parametrize(
    ("field", "value"),
    [("mass", -1.0), ("mass", 0.0), ("J_r", np.nan), ("R", np.inf), ("b_m", -1e-6)],
)
def test_invalid_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        RobotinoParams(**{field: value})


def test_zero_allowed_where_physical():
    p = RobotinoParams(b_m=0.0, T_c=0.0, J_wheel=0.0)
    assert p.beta > 0


def test_encoder_resolution_must_be_int():
    with pytest.raises(ValueError, match="encoder_resolution"):
        RobotinoParams(encoder_resolution=2000.5)


def test_mismatched_batch_shapes_rejected():
    with pytest.raises(ValueError, match="batch shape"):
        RobotinoParams(mass=np.ones(3) * 11, R=np.ones(4) * 5.95)


def test_array_fields_broadcast_in_derived_quantities():
    masses = np.array([9.0, 11.0, 14.0, 17.0])
    batch = RobotinoParams(mass=masses)
    assert batch.batch_shape == (4,)
    for j, m in enumerate(masses):
        single = RobotinoParams(mass=float(m))
        assert batch.m_t[j] == pytest.approx(single.m_t)
        assert batch.tau_translation[j] == pytest.approx(single.tau_translation)
        assert batch.traction_limit[j] == pytest.approx(single.traction_limit)
        assert batch.select(j).mass == m


def test_where_mixes_robots():
    a = RobotinoParams(mass=np.full(3, 11.0))
    b = RobotinoParams(mass=np.full(3, 15.0), R=6.5)
    mixed = a.where(np.array([True, False, True]), b)
    np.testing.assert_array_equal(mixed.mass, [15.0, 11.0, 15.0])
    np.testing.assert_array_equal(mixed.R, [6.5, 5.95, 6.5])


def test_randomised_spread_and_shapes():
    p = RobotinoParams()
    r = p.randomised(np.random.default_rng(0), 0.1, size=(1000,))
    for name in RANDOMISED_FIELDS:
        values = np.asarray(getattr(r, name))
        nominal = getattr(p, name)
        assert values.shape == (1000,)
        assert np.all(np.abs(values / nominal - 1.0) <= 0.1)
        assert np.std(values / nominal) == pytest.approx(0.1 / math.sqrt(3), rel=0.1)
    np.testing.assert_array_equal(r.k_e, r.k_t)
    assert r.wheel_radius == p.wheel_radius
    assert np.all(r.m_t > 0)


def test_randomised_is_deterministic_and_scalar_without_size():
    p = RobotinoParams()
    a = p.randomised(np.random.default_rng(3), {"mass": 0.2})
    b = p.randomised(np.random.default_rng(3), {"mass": 0.2})
    assert isinstance(a.mass, float)
    assert a.mass == b.mass
    assert a.R == p.R


def test_randomised_bad_scale():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="unknown"):
        RobotinoParams().randomised(rng, {"wheel_radius": 0.1})
    with pytest.raises(ValueError, match="mass"):
        RobotinoParams().randomised(rng, {"mass": 1.5})


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        RobotinoParams().mass = 3.0
