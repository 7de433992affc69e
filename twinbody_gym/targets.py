"""Landing targets and the orientation error to them.

A target is either

* a **face target** (yaw-free): a face of the L-body must face the ground; rotation about the
  vertical does not matter. ``"back"`` is the battery face ``-Z_L``, the side away from the
  R-body (the R-body folds towards ``+Z_L``), the target of ``TwinBody-v0``; or
* an **orientation target**: a full L-body orientation ``R_L`` (Table I gives it as ``θL1..3``).

Either kind may also fix the **hinge angles** at landing, ``θR1, θR2`` (Table I's desired postures
print them; the paper's Ψ, Eq. 29, leaves them free, and so do the targets of ``TwinBody-v0``).

Orientation errors are geodesic angles (radians); for a face target, the angle between the face's
outward normal and the downward vertical, which is the geodesic angle to the nearest orientation
that has the face down. A hinge error is the larger of the two hinge angles' differences (radians).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from twinbody_gym import posture
from twinbody_gym.posture import Array

#: Outward normals of the faces of a body, in its own frame, by name.
FACE_NORMALS: dict[str, tuple[float, float, float]] = {
    "back": (0.0, 0.0, -1.0),  # battery face, away from the R-body
    "front": (0.0, 0.0, 1.0),  # display side, towards the R-body when closed
    "hinge_end": (0.0, 1.0, 0.0),  # the short edge carrying the joint
    "free_end": (0.0, -1.0, 0.0),  # the short edge away from the joint
    "side_right": (1.0, 0.0, 0.0),
    "side_left": (-1.0, 0.0, 0.0),
}

_DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True, eq=False)
class Target:
    """Where the L-body should be at landing.

    Attributes:
        name: a label (``"back"``, ``"case1"``, ``"orientation"``...).
        R: an L-body orientation that meets the target (world-from-body matrix). For a face target
            it is the one with zero yaw; every rotation of it about the vertical meets it too.
        face: for a face target, the name of the L-body face that must touch the ground first;
            ``None`` for an orientation target.
        theta_R: the hinge angles ``(θR1, θR2)`` at landing (rad), where the target fixes them;
            ``None``: free.
    """

    name: str
    R: Array
    face: str | None = None
    theta_R: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.theta_R is not None:
            theta_R = tuple(float(v) for v in np.asarray(self.theta_R, dtype=float).ravel())
            if len(theta_R) != 2 or not all(np.isfinite(theta_R)):
                raise ValueError(f"theta_R must be 2 finite hinge angles (rad), got {self.theta_R!r}")
            object.__setattr__(self, "theta_R", theta_R)

    def __eq__(self, other: object) -> bool:
        """Same name, face, hinge angles and orientation matrix (exactly)."""
        if not isinstance(other, Target):
            return NotImplemented
        return (
            self.name == other.name
            and self.face == other.face
            and self.theta_R == other.theta_R
            and np.array_equal(self.R, other.R)
        )

    def __hash__(self) -> int:
        # + 0.0: -0.0 == 0.0
        return hash((self.name, self.face, self.theta_R, (np.asarray(self.R, dtype=float) + 0.0).tobytes()))

    @property
    def yaw_free(self) -> bool:
        """True if rotation about the vertical is free (face targets)."""
        return self.face is not None

    @property
    def face_normal(self) -> Array:
        """Outward normal, in the L frame, of the face that must point down (face targets)."""
        if self.face is None:
            raise ValueError(f"target {self.name!r} is an orientation target and has no face")
        return np.asarray(FACE_NORMALS[self.face])

    @property
    def fixes_hinges(self) -> bool:
        """True if the target fixes the hinge angles at landing."""
        return self.theta_R is not None

    def hinge_error(self, theta_R: ArrayLike) -> float:
        """The larger of ``|θR1 - θR1*|`` and ``|θR2 - θR2*|`` (rad); 0 if the hinges are free."""
        if self.theta_R is None:
            return 0.0
        return float(np.max(np.abs(np.asarray(theta_R, dtype=float) - self.theta_R)))

    def orientation_error(self, R_L: ArrayLike) -> float:
        """Angle (rad) from the L-body orientation ``R_L`` to this target."""
        R_L = np.asarray(R_L, dtype=float)
        if self.face is not None:
            return posture.direction_angle(R_L @ self.face_normal, _DOWN)
        return posture.geodesic_angle(R_L, self.R)


def face_target(face: str, theta_R: ArrayLike | None = None) -> Target:
    """The yaw-free target that has ``face`` of the L-body down (with the hinge angles ``theta_R``,
    rad, where given)."""
    if face not in FACE_NORMALS:
        raise ValueError(f"unknown face {face!r}; known faces: {sorted(FACE_NORMALS)}")
    n = np.asarray(FACE_NORMALS[face])
    # The zero-yaw orientation that maps n to the downward vertical.
    axis = np.cross(n, _DOWN)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        R = np.eye(3) if np.dot(n, _DOWN) > 0 else posture.rot_x(np.pi)
    else:
        R = posture.rotation_from_vector(axis / s * posture.direction_angle(n, _DOWN))
    return Target(name=face, R=R, face=face, theta_R=theta_R)  # type: ignore[arg-type]  (normalised by Target)


def orientation_target(theta_L: ArrayLike, name: str = "orientation", theta_R: ArrayLike | None = None) -> Target:
    """A full-orientation target from the paper's angles ``θL1..3`` (rad), with the hinge angles
    ``theta_R`` (rad) where given."""
    theta_L = np.asarray(theta_L, dtype=float)
    if theta_L.shape != (3,) or not np.all(np.isfinite(theta_L)):
        raise ValueError(f"an orientation target needs 3 finite angles θL1..3 (rad), got {theta_L!r}")
    return Target(name=name, R=posture.euler123_to_matrix(theta_L), theta_R=theta_R)  # type: ignore[arg-type]
