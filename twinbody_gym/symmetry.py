"""The mirror symmetry of the twin-body fall, in the paper's angles and in the observation layout.

The two plates and their hinge ranges are symmetric under the reflection ``x_L → -x_L``
(``M = diag(-1, 1, 1)`` in the L frame; ``docs/paper-reading.md``): a drop and its mirror image,
flown with mirrored torques, stay mirror images for the whole fall. In coordinates:

- orientation matrices (world from body, both bodies): ``R → M R M``; with the 1-2-3 Euler angles
  of Eq. (2) that is ``(θL1, θL2, θL3) → (θL1, -θL2, -θL3)``, since ``M Rx(a) M = Rx(a)`` and
  ``M Ry(b) M = Ry(-b)``, ``M Rz(c) M = Rz(-c)``;
- body angular velocities (axial vectors): ``(ωx, ωy, ωz) → (ωx, -ωy, -ωz)``;
- hinges: ``θR1``, ``θ̇R1`` and the torque ``τx`` (about ``X_L``) keep their sign; ``θR2``,
  ``θ̇R2`` and ``τy`` (about ``Y_R``) change it;
- heights, speeds and times stay;
- goals (:mod:`twinbody_gym.goals`): the goal orientation as the body's, the hinge angles as the
  body's, the flags stay; a face goal's face is mirrored with its normal (``side_left`` and
  ``side_right`` trade places, the other faces stay).

``tests/test_symmetry.py`` flies drops and their mirror images in MuJoCo with mirrored actions
and meets mirrored observations to round-off. The plan library (:mod:`twinbody_gym.library`)
serves each stored plan to a drop and its mirror image; the learned policies (``agents/``) double
every labelled step with it.
"""

from __future__ import annotations

import numpy as np

from twinbody_gym.observation import Goal, Obs
from twinbody_gym.posture import Array

#: The reflection ``x_L → -x_L``.
M = np.diag([-1.0, 1.0, 1.0])
_AXIAL = np.array([1.0, -1.0, -1.0])  # how a body angular velocity's components change
_HINGE = np.array([1.0, -1.0])  # θR1 keeps its sign, θR2 changes it (and τx, τy alike)


def mirror_posture(q: Array) -> Array:
    """The paper's ``q = [θL1, θL2, θL3, θR1, θR2]`` (or ``q̇``) of the mirror image (rad)."""
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, 1.0, -1.0])


def mirror_action(action: Array) -> Array:
    """Actions ``[τx, τy] / tau_max`` (one, or a batch ``(n, 2)``) of the mirror image."""
    return np.asarray(action) * _HINGE


def mirror_observation(obs: Array) -> Array:
    """Observations of the ``TwinBody`` envs of the mirror image: one or a batch ``(n, size)`` of
    ``TwinBody-v0``'s (32) or of ``TwinBody-Goal-v0``'s flat observation (35)."""
    obs = np.asarray(obs)
    size = obs.shape[-1]
    if size not in (Obs.size, Obs.flat_goal_size):
        raise ValueError(f"an observation has {Obs.size} or {Obs.flat_goal_size} entries, got {size}")
    out = obs.copy()
    batch = out.reshape(-1, size)
    src = obs.reshape(-1, size)
    for block in (Obs.R_L, Obs.R_target):
        R = src[:, block].reshape(-1, 3, 3)
        batch[:, block] = (M @ R @ M).reshape(-1, 9)
    for block in (Obs.omega_L, Obs.omega_R):
        batch[:, block] = src[:, block] * _AXIAL
    for block in (Obs.theta_R, Obs.theta_R_dot):
        batch[:, block] = src[:, block] * _HINGE
    if size == Obs.flat_goal_size:  # the goal vector from Obs.R_target on
        batch[:, Obs.goal] = mirror_goal(src[:, Obs.goal])
    return out


def mirror_goal(goal: Array) -> Array:
    """Goal vectors (:class:`~twinbody_gym.observation.Goal`, one or a batch) of the mirror image."""
    goal = np.asarray(goal)
    out = goal.copy()
    batch, src = out.reshape(-1, Goal.size), goal.reshape(-1, Goal.size)
    batch[:, Goal.R] = (M @ src[:, Goal.R].reshape(-1, 3, 3) @ M).reshape(-1, 9)
    batch[:, Goal.theta_R] = src[:, Goal.theta_R] * _HINGE
    return out
