"""The landing success criterion, defined once.

The environment, the evaluation scripts, the expert and the tests all call :func:`landing_success`.
A landing is a success when

1. the L-body orientation is within :data:`MAX_ORIENTATION_ERROR_DEG` of the target (geodesic
   angle; a face target ignores rotation about the vertical);
2. for drops released at rest, every body's angular speed and every hinge rate is at most
   :data:`MAX_RATE` (the paper drives all velocities to zero to cut the impact energy; a drop with
   non-zero angular momentum cannot stop rotating, so the rate bound does not apply to it);
3. for a face target, the first contact with the ground is on the intended face of the L-body;
4. for a target that fixes the hinge angles (the goals of ``TwinBody-Goal-v0`` that do), each
   hinge angle is within :data:`MAX_HINGE_ERROR_DEG` of its target.

Goal kinds (:mod:`twinbody_gym.goals`) differ only in which rules apply: a face goal has rules
1-3, a face goal with hinge angles 1-4, an orientation goal (the paper's Ψ) 1-2, an orientation goal
with hinge angles 1, 2 and 4.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from twinbody_gym.targets import Target

#: Largest orientation error at landing that counts as a success (degrees).
MAX_ORIENTATION_ERROR_DEG = 10.0
#: Largest body angular speed or hinge rate at landing that counts as a success (rad/s).
MAX_RATE = 1.0
#: Largest hinge angle error at landing that counts as a success, for a target that fixes them (degrees).
MAX_HINGE_ERROR_DEG = 10.0


def landing_success(
    orientation_error_deg: float,
    max_rate: float,
    first_contact_on_face: bool | None,
    released_at_rest: bool = True,
    hinge_error_deg: float = 0.0,
) -> bool:
    """Whether a landing meets the criterion.

    Args:
        orientation_error_deg: L-body orientation error to the target at landing (degrees).
        max_rate: largest of ``|ω_L|``, ``|ω_R|``, ``|θ̇R1|``, ``|θ̇R2|`` at landing (rad/s).
        first_contact_on_face: for a face target, whether the first contact was on that face of the
            L-body; ``None`` for an orientation target.
        released_at_rest: whether the drop started with zero velocities.
        hinge_error_deg: the larger hinge angle error to the target (degrees); 0 where the target
            leaves the hinges free.
    """
    if orientation_error_deg > MAX_ORIENTATION_ERROR_DEG or hinge_error_deg > MAX_HINGE_ERROR_DEG:
        return False
    if released_at_rest and max_rate > MAX_RATE:
        return False
    return first_contact_on_face is not False


def first_contact_on_face(target: Target, contact_body: str, contact_faces: tuple[str, ...]) -> bool | None:
    """Rule 3: whether the first contact was on the target face of the L-body (``None`` for an
    orientation target, which names no face)."""
    if not target.yaw_free:
        return None
    return contact_body == "L" and target.face in contact_faces
