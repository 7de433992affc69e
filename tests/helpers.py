"""Independent measurements on the MuJoCo state, used by several tests."""

from __future__ import annotations

import mujoco
import numpy as np

from twinbody_gym.model import BODY_NAMES


def body_momenta(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angular momentum about the combined CoM (world frame): the total and each body's share.

    Computed from first principles, H_i = R I Rᵀ ω + m (r - c) × (v - v_c), with each body's CoM
    velocity and angular velocity from MuJoCo's Jacobians (not from MuJoCo's own subtree momentum).
    The bodies' shares are what must cancel: their sum is the total.
    """
    mujoco.mj_forward(model, data)
    ids = [model.body(name).id for name in BODY_NAMES]
    masses = model.body_mass[ids]
    c = (masses[:, None] * data.xipos[ids]).sum(0) / masses.sum()
    velocities = []
    for b in ids:
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacBodyCom(model, data, jacp, jacr, b)
        velocities.append((jacp @ data.qvel, jacr @ data.qvel))
    v_c = sum(m * v for m, (v, _) in zip(masses, velocities)) / masses.sum()
    shares = []
    for b, m, (v, w) in zip(ids, masses, velocities):
        R = data.ximat[b].reshape(3, 3)
        shares.append(R @ np.diag(model.body_inertia[b]) @ R.T @ w + m * np.cross(data.xipos[b] - c, v - v_c))
    return shares[0] + shares[1], shares[0], shares[1]


def com_position(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The combined centre of mass (m) from the bodies' own CoM positions."""
    mujoco.mj_forward(model, data)
    ids = [model.body(name).id for name in BODY_NAMES]
    masses = model.body_mass[ids]
    return (masses[:, None] * data.xipos[ids]).sum(0) / masses.sum()
