"""Conversions between the paper's angles (Eq. 2, 3, 7) and matrices/quaternions."""

import numpy as np
import pytest

from twinbody_gym import posture

rng = np.random.default_rng(1)
ANGLES = [rng.uniform([-np.pi, -np.pi / 2 + 0.01, -np.pi], [np.pi, np.pi / 2 - 0.01, np.pi]) for _ in range(50)]


def eq2_corrected(t1: float, t2: float, t3: float) -> np.ndarray:
    """Eq. (2) as printed, with entry (1,3) = S_L2 and entry (3,1) = -C1 S2 C3 + S1 S3."""
    C1, C2, C3 = np.cos([t1, t2, t3])
    S1, S2, S3 = np.sin([t1, t2, t3])
    return np.array(
        [
            [C2 * C3, -C2 * S3, S2],
            [S1 * S2 * C3 + C1 * S3, -S1 * S2 * S3 + C1 * C3, -S1 * C2],
            [-C1 * S2 * C3 + S1 * S3, C1 * S2 * S3 + S1 * C3, C1 * C2],
        ]
    )


@pytest.mark.parametrize("theta", ANGLES[:10])
def test_euler123_is_eq2_corrected(theta):
    np.testing.assert_allclose(posture.euler123_to_matrix(theta), eq2_corrected(*theta), atol=1e-14)


def test_hinge_matrix_is_eq3():
    for t1, t2 in rng.uniform(-3, 3, size=(10, 2)):
        C1, C2, S1, S2 = np.cos(t1), np.cos(t2), np.sin(t1), np.sin(t2)
        eq3 = np.array([[C2, 0, S2], [S1 * S2, C1, -S1 * C2], [-C1 * S2, S1, C1 * C2]])
        np.testing.assert_allclose(posture.hinge_matrix([t1, t2]), eq3, atol=1e-14)


@pytest.mark.parametrize("theta", ANGLES)
def test_round_trips(theta):
    R = posture.euler123_to_matrix(theta)
    np.testing.assert_allclose(posture.matrix_to_euler123(R), theta, atol=1e-10)
    q = posture.matrix_to_quat(R)
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
    np.testing.assert_allclose(posture.quat_to_matrix(q), R, atol=1e-12)


def test_quat_round_trip_near_half_turns():
    # Shepperd's method must stay accurate where the trace is near -1 (rotations near π).
    for axis in np.eye(3):
        for angle in (np.pi, np.pi - 1e-7):
            K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
            np.testing.assert_allclose(posture.quat_to_matrix(posture.matrix_to_quat(R)), R, atol=1e-12)


def test_gimbal_lock_returns_an_equivalent_matrix():
    R = posture.euler123_to_matrix([0.3, np.pi / 2, 0.5])
    np.testing.assert_allclose(posture.euler123_to_matrix(posture.matrix_to_euler123(R)), R, atol=1e-12)
    with pytest.raises(ValueError, match="gimbal lock"):
        posture.body_rates_to_euler_rates([0.3, np.pi / 2, 0.5], [1, 0, 0])


@pytest.mark.parametrize("theta", ANGLES[:10])
def test_eq7_body_rates_match_the_rotation_derivative(theta):
    theta_dot = rng.normal(size=3)
    h = 1e-6
    R_dot = (posture.euler123_to_matrix(theta + h * theta_dot) - posture.euler123_to_matrix(theta - h * theta_dot)) / (
        2 * h
    )
    W = posture.euler123_to_matrix(theta).T @ R_dot  # = [ω_L]x in the body frame
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(posture.euler_rates_to_body_rates(theta, theta_dot), omega, atol=1e-8)
    np.testing.assert_allclose(posture.body_rates_to_euler_rates(theta, omega), theta_dot, atol=1e-7)


def test_R_body_rates_match_the_rotation_derivative():
    theta_L, theta_R = ANGLES[0], np.array([0.7, -0.4])
    omega_L, theta_R_dot = rng.normal(size=3), rng.normal(size=2)
    theta_L_dot = posture.body_rates_to_euler_rates(theta_L, omega_L)
    h = 1e-6

    def R_R(s: float) -> np.ndarray:
        return posture.euler123_to_matrix(theta_L + s * theta_L_dot) @ posture.hinge_matrix(theta_R + s * theta_R_dot)

    W = R_R(0).T @ (R_R(h) - R_R(-h)) / (2 * h)
    omega_R = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(posture.body_R_rates(theta_R, omega_L, theta_R_dot), omega_R, atol=1e-8)


def test_geodesic_and_direction_angles():
    assert posture.geodesic_angle(np.eye(3), posture.rot_z(0.3)) == pytest.approx(0.3)
    assert posture.geodesic_angle(np.eye(3), posture.rot_x(np.pi)) == pytest.approx(np.pi)
    assert posture.geodesic_angle(posture.rot_y(1.0), posture.rot_y(1.0)) == pytest.approx(0.0, abs=1e-12)
    assert posture.direction_angle([0, 0, 1], [0, 0, -1]) == pytest.approx(np.pi)
    assert posture.direction_angle([1, 0, 0], [1, 1e-9, 0]) == pytest.approx(1e-9, rel=1e-6)
    np.testing.assert_allclose(posture.wrap_angle([3 * np.pi, -np.pi / 2, np.pi]), [np.pi, -np.pi / 2, np.pi])


def test_rotation_vector_round_trips():
    for v in ([0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [0.0, 3.0, 0.0]):
        R = posture.rotation_from_vector(v)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(posture.rotation_vector(R), v, atol=1e-12)
    np.testing.assert_allclose(posture.rotation_from_vector([0, 0, 0.7]), posture.rot_z(0.7), atol=1e-15)
