"""Desired landing postures as goals: their kinds, their vectors, their distribution.

The goals of ``TwinBody-Goal-v0``. A goal is a :class:`~twinbody_gym.targets.Target` of one of four
kinds, which differ in what they fix and so in which rules of the success criterion
(:mod:`twinbody_gym.success`) apply:

| kind                  | fixes                                                     | rules      | e.g.                               |
|-----------------------|-----------------------------------------------------------|------------|------------------------------------|
| ``"face"``            | the L-body face that lands first; the turn about the vertical free | 1, 2, 3 | battery face down (``TwinBody-v0``) |
| ``"face_hinge"``      | the face, and both hinge angles                           | 1, 2, 3, 4 | battery face down, R-body at 90°   |
| ``"orientation"``     | the L-body's whole orientation (the paper's Ψ, Eq. 29)    | 1, 2       | Table I, Case 1 and Case 2         |
| ``"orientation_hinge"`` | the whole orientation and both hinge angles (Table I's desired q) | 1, 2, 4 | Table I's postures         |

As a vector (:class:`~twinbody_gym.observation.Goal`, 13 entries): the target L-body orientation
``R*`` (row-major; for a face goal the one with zero yaw), a yaw-free flag, the hinge angles ``θR*``
(zeros where free) and a hinges-fixed flag. The *achieved* goal of a state has the same layout: its
``R_L`` and ``θR``, with the flags of the goal it is compared with, so that a goal relabelled from
an achieved one (hindsight relabelling) keeps its kind. The first ten entries are where
``TwinBody-v0`` puts its target in its observation (entries 22-31).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from twinbody_gym import posture
from twinbody_gym.cases import case_target
from twinbody_gym.observation import Goal, Obs
from twinbody_gym.params import TwinBodyParams, half_sizes, plate_vertices
from twinbody_gym.posture import Array
from twinbody_gym.targets import FACE_NORMALS, Target, face_target

#: The goal kinds, in the order of the table above.
GOAL_KINDS = ("face", "face_hinge", "orientation", "orientation_hinge")
#: Named hinge postures ``(θR1, θR2)`` (rad) of the goals that fix the hinges: Table I's two (open at
#: a right angle, Case 1; closed, Case 2) and open flat.
HINGE_POSTURES: dict[str, tuple[float, float]] = {
    "flat": (0.0, 0.0),
    "right_angle": (math.pi / 2, 0.0),
    "closed": (math.pi, 0.0),
}
#: A face goal with fixed hinges is drawn only if, with the face down, every R-body vertex is at
#: least this high above the L-body's lowest point (m): the face can then touch first. An
#: orientation goal with fixed hinges only needs the R-body no lower than the L-body (Table I's
#: Case 2 lands closed on both halves' edges).
MIN_GOAL_CLEARANCE = 2e-3  # the exact terminal set's clearance (ocp.EXACT_CLEARANCE)
#: Entries of a rotation matrix given as a goal may be this far from orthonormal.
ROTATION_TOLERANCE = 1e-6


def goal_kind(target: Target) -> str:
    """The kind of ``target`` (one of :data:`GOAL_KINDS`)."""
    base = "face" if target.yaw_free else "orientation"
    return f"{base}_hinge" if target.fixes_hinges else base


def goal_vector(target: Target) -> Array:
    """The goal vector (13,) of ``target``."""
    g = np.zeros(Goal.size)
    g[Goal.R] = target.R.ravel()
    g[Goal.yaw_free] = float(target.yaw_free)
    if target.theta_R is not None:
        g[Goal.theta_R] = target.theta_R
        g[Goal.hinges_fixed] = 1.0
    return g


def target_from_vector(goal: ArrayLike) -> Target:
    """The target of a goal vector (13,), the inverse of :func:`goal_vector`: a face goal is the
    face whose outward normal the vector's orientation puts down (the nearest, so that a vector
    read back from float32 storage still names it), an orientation goal its matrix."""
    g = np.asarray(goal, dtype=float)
    if g.shape != (Goal.size,) or not np.all(np.isfinite(g)):
        raise ValueError(f"a goal vector has {Goal.size} finite entries, got {goal!r}")
    R = g[Goal.R].reshape(3, 3)
    theta_R = tuple(g[Goal.theta_R]) if g[Goal.hinges_fixed] > 0.5 else None
    if g[Goal.yaw_free] < 0.5:
        return Target(name="orientation", R=R, theta_R=theta_R)  # type: ignore[arg-type]
    down = R.T @ np.array([0.0, 0.0, -1.0])  # the body-frame direction the goal puts down
    face = min(FACE_NORMALS, key=lambda f: float(np.linalg.norm(np.asarray(FACE_NORMALS[f]) - down)))
    return face_target(face, theta_R)


def target_from_observation(obs: ArrayLike) -> Target:
    """The target an env's observation carries: ``TwinBody-Goal-v0``'s flat observation (35, its
    goal with the hinge angles) or ``TwinBody-v0``'s (32, the target's orientation and yaw flag,
    hinges free)."""
    obs = np.asarray(obs, dtype=float)
    if len(obs) >= Obs.flat_goal_size:
        return target_from_vector(obs[Obs.goal])
    return target_from_vector(np.r_[obs[Obs.R_target], obs[Obs.yaw_free], 0.0, 0.0, 0.0])


def achieved_goal(R_L: ArrayLike, theta_R: ArrayLike, desired: ArrayLike) -> Array:
    """The achieved goal (13,) of a state with L-body orientation ``R_L`` and hinge angles ``theta_R``,
    in the terms of the goal ``desired`` (its flags)."""
    g = np.array(desired, dtype=float)
    g[Goal.R] = np.asarray(R_L, dtype=float).ravel()
    g[Goal.theta_R] = theta_R
    return g


def goal_errors(achieved: ArrayLike, desired: ArrayLike) -> tuple[Array, Array]:
    """Orientation error (rad) and hinge error (rad) of ``achieved`` to ``desired`` goal vectors,
    over any leading dimensions (a batch, as hindsight relabelling asks).

    The orientation error is the geodesic angle between the orientations, or for a yaw-free goal the
    angle between the directions that each puts down (the third rows of the matrices); the hinge
    error is the larger hinge angle difference, 0 where the goal leaves them free.
    """
    a, d = np.asarray(achieved, dtype=float), np.asarray(desired, dtype=float)
    Ra = a[..., Goal.R].reshape(*a.shape[:-1], 3, 3)
    Rd = d[..., Goal.R].reshape(*d.shape[:-1], 3, 3)
    cos_face = np.sum(Ra[..., 2, :] * Rd[..., 2, :], axis=-1)
    cos_full = (np.sum(Ra * Rd, axis=(-2, -1)) - 1.0) / 2.0
    yaw_free = d[..., Goal.yaw_free] > 0.5
    orientation = np.arccos(np.clip(np.where(yaw_free, cos_face, cos_full), -1.0, 1.0))
    hinge = np.max(np.abs(a[..., Goal.theta_R] - d[..., Goal.theta_R]), axis=-1)
    return orientation, np.where(d[..., Goal.hinges_fixed] > 0.5, hinge, 0.0)


def face_clearance(params: TwinBodyParams, R_L: ArrayLike, theta_R: ArrayLike) -> float:
    """Height (m) of the R-body's lowest vertex above the L-body's lowest point, in the world frame:
    positive means the L-body touches first (``TwinBodyDynamics.clearance`` with ``eps = 0``)."""
    R_L = np.asarray(R_L, dtype=float)
    R_LR = posture.hinge_matrix(theta_R)
    c = np.array([0.0, params.com_offset, 0.0])
    vertices = c + R_LR @ c + plate_vertices(params) @ R_LR.T  # R's vertices from L's CoM, L frame
    up = R_L[2, :]  # world height of an L-frame vector
    return float(np.min(vertices @ up) + np.abs(up) @ half_sizes(params))


def hinge_postures_for(face: str, params: TwinBodyParams, kind: str = "face_hinge") -> list[str]:
    """The named hinge postures a goal of ``kind`` may fix with ``face`` of the L-body down: for
    ``"face_hinge"``, those with which the face touches first (clearance at least
    :data:`MIN_GOAL_CLEARANCE`); for ``"orientation_hinge"``, those that put no R-body vertex below
    the L-body."""
    if kind not in ("face_hinge", "orientation_hinge"):
        raise ValueError(f"hinge postures are for the kinds 'face_hinge' and 'orientation_hinge', got {kind!r}")
    if face not in FACE_NORMALS:
        face_target(face)  # raises, naming the known faces
    return list(_fitting_postures(params, kind)[face])


@functools.lru_cache(maxsize=16)
def _fitting_postures(params: TwinBodyParams, kind: str) -> dict[str, tuple[str, ...]]:
    """:func:`hinge_postures_for` of every face (the geometry once per parameters, not per reset)."""
    least = MIN_GOAL_CLEARANCE if kind == "face_hinge" else -1e-9
    return {
        face: tuple(n for n, th in HINGE_POSTURES.items() if face_clearance(params, face_target(face).R, th) >= least)
        for face in FACE_NORMALS
    }


# ---------------------------------------------------------------------- goals from reset options
def _hinges(value: Any, params: TwinBodyParams) -> tuple[float, float]:
    if isinstance(value, str):
        if value not in HINGE_POSTURES:
            raise ValueError(f"unknown hinge posture {value!r}; known: {sorted(HINGE_POSTURES)} or 2 angles (rad)")
        return HINGE_POSTURES[value]
    try:
        theta = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"theta_R must be 2 hinge angles (rad) or a hinge posture name, got {value!r}") from None
    if theta.shape != (2,) or not np.all(np.isfinite(theta)):
        raise ValueError(f"theta_R must be 2 finite hinge angles (rad), got {value!r}")
    for name, angle, (lo, hi) in zip(("θR1", "θR2"), theta, (params.theta_R1_range, params.theta_R2_range)):
        if not lo <= angle <= hi:
            raise ValueError(f"goal {name} = {float(angle)!r} rad is outside its range [{lo:.4g}, {hi:.4g}] rad")
    return float(theta[0]), float(theta[1])


def _orientation(value: Any) -> Array:
    """A rotation matrix from 3 angles ``θL1..3`` (rad) or a 3x3 matrix, checked."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"orientation must be 3 angles θL1..3 (rad) or a 3x3 rotation matrix, got {value!r}") from None
    if a.shape == (3,) and np.all(np.isfinite(a)):
        return posture.euler123_to_matrix(a)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"orientation must be 3 angles θL1..3 (rad) or a 3x3 rotation matrix, got {value!r}")
    off = float(np.max(np.abs(a @ a.T - np.eye(3))))
    if off > ROTATION_TOLERANCE or np.linalg.det(a) < 0:
        raise ValueError(
            f"orientation matrix is not a rotation (|RRᵀ - I| = {off:.3g}, det = {np.linalg.det(a):.3g}): {value!r}"
        )
    return a


def parse_goal(spec: Any, params: TwinBodyParams) -> Target:
    """A goal from what ``reset(options={"goal": spec})`` accepts, checked (``ValueError`` naming a
    bad value):

    - a face name (``"back"``, ``"front"``, ``"hinge_end"``, ``"free_end"``, ``"side_left"``,
      ``"side_right"``): that face down, hinges free;
    - ``"case1"`` / ``"case2"``: Table I's L-body orientation (the paper's Ψ), hinges free;
      ``"case1_posture"`` / ``"case2_posture"``: Table I's whole desired posture, hinges included;
    - a mapping with ``"face"`` or ``"orientation"`` (3 angles θL1..3 in rad, or a rotation matrix)
      and optionally ``"theta_R"`` (2 angles in rad, or a name of :data:`HINGE_POSTURES`);
    - a :class:`~twinbody_gym.targets.Target` (its hinge angles checked against the ranges).
    """
    if isinstance(spec, Target):
        if spec.theta_R is not None:
            _hinges(spec.theta_R, params)
        return spec
    if isinstance(spec, str):
        if spec in FACE_NORMALS:
            return face_target(spec)
        if spec in ("case1", "case2"):
            return case_target(int(spec[4]))
        if spec in ("case1_posture", "case2_posture"):
            return parse_goal(case_target(int(spec[4]), hinges=True), params)  # its hinge angles checked
        raise ValueError(
            f"unknown goal {spec!r}; use a face {sorted(FACE_NORMALS)}, 'case1', 'case2', 'case1_posture', "
            "'case2_posture' or a mapping with 'face' or 'orientation' (and 'theta_R')"
        )
    if not isinstance(spec, Mapping):
        raise ValueError(f"a goal must be a name, a mapping or a Target, got {spec!r}")
    unknown = set(spec) - {"face", "orientation", "theta_R", "name"}
    if unknown or ("face" in spec) == ("orientation" in spec):
        raise ValueError(
            f"a goal mapping has 'face' or 'orientation' (not both), optionally 'theta_R' and 'name'; got keys {sorted(spec)}"
        )
    theta_R = _hinges(spec["theta_R"], params) if "theta_R" in spec else None
    if "face" in spec:
        if spec["face"] not in FACE_NORMALS:
            raise ValueError(f"goal names no face: {spec['face']!r}; known faces: {sorted(FACE_NORMALS)}")
        return face_target(spec["face"], theta_R)
    return Target(name=str(spec.get("name", "orientation")), R=_orientation(spec["orientation"]), theta_R=theta_R)


# ---------------------------------------------------------------------- the distribution
@dataclass(frozen=True)
class GoalDistribution:
    """How ``TwinBody-Goal-v0`` draws a goal per episode.

    A kind is drawn by ``kind_weights`` (over :data:`GOAL_KINDS`), then:

    - the face: uniform over the six faces (for the kinds with hinges, over the faces that some
      hinge posture fits, see :func:`hinge_postures_for`);
    - the hinge angles (kinds ``*_hinge``): uniform over the named postures that fit the face
      (for ``"orientation_hinge"``, the face that the orientation puts down);
    - the orientation (kinds ``orientation*``): that face down, turned about the vertical by a
      uniform yaw (Table I's two orientations are of this form, to about 1°).

    The default weights draw orientation goals with hinge angles least: the expert lands 20% of them
    (``bench/goal_kinds.py``), against 36-96% of the other kinds.

    Attributes:
        kind_weights: relative frequencies of the kinds, in the order of :data:`GOAL_KINDS`.
    """

    kind_weights: tuple[float, float, float, float] = (0.3, 0.3, 0.3, 0.1)

    def __post_init__(self) -> None:
        w = np.asarray(self.kind_weights, dtype=float)
        if w.shape != (len(GOAL_KINDS),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(
                f"kind_weights must be {len(GOAL_KINDS)} weights >= 0, not all 0, got {self.kind_weights!r}"
            )

    def sample(self, rng: np.random.Generator, params: TwinBodyParams) -> Target:
        """One goal."""
        w = np.asarray(self.kind_weights, dtype=float)
        kind = GOAL_KINDS[int(rng.choice(len(GOAL_KINDS), p=w / w.sum()))]
        hinge = kind.endswith("_hinge")
        faces = [f for f in FACE_NORMALS if not hinge or hinge_postures_for(f, params, kind)]
        face = faces[int(rng.integers(len(faces)))]
        theta_R = None
        if hinge:
            names = hinge_postures_for(face, params, kind)
            theta_R = HINGE_POSTURES[names[int(rng.integers(len(names)))]]
        if kind.startswith("face"):
            return face_target(face, theta_R)
        yaw = float(rng.uniform(0.0, 2.0 * np.pi))
        return Target(name=f"{face}_yaw", R=posture.rot_z(yaw) @ face_target(face).R, theta_R=theta_R)
