"""Drops as they happen: a slipping release, a noisy and biased IMU, quantised encoders, motors that
lag, a model that is off.

The paper's drops start at rest and its controller knows the exact model. :class:`Perturbations`
says how far a drop departs from that; ``TwinBody-v0`` takes each field as a ``gym.make`` argument
(all zero by default: the paper's drop) and ``TwinBody-Robust-v0`` turns them all on at
:data:`ROBUST`. What each does, and where:

| field                    | unit  | what it does                                                                        | where        |
|--------------------------|-------|-------------------------------------------------------------------------------------|--------------|
| ``release_spin``         | rad/s | the L-body's body rate at release: a uniform direction, a magnitude uniform in [0, value] (hinges at rest) | the drop |
| ``imu_orientation_noise``| rad   | per step, the observed ``R_L`` is turned by a rotation vector with this std per axis | observation |
| ``imu_orientation_bias`` | rad   | per episode, a fixed rotation of the observed ``R_L`` (this std per axis)            | observation |
| ``imu_rate_noise``       | rad/s | per step, Gaussian noise of this std on each axis of the observed ``ω_L`` and ``ω_R`` | observation |
| ``imu_rate_bias``        | rad/s | per episode, a fixed offset of the observed ``ω_L`` and ``ω_R`` (this std per axis)  | observation |
| ``encoder_resolution``   | rad   | the observed hinge angles are rounded to multiples of it (0: exact)                 | observation |
| ``motor_time_constant``  | s     | the applied torque follows the commanded one as a first-order lag (0: at once)       | MuJoCo       |
| ``mass_spread``          | -     | per episode, each body's mass times a factor uniform in [1 - value, 1 + value]      | MuJoCo       |
| ``inertia_spread``       | -     | per episode, each body's inertia (all three principal moments) times such a factor   | MuJoCo       |
| ``com_offset``           | m     | per episode, each body's centre of mass shifted by up to this on each axis (uniform) | MuJoCo       |

Everything is drawn from the env's own seeded generator, after the drop itself, so a seed gives the
same drop at every level of every perturbation (and, with all of them zero, no extra draw at all:
``TwinBody-v0``'s episodes are unchanged). The model errors live in the MuJoCo model only: the
parameters the expert and the policies are given (``env.unwrapped.params``) stay nominal, and each
reset restores the nominal model before drawing the next episode's. One factor per body scales all
three principal moments of inertia, so they stay those of a physical body (a thin plate's
``I_zz ≈ I_xx + I_yy`` would not survive independent factors). The IMU sits on the L-body; ``ω_R``,
which a second IMU or the encoders' rates would give, gets the same noise model. Hinge rates, the
height, the vertical speed and the time since release stay exact: the hinge rates come from the
motors' drivers, the rest from the drop's timer and the fall's physics. The success criterion is
that of :mod:`twinbody_gym.success`: a drop released with spin has angular momentum and cannot stop
rotating, so the rate bound (rule 2) does not apply to it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

import numpy as np

from twinbody_gym import posture
from twinbody_gym.observation import Obs
from twinbody_gym.posture import Array

#: The factors drawn in [1 - value, 1 + value]: each must stay below 1.
_SPREADS = ("mass_spread", "inertia_spread")


@dataclass(frozen=True)
class Perturbations:
    """How far a drop departs from the paper's (see the module docstring's table; all zero: none)."""

    release_spin: float = 0.0
    imu_orientation_noise: float = 0.0
    imu_orientation_bias: float = 0.0
    imu_rate_noise: float = 0.0
    imu_rate_bias: float = 0.0
    encoder_resolution: float = 0.0
    motor_time_constant: float = 0.0
    mass_spread: float = 0.0
    inertia_spread: float = 0.0
    com_offset: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{f.name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for name in _SPREADS:
            if getattr(self, name) >= 1.0:
                raise ValueError(
                    f"{name} must be < 1: a factor of 1 - {getattr(self, name)!r} would make a mass or an inertia "
                    "non-positive"
                )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The fields, which are also ``gym.make`` arguments of ``TwinBody-v0``."""
        return tuple(f.name for f in fields(cls))

    @property
    def observation_noise(self) -> bool:
        return any(getattr(self, n) > 0 for n in GROUPS["sensors"])

    @property
    def model_error(self) -> bool:
        return any(getattr(self, n) > 0 for n in GROUPS["model"])

    @property
    def rate_error_bound(self) -> float:
        """A bound on each axis' error of the observed body rates (rad/s): five standard deviations
        of the noise and the bias together. What a controller with this IMU's data sheet reads as
        "at rest" (it knows the sensor's specification, not the episode's draws)."""
        return 5.0 * math.hypot(self.imu_rate_noise, self.imu_rate_bias)

    def only(self, group: str) -> Perturbations:
        """These perturbations of one of :data:`GROUPS` alone, the others off."""
        if group not in GROUPS:
            raise ValueError(f"group must be one of {', '.join(GROUPS)}, got {group!r}")
        return Perturbations(**{n: getattr(self, n) for n in GROUPS[group]})

    def without(self, group: str) -> Perturbations:
        """These perturbations with one of :data:`GROUPS` off, the others kept (what that group
        costs among the rest)."""
        if group not in GROUPS:
            raise ValueError(f"group must be one of {', '.join(GROUPS)}, got {group!r}")
        return dataclasses.replace(self, **{n: 0.0 for n in GROUPS[group]})

    def scaled(self, factor: float) -> Perturbations:
        """Every perturbation times ``factor`` (the spreads capped below 1)."""
        values = {n: getattr(self, n) * factor for n in self.names()}
        for n in _SPREADS:
            values[n] = min(values[n], 0.99)
        return dataclasses.replace(self, **values)


#: The four ways a drop departs from the paper's, by field: how the robustness table turns them up.
GROUPS: dict[str, tuple[str, ...]] = {
    "release": ("release_spin",),
    "sensors": ("imu_orientation_noise", "imu_orientation_bias", "imu_rate_noise", "imu_rate_bias", "encoder_resolution"),
    "motors": ("motor_time_constant",),
    "model": ("mass_spread", "inertia_spread", "com_offset"),
}


#: ``TwinBody-Robust-v0``'s levels: a hand that lets go with some spin, a consumer MEMS IMU
#: integrated over half a second, 12-bit encoders, a small geared motor, a model known to a few percent.
ROBUST = Perturbations(
    release_spin=1.0,
    imu_orientation_noise=math.radians(0.5),
    imu_orientation_bias=math.radians(1.0),
    imu_rate_noise=0.02,
    imu_rate_bias=0.01,
    encoder_resolution=2 * math.pi / 4096,
    motor_time_constant=0.01,
    mass_spread=0.05,
    inertia_spread=0.05,
    com_offset=1e-3,
)


@dataclass(frozen=True)
class EpisodeDraw:
    """One episode's draws of the per-episode perturbations (zeros and ones where they are off).

    Attributes:
        spin: the L-body's body rate at release (rad/s, L frame).
        orientation_bias: rotation vector (rad, L frame) of the observed ``R_L``'s fixed error.
        rate_bias: offset (rad/s) of the observed body rates, the same for ``ω_L`` and ``ω_R``'s axes.
        mass_scale, inertia_scale: factors of the L- and R-body's mass and inertia, shape (2,).
        com_shift: the L- and R-body's centre-of-mass shifts in their frames (m), shape (2, 3).
    """

    spin: Array
    orientation_bias: Array
    rate_bias: Array
    mass_scale: Array
    inertia_scale: Array
    com_shift: Array

    @classmethod
    def none(cls) -> EpisodeDraw:
        """The draws of no perturbation."""
        return cls(np.zeros(3), np.zeros(3), np.zeros(3), np.ones(2), np.ones(2), np.zeros((2, 3)))

    @classmethod
    def draw(cls, p: Perturbations, rng: np.random.Generator) -> EpisodeDraw:
        """The draws of ``p``, from ``rng``; a perturbation that is off draws nothing."""
        spin = np.zeros(3)
        if p.release_spin > 0:
            axis = rng.normal(size=3)
            spin = axis / np.linalg.norm(axis) * rng.uniform(0.0, p.release_spin)
        bias = rng.normal(size=3) * p.imu_orientation_bias if p.imu_orientation_bias > 0 else np.zeros(3)
        rate_bias = rng.normal(size=3) * p.imu_rate_bias if p.imu_rate_bias > 0 else np.zeros(3)
        mass = rng.uniform(1 - p.mass_spread, 1 + p.mass_spread, size=2) if p.mass_spread > 0 else np.ones(2)
        inertia = rng.uniform(1 - p.inertia_spread, 1 + p.inertia_spread, size=2) if p.inertia_spread > 0 else np.ones(2)
        com = rng.uniform(-p.com_offset, p.com_offset, size=(2, 3)) if p.com_offset > 0 else np.zeros((2, 3))
        return cls(spin, bias, rate_bias, mass, inertia, com)


def sensed(obs: Array, p: Perturbations, draw: EpisodeDraw, rng: np.random.Generator) -> Array:
    """The observation ``obs`` (32,) as the device's sensors report it (a new array)."""
    out = obs.copy()
    if p.imu_orientation_noise > 0 or p.imu_orientation_bias > 0:
        error = draw.orientation_bias + (rng.normal(size=3) * p.imu_orientation_noise if p.imu_orientation_noise > 0 else 0.0)
        R = obs[Obs.R_L].reshape(3, 3) @ posture.rotation_from_vector(error)  # the error in the body frame
        out[Obs.R_L] = np.clip(R.ravel(), -1.0, 1.0)
    for block in (Obs.omega_L, Obs.omega_R):
        if p.imu_rate_noise > 0:
            out[block] += rng.normal(size=3) * p.imu_rate_noise
        out[block] += draw.rate_bias
    if p.encoder_resolution > 0:
        out[Obs.theta_R] = np.round(obs[Obs.theta_R] / p.encoder_resolution) * p.encoder_resolution
    return out


def lagged_energy(tau_start: Array, tau_command: Array, time_constant: float, duration: float) -> Array:
    """``∫ τ_i² dt`` (N²·m²·s) of each motor over ``duration`` (s), its torque starting at ``tau_start``
    and following the constant ``tau_command`` as a first-order lag, ``τ(t) = τc + (τ0 - τc) e^(-t/T)``."""
    c = np.asarray(tau_command, dtype=float)
    d = np.asarray(tau_start, dtype=float) - c
    if time_constant <= 0:
        return c * c * duration
    e1 = -math.expm1(-duration / time_constant)
    e2 = -math.expm1(-2.0 * duration / time_constant)
    return c * c * duration + 2.0 * c * d * time_constant * e1 + d * d * time_constant / 2.0 * e2


def lead_command(wanted: Array, applied: Array, time_constant: float, period: float) -> tuple[Array, Array]:
    """The command whose first-order-lagged torque averages ``wanted`` over the next ``period`` (s),
    and the torque the motors hold at its end; torques as fractions of the bound (an action's scale).

    A motor holding ``a`` under the command ``c`` applies ``c + (a - c) e^(-t/T)``, on average
    ``c + (a - c) β`` with ``β = T/h (1 - e^(-h/T))`` over a period ``h``: so
    ``c = (wanted - β a) / (1 - β)``, clipped to [-1, 1]. The motors' torque ``a`` is not observed:
    a controller tracks it from its own commands (the value returned). With ``time_constant`` 0 the
    command is ``wanted`` and the motors hold it at once."""
    wanted = np.asarray(wanted, dtype=float)
    if time_constant <= 0:
        return wanted, wanted
    applied = np.asarray(applied, dtype=float)
    decay = math.exp(-period / time_constant)
    beta = time_constant / period * (1.0 - decay)
    command = np.clip((wanted - beta * applied) / (1.0 - beta), -1.0, 1.0)
    return command, command + (applied - command) * decay
