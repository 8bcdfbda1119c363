"""Kinematics against the matrix of SPEC 2 and REC's independent OmniDriveModel lines."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import robotino_gym.model as model
from robotino_gym.model import (
    DRIVE_ANGLES,
    RobotinoParams,
    body_to_world,
    body_twist,
    integrate_pose,
    inverse_kinematic_matrix,
    kinematic_matrix,
    motor_rpm,
    motor_speeds,
    rotation_matrix,
    twist_from_motor_speeds,
    wheel_speeds,
    world_to_body,
    wrap_angle,
)

S3 = math.sqrt(3.0)


def test_inverse_times_matrix_is_identity():
    t = kinematic_matrix()
    np.testing.assert_allclose(inverse_kinematic_matrix() @ t, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(t @ inverse_kinematic_matrix(), np.eye(3), atol=1e-14)
    np.testing.assert_allclose(inverse_kinematic_matrix(), np.linalg.inv(t), atol=1e-13)


def test_matrix_rows_are_drive_directions():
    # q_j = cos(Theta_j) u + sin(Theta_j) v + l w   (2.11)
    t = kinematic_matrix()
    np.testing.assert_allclose(t[:, 0], np.cos(DRIVE_ANGLES), atol=1e-15)
    np.testing.assert_allclose(t[:, 1], np.sin(DRIVE_ANGLES), atol=1e-15)
    np.testing.assert_allclose(t[:, 2], 0.132)


def test_transpose_product_is_diagonal():
    t = kinematic_matrix()
    np.testing.assert_allclose(t.T @ t, np.diag([1.5, 1.5, 3 * 0.132**2]), atol=1e-15)


def test_public_names_exist():
    assert model.wheel_speeds is wheel_speeds
    assert model.body_twist is body_twist


def test_against_rec_lines():
    rng = np.random.default_rng(1)
    twist = rng.uniform(-1, 1, size=(50, 3)) * [1.0, 1.0, 5.0]
    u, v, w = twist.T
    k, rb = 3819.7, 0.132  # rpm per m/s, m (REC OmniDriveModel / controld2)
    rec = np.stack(
        [
            (-S3 / 2 * u + 0.5 * v + rb * w) * k,
            (-v + rb * w) * k,
            (S3 / 2 * u + 0.5 * v + rb * w) * k,
        ],
        axis=-1,
    )
    np.testing.assert_allclose(motor_rpm(twist), rec, rtol=1e-5)
    assert 60 * 16 / (2 * math.pi * 0.040) == pytest.approx(k, abs=0.05)


@pytest.mark.parametrize(
    ("twist", "expected"),
    [
        ((1.0, 0.0, 0.0), (-S3 / 2, 0.0, S3 / 2)),  # pure forward: wheel 2 stands
        ((0.0, 1.0, 0.0), (0.5, -1.0, 0.5)),  # pure sideways (left)
        ((0.0, 0.0, 1.0), (0.132, 0.132, 0.132)),  # pure rotation: all wheels l w
    ],
)
def test_pure_motions(twist, expected):
    np.testing.assert_allclose(wheel_speeds(twist), expected, atol=1e-15)
    np.testing.assert_allclose(body_twist(expected), twist, atol=1e-14)


def test_motor_speeds_gear_and_radius():
    omega = motor_speeds([0.0, 0.0, 1.0])
    np.testing.assert_allclose(omega, 16 * 0.132 / 0.04)  # (2.7)
    np.testing.assert_allclose(twist_from_motor_speeds(omega), [0, 0, 1], atol=1e-14)


@given(
    st.lists(st.floats(-3, 3, allow_nan=False), min_size=3, max_size=3),
    st.floats(0.05, 0.3),
)
def test_round_trip(twist, ll):
    p = RobotinoParams(wheel_distance=ll)
    np.testing.assert_allclose(body_twist(wheel_speeds(twist, p), p), twist, atol=1e-12)
    omega = motor_speeds(twist, p)
    np.testing.assert_allclose(twist_from_motor_speeds(omega, p), twist, atol=1e-12)


def test_batch_axes_and_per_robot_distance():
    rng = np.random.default_rng(2)
    twist = rng.normal(size=(5, 4, 3))
    q = wheel_speeds(twist)
    assert q.shape == (5, 4, 3)
    np.testing.assert_allclose(q, np.einsum("ij,...j->...i", kinematic_matrix(), twist))
    ll = np.array([0.125, 0.13, 0.132, 0.14])
    p = RobotinoParams(wheel_distance=ll)
    q = wheel_speeds(twist, p)
    for j in range(4):
        single = RobotinoParams(wheel_distance=float(ll[j]))
        np.testing.assert_allclose(q[:, j], wheel_speeds(twist[:, j], single))
    assert kinematic_matrix(p).shape == (4, 3, 3)
    np.testing.assert_allclose(
        inverse_kinematic_matrix(p) @ kinematic_matrix(p),
        np.broadcast_to(np.eye(3), (4, 3, 3)),
        atol=1e-14,
    )
    # one twist for a batch of robots broadcasts too
    assert body_twist(np.ones(3), p).shape == (4, 3)


def test_rotation_matrix_and_frames():
    phi = np.array([0.0, 0.3, -2.0, math.pi])
    r = rotation_matrix(phi)
    assert r.shape == (4, 3, 3)
    eye = np.broadcast_to(np.eye(3), r.shape)
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), eye, atol=1e-15)
    vec = np.array([[1.0, 2.0, 0.5]] * 4)
    np.testing.assert_allclose(world_to_body(vec, phi), np.einsum("...ij,...j->...i", r, vec))
    np.testing.assert_allclose(body_to_world(world_to_body(vec, phi), phi), vec, atol=1e-14)
    # robot facing +y (phi = 90 deg): world +y is body forward
    np.testing.assert_allclose(world_to_body([0.0, 1.0], math.pi / 2), [1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(body_to_world([1.0, 0.0, 0.2], math.pi / 2), [0, 1, 0.2], atol=1e-15)


def test_wrap_angle_range():
    a = np.array([math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 0.0, 7.0, -7.0, 1e-17])
    w = wrap_angle(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(w[:4], math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_property(a):
    w = float(wrap_angle(a))
    assert -math.pi < w <= math.pi
    k = (a - w) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-9


@pytest.mark.parametrize("twist", [(0.5, 0.2, 0.0), (0.5, -0.3, 2.0), (0.0, 0.0, -4.0)])
def test_integrate_pose_exact_for_constant_twist(twist):
    pose0 = np.array([1.0, 2.0, 0.7])

    def rhs(_t, z):
        return body_to_world(np.asarray(twist), z[2])

    sol = solve_ivp(rhs, (0, 1.3), pose0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(integrate_pose(pose0, twist, 1.3), sol.y[:, -1], atol=1e-9)


def test_integrate_pose_full_circle():
    # 2 pi / w seconds at constant twist returns to the start
    pose = integrate_pose([0.5, 0.5, 0.0], [0.4, 0.1, 2.0], math.pi)
    np.testing.assert_allclose(pose, [0.5, 0.5, 2 * math.pi], atol=1e-14)


def test_shape_errors():
    with pytest.raises(ValueError, match="twist"):
        wheel_speeds([1.0, 2.0])
    with pytest.raises(ValueError, match="wheel_speeds"):
        body_twist(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="vec_world"):
        world_to_body(1.0, 0.0)
