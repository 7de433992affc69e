"""Physical parameters of the twin-body system: the one source of truth.

Every quantity is SI (kg, m, s, N·m, rad). Both the MuJoCo model (:mod:`twinbody_gym.model`)
and the analytic model (:mod:`twinbody_gym.dynamics`) are built from a :class:`TwinBodyParams`,
so the two cannot drift apart.

Reading of the paper (Sec. IV, Tables I-II; see ``docs/paper-reading.md`` section 2):

* ``inertia``: ``Ixx = Iyy = Izz = 8.225 kg·mm²`` per body about its own centre of mass, i.e.
  ``8.225e-6 kg·m²``. This is the paper's value, used as is (not the plate's own inertia, which
  would be anisotropic); pass ``inertia=plate_inertia(...)`` for the plate's.
* ``mass`` and ``length``: the paper prints ``I_m = m l²/8 = 1.21×10⁵ kg·m²`` (Eq. 16); it must be
  ``1.21e-5``, so ``m l² = 9.68e-5 kg·m²``. We take ``m = 40 g`` and ``l = 49.2 mm``; a plate with
  these has ``Ixx = m l²/12 ≈ 8.1 kg·mm²``, consistent with the paper's inertia.
* The joint sits on the short edge of each body, on the mid-plane, with each centre of mass at
  ``l/2`` from it (Eq. 4-5, whose ``b/2`` factor we read as the distance ``l/2``).
* ``tau_max``: the paper's "2.5 kg-cm" is ambiguous (kgf·cm = 0.245 N·m, gf·cm = 2.45e-4 N·m).
  The default ``5e-3 N·m`` (51 gf·cm, a small geared micro-motor) is chosen from measured optimal
  solutions (docs/environment.md, "Choice of tau_max"): both Table I cases are feasible with a wide margin,
  while on random drops of ``TwinBody-v0`` the bound is active in part of the expert's solutions
  and a part of the drops stays out of the expert's reach.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

#: Standard gravity (m/s²).
STANDARD_GRAVITY = 9.81


def plate_inertia(mass: float, width: float, length: float, thickness: float) -> tuple[float, float, float]:
    """Principal inertia (kg·m²) of a homogeneous plate about its centre: X width, Y length, Z thickness."""
    return (
        mass * (length**2 + thickness**2) / 12.0,
        mass * (width**2 + thickness**2) / 12.0,
        mass * (width**2 + length**2) / 12.0,
    )


@dataclass(frozen=True)
class TwinBodyParams:
    """Parameters of the two identical plates, the joint and the world.

    Attributes:
        mass: mass ``m`` of each body (kg).
        length: body length ``l`` along Y (m); the centre of mass is ``l/2`` from the joint.
        width: body width along X (m), used for contact geometry only.
        thickness: body thickness along Z (m), used for contact geometry only.
        inertia: principal moments ``(Ixx, Iyy, Izz)`` of each body about its centre of mass (kg·m²).
        tau_max: torque bound of both joint motors, Eq. (30) (N·m).
        theta_R1_range: range of θR1 (rad); 0 is open flat, π closed.
        theta_R2_range: range of θR2 (rad).
        gravity: magnitude ``g`` of gravity (m/s²).
        joint_damping: viscous damping of both hinges (N·m·s/rad); the paper's ``D`` (Eq. 12). 0 by default.
        timestep: MuJoCo integration step (s).
    """

    mass: float = 0.040
    length: float = 0.0492
    width: float = 0.045
    thickness: float = 0.008
    inertia: tuple[float, float, float] = (8.225e-6, 8.225e-6, 8.225e-6)
    tau_max: float = 5.0e-3
    theta_R1_range: tuple[float, float] = (math.radians(-10.0), math.radians(190.0))
    theta_R2_range: tuple[float, float] = (math.radians(-90.0), math.radians(90.0))
    gravity: float = STANDARD_GRAVITY
    joint_damping: float = 0.0
    timestep: float = 0.001

    def __post_init__(self) -> None:
        object.__setattr__(self, "inertia", tuple(float(v) for v in self.inertia))
        object.__setattr__(self, "theta_R1_range", tuple(float(v) for v in self.theta_R1_range))
        object.__setattr__(self, "theta_R2_range", tuple(float(v) for v in self.theta_R2_range))
        positive = ("mass", "length", "width", "thickness", "tau_max", "gravity", "timestep")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.joint_damping) and self.joint_damping >= 0):
            raise ValueError(f"joint_damping must be a finite number >= 0, got {self.joint_damping!r}")
        if len(self.inertia) != 3 or not all(math.isfinite(v) and v > 0 for v in self.inertia):
            raise ValueError(f"inertia must be three finite numbers > 0, got {self.inertia!r}")
        a, b, c = sorted(self.inertia)
        if a + b < c * (1 - 1e-9):
            raise ValueError(f"inertia {self.inertia!r} violates the triangle inequality of a rigid body")
        for name in ("theta_R1_range", "theta_R2_range"):
            lo, hi = getattr(self, name)
            if not (len(getattr(self, name)) == 2 and math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{name} must be (low, high) with low < high, got {getattr(self, name)!r}")

    @property
    def total_mass(self) -> float:
        """Mass of the whole device, ``2 m`` (kg)."""
        return 2.0 * self.mass

    @property
    def I_m(self) -> float:
        """Reference inertia ``I_m = m l² / 8`` of Eq. (16) (kg·m²)."""
        return self.mass * self.length**2 / 8.0

    @property
    def com_offset(self) -> float:
        """Distance from the joint to each body's centre of mass (m)."""
        return self.length / 2.0

    @property
    def reach(self) -> float:
        """No point of the device is farther than this from the combined CoM (m): ``l/2`` plus a
        plate's half diagonal. While the CoM is higher, no contact with the ground is possible."""
        return self.com_offset + 0.5 * math.sqrt(self.width**2 + self.length**2 + self.thickness**2)

    def replace(self, **changes: object) -> TwinBodyParams:
        """A copy with some fields changed (validated like the constructor)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}")
        values = asdict(self)
        values.update(changes)
        return TwinBodyParams(**values)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, object]:
        """Plain dict of the public fields (for saving configurations)."""
        return asdict(self)

    def differences(self, recorded: dict[str, object]) -> list[str]:
        """The fields whose value differs from ``recorded`` (as a JSON file holds them, see
        :func:`same_values`), and those only one side has, sorted."""
        mine = self.to_dict()
        keys = set(mine) | set(recorded)
        return sorted(k for k in keys if k not in mine or k not in recorded or not same_values(mine[k], recorded[k]))


def same_values(a: object, b: object) -> bool:
    """Equal as recorded settings: numbers to round-off, tuples and lists alike, dicts key by key."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_values(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same_values(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-15)
    return a == b


# The plates' geometry, read by the MuJoCo model, the analytic model and the env.
#: Corner signs of a plate's 8 vertices.
VERTEX_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


def half_sizes(params: TwinBodyParams) -> np.ndarray:
    """Half width, half length, half thickness of a plate (m)."""
    return np.array([params.width, params.length, params.thickness]) / 2


def plate_vertices(params: TwinBodyParams) -> np.ndarray:
    """The 8 vertices of a plate about its centre, in its own frame (m), shape (8, 3)."""
    return VERTEX_SIGNS * half_sizes(params)
