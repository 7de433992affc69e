"""The paper's angles and the simulator's quaternions, both ways; orientation errors.

Conventions (paper Sec. II):

* ``q = [θL1, θL2, θL3, θR1, θR2]`` (Eq. 11), radians.
* ``R_L = Rx(θL1) · Ry(θL2) · Rz(θL3)``: the L-body's orientation in the ground-parallel frame,
  1-2-3 Euler angles, Eq. (2) with its two typesetting errors fixed (entry (1,3) is ``S_L2`` and
  entry (3,1) is ``-C_L1 S_L2 C_L3 + S_L1 S_L3``).
* ``R_LR = Rx(θR1) · Ry(θR2)``: the R-body relative to the L-body, Eq. (3).
* Quaternions are ``[w, x, y, z]`` (MuJoCo's order) with ``w >= 0`` where we choose the sign.

Euler angles are singular at ``θL2 = ±π/2``; everything inside the package carries orientation
as quaternions or matrices and converts to angles only at the edges.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def rot_x(a: float) -> Array:
    """Rotation by ``a`` (rad) about X."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> Array:
    """Rotation by ``a`` (rad) about Y."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> Array:
    """Rotation by ``a`` (rad) about Z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler123_to_matrix(theta_L: ArrayLike) -> Array:
    """``R_L = Rx(θL1) Ry(θL2) Rz(θL3)``, Eq. (2) corrected."""
    t1, t2, t3 = np.asarray(theta_L, dtype=float)
    return rot_x(t1) @ rot_y(t2) @ rot_z(t3)


def matrix_to_euler123(R: ArrayLike) -> Array:
    """Inverse of :func:`euler123_to_matrix`, with ``θL2 ∈ [-π/2, π/2]``.

    At the singularity ``θL2 = ±π/2`` only ``θL1 ± θL3`` is defined; ``θL3 = 0`` is returned then.
    """
    R = np.asarray(R, dtype=float)
    s2 = np.clip(R[0, 2], -1.0, 1.0)
    c2 = np.hypot(R[0, 0], R[0, 1])
    t2 = np.arctan2(s2, c2)
    if c2 < 1e-9:
        # Gimbal lock: R = Rx(t1 ± t3)·Ry(±π/2); put all of it into t1.
        return np.array([np.arctan2(R[2, 1], R[1, 1]), t2, 0.0])
    return np.array([np.arctan2(-R[1, 2], R[2, 2]), t2, np.arctan2(-R[0, 1], R[0, 0])])


def hinge_matrix(theta_R: ArrayLike) -> Array:
    """``R_LR = Rx(θR1) Ry(θR2)``, Eq. (3)."""
    t1, t2 = np.asarray(theta_R, dtype=float)
    return rot_x(t1) @ rot_y(t2)


def matrix_to_quat(R: ArrayLike) -> Array:
    """Unit quaternion ``[w, x, y, z]`` (``w >= 0``) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    diag = np.diag(R)
    k = int(np.argmax(np.r_[tr, diag]))
    if k == 0:
        w = 0.5 * np.sqrt(1.0 + tr)
        q = np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)])
    else:
        i = k - 1
        j, m = (i + 1) % 3, (i + 2) % 3
        v = np.zeros(3)
        v[i] = 0.5 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[m, m], 0.0))
        v[j] = (R[j, i] + R[i, j]) / (4 * v[i])
        v[m] = (R[m, i] + R[i, m]) / (4 * v[i])
        w = (R[m, j] - R[j, m]) / (4 * v[i])
        q = np.r_[w, v]
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_to_matrix(quat: ArrayLike) -> Array:
    """Rotation matrix of a quaternion ``[w, x, y, z]`` (normalised first)."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_rates_to_body_rates(theta_L: ArrayLike, theta_L_dot: ArrayLike) -> Array:
    """L-body angular velocity in its own frame from the Euler-angle rates, Eq. (7)."""
    _, t2, t3 = np.asarray(theta_L, dtype=float)
    return _euler_rate_matrix(t2, t3) @ np.asarray(theta_L_dot, dtype=float)


def body_rates_to_euler_rates(theta_L: ArrayLike, omega_L: ArrayLike) -> Array:
    """Inverse of :func:`euler_rates_to_body_rates` (singular at ``θL2 = ±π/2``)."""
    _, t2, t3 = np.asarray(theta_L, dtype=float)
    if abs(np.cos(t2)) < 1e-9:
        raise ValueError(f"Euler-angle rates are undefined at θL2 = {t2!r} rad (gimbal lock)")
    return np.linalg.solve(_euler_rate_matrix(t2, t3), np.asarray(omega_L, dtype=float))


def _euler_rate_matrix(t2: float, t3: float) -> Array:
    c2, s2, c3, s3 = np.cos(t2), np.sin(t2), np.cos(t3), np.sin(t3)
    return np.array([[c2 * c3, s3, 0.0], [-c2 * s3, c3, 0.0], [s2, 0.0, 1.0]])


def body_R_rates(theta_R: ArrayLike, omega_L: ArrayLike, theta_R_dot: ArrayLike) -> Array:
    """R-body angular velocity in R's frame, from L's body rates and the hinge rates (Eq. 8)."""
    t2 = float(np.asarray(theta_R, dtype=float)[1])
    d1, d2 = np.asarray(theta_R_dot, dtype=float)
    # ω_R = R_LRᵀ ω_L + Ry(θR2)ᵀ [θ̇R1, 0, 0] + [0, θ̇R2, 0]
    Ry = rot_y(t2)
    return (
        hinge_matrix(theta_R).T @ np.asarray(omega_L, dtype=float)
        + Ry.T @ np.array([d1, 0.0, 0.0])
        + np.array([0.0, d2, 0.0])
    )


def rotation_vector(R: ArrayLike) -> Array:
    """Rotation vector (axis times angle, rad) of a rotation matrix; the log map of SO(3)."""
    q = matrix_to_quat(R)
    s = np.linalg.norm(q[1:])
    return np.zeros(3) if s < 1e-12 else 2.0 * np.arctan2(s, q[0]) * q[1:] / s


def rotation_from_vector(v: ArrayLike) -> Array:
    """Rotation matrix of a rotation vector (Rodrigues' formula); the exp map of SO(3)."""
    v = np.asarray(v, dtype=float)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def geodesic_angle(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle (rad, in [0, π]) of the rotation that takes ``R_a`` to ``R_b``."""
    q = matrix_to_quat(np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float))
    return float(2.0 * np.arctan2(np.linalg.norm(q[1:]), abs(q[0])))


def direction_angle(u: ArrayLike, v: ArrayLike) -> float:
    """Angle (rad, in [0, π]) between two vectors; robust near 0 and π."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    return float(np.arctan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v)))


def wrap_angle(a: ArrayLike) -> Array:
    """Angles wrapped to ``(-π, π]``."""
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, 2 * np.pi)
