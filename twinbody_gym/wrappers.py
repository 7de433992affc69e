"""Wrappers for the envs of the package."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from twinbody_gym.observation import Obs


class FlatGoalObservation(gym.ObservationWrapper):
    """``TwinBody-Goal-v0``'s ``Dict`` observation as one vector (35,): ``observation`` (22) then
    ``desired_goal`` (13). Its first 32 entries are ``TwinBody-v0``'s observation layout
    (:class:`~twinbody_gym.observation.Obs`: the target orientation and the yaw-free flag at 22-31),
    and 32-34 add the goal's hinge angles and hinges-fixed flag (``Obs.theta_R_target``,
    ``Obs.hinges_fixed``); the achieved goal, a function of the state, is left out.

    Example::

        env = FlatGoalObservation(gym.make("TwinBody-Goal-v0"))
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or {"observation", "desired_goal"} - set(space.spaces):
            raise ValueError(
                f"FlatGoalObservation needs a Dict observation with 'observation' and 'desired_goal', got {space}"
            )
        state, goal = space["observation"], space["desired_goal"]
        size = state.shape[0] + goal.shape[0]
        if size != Obs.flat_goal_size:
            raise ValueError(f"FlatGoalObservation expects {Obs.flat_goal_size} entries, the env gives {size}")
        self.observation_space = spaces.Box(
            np.concatenate([state.low, goal.low]), np.concatenate([state.high, goal.high]), dtype=np.float64
        )

    def observation(self, observation: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        return np.concatenate([observation["observation"], observation["desired_goal"]])


def make_flat(env_id: str, **kwargs: object) -> gym.Env:
    """``gym.make(env_id, **kwargs)``, a goal env's ``Dict`` observation flattened
    (:class:`FlatGoalObservation`): the one-vector observation that ``evaluate.py`` and DAgger fly."""
    env = gym.make(env_id, **kwargs)
    return FlatGoalObservation(env) if isinstance(env.observation_space, spaces.Dict) else env
