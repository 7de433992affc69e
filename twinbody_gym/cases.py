"""Drops: the paper's Table I cases and the random-drop distribution of ``TwinBody-v0``.

A :class:`Drop` is everything that defines one episode: release height, initial posture and rates
in the paper's coordinates ``q = [θL1, θL2, θL3, θR1, θR2]`` (Eq. 11), and the landing target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from twinbody_gym import posture
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array
from twinbody_gym.targets import FACE_NORMALS, Target, face_target, orientation_target

#: Rates (rad/s) up to which a release counts as at rest, i.e. with zero angular momentum: the env's
#: success criterion, the expert and the analytic model all decide "at rest" by this one number.
#: Far below any rate a controller could act on, far above round-off.
REST_TOLERANCE = 1e-6

#: Release heights of random drops (m): damage above 0.5 m, phones are held at 1.3-1.8 m (Sec. IV).
RANDOM_HEIGHT_RANGE = (0.5, 1.8)


@dataclass(frozen=True, eq=False)
class Drop:
    """One drop.

    Attributes:
        height: height of the combined centre of mass at release, ``h0`` (m).
        posture: ``q = [θL1, θL2, θL3, θR1, θR2]`` at release (rad).
        velocity: ``q̇`` at release (rad/s); zeros for the paper's cases (release at rest).
        target: the landing target.
    """

    height: float
    posture: Array
    velocity: Array = field(default_factory=lambda: np.zeros(5))
    target: Target = field(default_factory=lambda: face_target("back"))

    def __eq__(self, other: object) -> bool:
        """Same height, target and exactly the same posture and rates."""
        if not isinstance(other, Drop):
            return NotImplemented
        return (
            self.height == other.height
            and self.target == other.target
            and np.array_equal(self.posture, other.posture)
            and np.array_equal(self.velocity, other.velocity)
        )

    def __hash__(self) -> int:
        arrays = (
            (np.asarray(a, dtype=float) + 0.0).tobytes() for a in (self.posture, self.velocity)
        )  # + 0.0: -0.0 == 0.0
        return hash((self.height, self.target, *arrays))

    @property
    def at_rest(self) -> bool:
        """True if released at rest: every rate at most :data:`REST_TOLERANCE` (zero angular momentum)."""
        return bool(np.all(np.abs(self.velocity) <= REST_TOLERANCE))


def _deg(values: list[float]) -> Array:
    return np.radians(np.asarray(values, dtype=float))


#: Table I: release height (m), initial q and desired q (degrees in the paper, radians here).
TABLE_I: dict[int, dict[str, object]] = {
    1: {"height": 1.5, "initial": _deg([19.4, 30.6, 21.7, 40.7, -82.6]), "desired": _deg([1, 1, 1, 90.1, 0])},
    2: {"height": 1.3, "initial": _deg([136.8, -0.6, -7.4, 85.0, -25.5]), "desired": _deg([89.1, 1, 1, 180.4, 0])},
}


def case_target(case: int, hinges: bool = False) -> Target:
    """Desired L-body orientation of a Table I case (Ψ constrains θL1..3, Eq. 29); with ``hinges``,
    Table I's whole desired posture, its hinge angles too (``"case<N>_posture"``)."""
    if case not in TABLE_I:
        raise ValueError(f"unknown case {case!r}; the paper's Table I has cases {sorted(TABLE_I)}")
    desired = np.asarray(TABLE_I[case]["desired"])
    if hinges:
        return orientation_target(desired[:3], name=f"case{case}_posture", theta_R=desired[3:5])
    return orientation_target(desired[:3], name=f"case{case}")


def case_drop(case: int) -> Drop:
    """The drop of a Table I case, exactly as printed (released at rest)."""
    target = case_target(case)
    row = TABLE_I[case]
    return Drop(height=float(row["height"]), posture=np.array(row["initial"]), target=target)  # type: ignore[arg-type]


def resolve_target(target: str | ArrayLike | Target) -> Target:
    """A :class:`Target` from a face name, ``"case1"``/``"case2"``, or three angles ``θL1..3`` (rad)."""
    if isinstance(target, Target):
        return target
    if isinstance(target, str):
        if target in FACE_NORMALS:
            return face_target(target)
        if target in ("case1", "case2"):
            return case_target(int(target[-1]))
        raise ValueError(
            f"unknown target {target!r}; use a face {sorted(FACE_NORMALS)}, 'case1', 'case2' or 3 angles (rad)"
        )
    return orientation_target(np.asarray(target, dtype=float))


def random_drop(
    rng: np.random.Generator,
    params: TwinBodyParams,
    target: Target | None = None,
    height_range: tuple[float, float] = RANDOM_HEIGHT_RANGE,
) -> Drop:
    """A drop of the ``TwinBody-v0`` distribution.

    Height uniform in ``height_range``, L-body orientation uniform over SO(3) (a normalised
    Gaussian quaternion), hinge angles uniform in their ranges, released at rest.
    """
    height = rng.uniform(*height_range)
    quat = rng.normal(size=4)
    theta_L = posture.matrix_to_euler123(posture.quat_to_matrix(quat))
    theta_R = [rng.uniform(*params.theta_R1_range), rng.uniform(*params.theta_R2_range)]
    return Drop(height=float(height), posture=np.r_[theta_L, theta_R], target=target or face_target("back"))


def tilted_drop(
    rng: np.random.Generator,
    params: TwinBodyParams,
    tilt: float,
    height: float,
    target: Target | None = None,
) -> Drop:
    """A drop released at rest at ``height`` (m) with the L-body ``tilt`` (rad) away from ``target``.

    The drops of a reachability map: the initial orientation error is exactly ``tilt``, everything
    else is drawn as in :func:`random_drop`. For a face target the L-body is the target orientation
    tipped about a horizontal axis of random direction, then turned by a random yaw; for an
    orientation target it is the target turned about a random axis.
    """
    if not (np.isfinite(tilt) and 0 <= tilt <= np.pi):
        raise ValueError(f"tilt must be in [0, π] rad, got {tilt!r}")
    if not (np.isfinite(height) and height > 0):
        raise ValueError(f"height must be a finite number > 0 (m), got {height!r}")
    target = target or face_target("back")
    if target.yaw_free:
        azimuth, yaw = rng.uniform(0, 2 * np.pi, size=2)
        axis = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        R_L = posture.rot_z(yaw) @ posture.rotation_from_vector(tilt * axis) @ target.R
    else:
        axis = rng.normal(size=3)
        R_L = posture.rotation_from_vector(tilt * axis / np.linalg.norm(axis)) @ target.R
    theta_R = [rng.uniform(*params.theta_R1_range), rng.uniform(*params.theta_R2_range)]
    return Drop(height=float(height), posture=np.r_[posture.matrix_to_euler123(R_L), theta_R], target=target)


def _vector_option(options: dict[str, Any], key: str, default: Array) -> Array:
    if key not in options:
        return np.array(default, dtype=float)
    try:
        value = np.asarray(options[key], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{key} must be 5 numbers, got {options[key]!r}") from None
    if value.shape != (5,) or not np.all(np.isfinite(value)):
        raise ValueError(f"{key} must be 5 finite numbers [θL1, θL2, θL3, θR1, θR2], got {options[key]!r}")
    return value


def drop_with_options(base: Drop, options: dict[str, Any], target: Target, params: TwinBodyParams) -> Drop:
    """``base`` with what an env's ``reset(options=...)`` sets (``posture``, ``velocity``: 5 paper
    angles or rates; ``height``, m), checked: a clear ``ValueError`` names a bad value."""
    q = _vector_option(options, "posture", base.posture)
    qd = _vector_option(options, "velocity", base.velocity)
    for i, (name, (lo, hi)) in enumerate((("θR1", params.theta_R1_range), ("θR2", params.theta_R2_range))):
        if not lo <= q[3 + i] <= hi:
            raise ValueError(f"posture {name} = {float(q[3 + i])!r} rad is outside its range [{lo:.4g}, {hi:.4g}] rad")
    h = options.get("height", base.height)
    if not (isinstance(h, (int, float, np.floating)) and math.isfinite(h) and h > 0):
        raise ValueError(f"height must be a finite number > 0 (m), got {h!r}")
    return Drop(height=float(h), posture=q, velocity=qd, target=target)
