"""A learned policy told the motors' data sheet: its commands lead their lag, as the expert's do.

``TwinBody-Robust-v0``'s hinge motors follow a command as a first-order lag (10 ms at its level,
:mod:`twinbody_gym.perturbations`). The expert is told that time constant and commands the torque
whose lagged average over the next control period is the one it wants
(:func:`~twinbody_gym.perturbations.lead_command`); a learned policy trained on motors that act at
once is told nothing, and its flights fall apart: the shipped DAgger lands 4 of the robustness
table's 30 drops with the motors at that level, against 23 nominal. :class:`MotorLead` gives a
policy the same data sheet and the same lead, nothing else: every action is still the network's
wanted torque, and on an env whose motors act at once the wrapper changes no action.

    env = gym.make("TwinBody-Robust-v0")
    policy = MotorLead.for_env(load_dagger(PRETRAINED_DAGGER), env)   # evaluate.py's dagger_lead

:class:`LeadAction` is the same lead on the env's side, for training: an agent trained behind it
acts in wanted torques (``SACConfig.lead_motors``), and is flown led by :class:`MotorLead`.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from twinbody_gym.perturbations import lead_command
from twinbody_gym.posture import Array


def data_sheet(env: gym.Env) -> tuple[float, float]:
    """``env``'s motors' time constant (s; the specification, not an episode's draw; 0 where the env
    has no perturbations) and its control period (s)."""
    base = env.unwrapped
    perturbations = getattr(base, "perturbations", None)
    return (0.0 if perturbations is None else perturbations.motor_time_constant), base.dt


class MotorLead:
    """``policy`` whose actions (wanted torques, fractions of the bound) are commanded so that motors
    lagging by ``time_constant`` (s) apply them on average over each ``control_period`` (s).

    The motors' torque is not observed: it is tracked from the wrapper's own commands, from rest at
    each drop's first step (``episode_start``), row by row for a batch of observations.
    """

    def __init__(self, policy: Any, time_constant: float, control_period: float) -> None:
        if not (isinstance(time_constant, (int, float)) and math.isfinite(time_constant) and time_constant >= 0):
            raise ValueError(f"time_constant must be a finite number of seconds >= 0, got {time_constant!r}")
        if not (isinstance(control_period, (int, float)) and math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period must be a finite number of seconds > 0, got {control_period!r}")
        self.policy = policy
        self.time_constant = float(time_constant)
        self.control_period = float(control_period)
        self.applied: Array | None = None  # the motors' torque now, as the commands so far leave it

    @classmethod
    def for_env(cls, policy: Any, env: gym.Env) -> MotorLead:
        """``policy`` led by ``env``'s data sheet: its motors' time constant (the specification, not an
        episode's draw; 0 where the env has no perturbations) and its control period."""
        return cls(policy, *data_sheet(env))

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        actions, state = self.policy.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        if self.time_constant <= 0:
            return actions, state
        wanted = np.asarray(actions, dtype=float)
        if self.applied is None or self.applied.shape != wanted.shape:
            self.applied = np.zeros_like(wanted)
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if wanted.ndim == 1:
                if starts.any():
                    self.applied = np.zeros_like(wanted)
            else:
                self.applied[starts] = 0.0
        command, self.applied = lead_command(wanted, self.applied, self.time_constant, self.control_period)
        return command.astype(np.asarray(actions).dtype), state


class LeadAction(gym.ActionWrapper):
    """``env`` whose actions are wanted torques: each is commanded as :class:`MotorLead` commands it,
    by ``env``'s data sheet (:func:`data_sheet`), the motors' torque tracked from rest at each reset.
    An agent trained behind it learns what the lead leaves (model errors, noise, spin), not the lag
    itself; flown by ``MotorLead.for_env`` on the bare env it makes the same commands."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.time_constant, self.control_period = data_sheet(env)
        self.applied = np.zeros(env.action_space.shape)

    def reset(self, **kwargs):
        self.applied = np.zeros(self.env.action_space.shape)
        return self.env.reset(**kwargs)

    def action(self, action):
        if self.time_constant <= 0:
            return action
        command, self.applied = lead_command(action, self.applied, self.time_constant, self.control_period)
        return command.astype(np.float32)
