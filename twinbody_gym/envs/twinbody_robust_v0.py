"""``TwinBody-Robust-v0``: ``TwinBody-v0``'s drops as they happen (MuJoCo)."""

from __future__ import annotations

from typing import Any

from twinbody_gym.envs.twinbody_v0 import TwinBodyEnv
from twinbody_gym.perturbations import ROBUST, Perturbations


class TwinBodyRobustEnv(TwinBodyEnv):
    r"""
    ## Description

    ``TwinBody-v0`` with every perturbation of :mod:`twinbody_gym.perturbations` on: the phone slips
    from a hand with some spin, its IMU is noisy and biased, its hinge encoders are quantised, its
    motors take time to reach a torque, and its masses, inertias and centres of mass are a few
    percent off the model that the controllers are given (``env.unwrapped.params``, nominal).
    The paper's drops start at rest and its controller knows the exact model; this env asks how
    an optimal-control expert and a learned policy degrade when neither holds.

    ## Perturbations

    | Argument                  | Default            | Unit  | Meaning                                                  |
    |---------------------------|--------------------|-------|----------------------------------------------------------|
    | ``release_spin``          | 1.0                | rad/s | largest L-body body rate at release (direction uniform, magnitude uniform up to it) |
    | ``imu_orientation_noise`` | 0.5° (0.00873)     | rad   | std per axis of the observed ``R_L``'s error, per step   |
    | ``imu_orientation_bias``  | 1° (0.01745)       | rad   | std per axis of its error fixed for the episode          |
    | ``imu_rate_noise``        | 0.02               | rad/s | std per axis of the observed ``ω_L``, ``ω_R`` noise, per step |
    | ``imu_rate_bias``         | 0.01               | rad/s | std per axis of their offset fixed for the episode       |
    | ``encoder_resolution``    | 2π/4096            | rad   | the observed hinge angles rounded to it (12-bit encoders) |
    | ``motor_time_constant``   | 0.01               | s     | first-order lag of the applied torque behind the command |
    | ``mass_spread``           | 0.05               | -     | each body's mass times U(0.95, 1.05), per episode        |
    | ``inertia_spread``        | 0.05               | -     | each body's inertia times U(0.95, 1.05), per episode     |
    | ``com_offset``            | 0.001              | m     | each body's CoM shifted by U(-1, 1) mm per axis, per episode |

    Each is a ``gym.make`` argument here and in ``TwinBody-v0`` (where all are 0), e.g.
    ``gym.make("TwinBody-Robust-v0", motor_time_constant=0.0)`` turns one off; ``perturbations=``
    takes a whole :class:`~twinbody_gym.perturbations.Perturbations` (``ROBUST.scaled(2)``: all
    twice as strong). A negative level, or a spread that would make a mass or an inertia
    non-positive, raises ``ValueError`` naming the argument.

    ## Action Space, Observation Space, Rewards, Starting State, Episode End, other Arguments

    As ``TwinBody-v0`` (its docstring has the tables), but that the observation's orientation, body
    rates and hinge angles are as the sensors report them, and a drop starts with the L-body
    spinning. The landing info and the reward use the true state; the torque energy is that of the
    applied (lagging) torque. A drop released with spin has angular momentum and cannot stop
    rotating, so the success criterion's rate bound does not apply to it
    (:func:`twinbody_gym.success.landing_success`); the orientation, first-contact and hinge rules do.
    Everything is drawn from the env's seeded generator after the drop: a seed gives the same
    drop as in ``TwinBody-v0``, with the same spin direction at every level.

    ## Version History

    - v0 (0.9.0): initial release.
    """

    def __init__(self, perturbations: Perturbations | None = None, **kwargs: Any) -> None:
        super().__init__(perturbations=ROBUST if perturbations is None else perturbations, **kwargs)
