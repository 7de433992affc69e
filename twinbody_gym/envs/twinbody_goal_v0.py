"""The twin-body environment with a desired landing posture per episode (the goal convention)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from twinbody_gym.cases import tilted_drop
from twinbody_gym.envs.twinbody_v0 import TwinBodyEnv
from twinbody_gym.goals import GoalDistribution, achieved_goal, goal_errors, goal_kind, goal_vector, parse_goal
from twinbody_gym.observation import Goal, Obs
from twinbody_gym.targets import Target

#: The state part of :class:`~twinbody_gym.observation.Obs`: entries 0-21.
STATE = slice(0, Obs.R_target.start)
#: Orientation goals are asked of drops released within this angle of them (rad), as Table I's
#: are (43° and 48°): from anywhere the expert lands 20% of them, from within 60° 96%
#: (``bench/goal_kinds.py``, docs/environment.md).
DEFAULT_ORIENTATION_MAX_TILT = math.radians(60.0)


class TwinBodyGoalEnv(TwinBodyEnv):
    r"""
    ## Description

    ``TwinBody-v0``'s device, drops and physics, with a **desired landing posture drawn per
    episode**: the paper's problem is landing "with desired postures" (Table I asks for two).
    A goal says which face of the L-body lands, or its whole orientation (the paper's Ψ, Eq. 29),
    and optionally both hinge angles at landing (:mod:`twinbody_gym.goals`). The observation,
    reward and termination follow the convention of Gymnasium-Robotics, so that hindsight
    relabelling (stable-baselines3's ``HerReplayBuffer``) works on it as it is.

    ## Goal kinds

    | kind                  | fixes                                                | success rules (``twinbody_gym.success``) |
    |-----------------------|------------------------------------------------------|---------------------------|
    | ``"face"``            | the L-body face that lands first (turn about the vertical free) | orientation, rates, first contact on the face |
    | ``"face_hinge"``      | the face and both hinge angles                       | and the hinge angles      |
    | ``"orientation"``     | the L-body's whole orientation (Ψ, Eq. 29)           | orientation, rates        |
    | ``"orientation_hinge"`` | the whole orientation and both hinge angles (Table I's desired q) | and the hinge angles |

    Each episode draws a kind (``kind_weights``: 0.3, 0.3, 0.3 and 0.1 by default), then a face
    uniformly, the hinge angles uniformly among the named postures that fit the face (flat, right
    angle, closed: :func:`twinbody_gym.goals.hinge_postures_for`) and, for the orientation kinds, a
    uniform turn about the vertical (:class:`twinbody_gym.goals.GoalDistribution`). The expert
    (``bench/goal_kinds.py``, 25 drops a kind) lands 64% of face goals and 36% of face goals with
    hinge angles; of orientation goals it lands 96%, and of those with hinge angles 20%, from
    releases within ``orientation_max_tilt`` = 60° of them (20% and 0% from anywhere): the last
    kind is drawn least.

    ## Action Space

    As ``TwinBody-v0``: ``Box(-1, 1, (2,), float32)``, the two joint torques over ``tau_max``.

    ## Observation Space

    ``Dict`` of three ``Box`` (float64):

    | Key               | Shape | Content                                                                 |
    |-------------------|-------|-------------------------------------------------------------------------|
    | ``observation``   | (22,) | ``TwinBody-v0``'s entries 0-21: ``R_L``, ``ω_L``, ``ω_R``, ``θR``, ``θ̇R``, CoM height and speed, time to landing |
    | ``desired_goal``  | (13,) | the goal: ``R*`` (9, row-major), yaw-free flag, ``θR*`` (2, rad), hinges-fixed flag |
    | ``achieved_goal`` | (13,) | the same layout for the present state: ``R_L``, the goal's yaw flag, ``θR``, the goal's hinge flag |

    ``twinbody_gym.wrappers.FlatGoalObservation`` gives one flat vector (35,): ``observation`` then
    ``desired_goal``, whose first 32 entries are ``TwinBody-v0``'s layout.

    ## Rewards

    As ``TwinBody-v0``, with the hinge error added to the orientation error where the goal fixes
    the hinges: per step ``reward_energy = -τᵀ K τ · Δt``, and on the landing step
    ``reward_posture = -orientation_weight · (e + e_θR) - velocity_weight · |ω|``, ``e`` the
    orientation error, ``e_θR`` the larger hinge angle error (rad). ``compute_reward(achieved_goal,
    desired_goal, info)`` gives the same reward for any goals, over a batch as well (``info`` a dict,
    or a sequence of dicts): the energy term and the landing are read from ``info``
    (``reward_energy``, ``landed``, ``landing_rates``), the errors from the goals. The step's reward
    *is* ``compute_reward`` of the step. With stable-baselines3's ``HerReplayBuffer`` pass
    ``replay_buffer_kwargs={"copy_info_dict": True}``, so that relabelled steps keep their info.

    ## Starting State

    As ``TwinBody-v0``, but that an orientation goal is asked of a drop whose L-body is released
    within ``orientation_max_tilt`` of it (``twinbody_gym.cases.tilted_drop``: the tilt uniform up
    to it, its direction, the yaw and the hinge angles random), as Table I's two drops are (43° and
    48° from their goals). ``reset(options={"goal": g})`` sets the goal (anything
    :func:`twinbody_gym.goals.parse_goal` takes: a face name, ``"case1"``, ``"case2_posture"``, a
    mapping ``{"face": ..., "theta_R": ...}`` or ``{"orientation": θL1..3 or R, "theta_R": ...}``);
    ``posture``, ``velocity`` and ``height`` as in ``TwinBody-v0``. ``target`` is refused.

    ## Episode End

    As ``TwinBody-v0``: termination at the landing instant, truncation after ``max_flight_time``.
    ``compute_terminated`` and ``compute_truncated`` give them from ``info`` (they do not depend on
    the goal). On the landing step ``info`` also holds ``goal_kind`` and ``hinge_error_deg``.

    ## Arguments

    | Argument          | Default                    | Meaning                                                  |
    |-------------------|----------------------------|----------------------------------------------------------|
    | ``goal``          | ``None``                   | one goal for every episode (``parse_goal``'s forms); ``None``: drawn |
    | ``kind_weights``  | ``(0.3, 0.3, 0.3, 0.1)``   | frequencies of the goal kinds, in the order of the table |
    | ``orientation_max_tilt`` | ``π/3``             | orientation goals: the largest release tilt from them (rad); ``π``: anywhere |
    | the rest          |                            | ``TwinBody-v0``'s arguments but ``case`` and ``target``  |

    ## Version History

    - v0 (0.8.0): initial release.
    """

    def __init__(
        self,
        goal: Any = None,
        kind_weights: Sequence[float] = GoalDistribution().kind_weights,
        orientation_max_tilt: float = DEFAULT_ORIENTATION_MAX_TILT,
        **kwargs: Any,
    ) -> None:
        for name in ("case", "target"):
            if name in kwargs:
                raise ValueError(f"TwinBody-Goal-v0 takes no {name!r}: pass goal=... or reset(options={{'goal': ...}})")
        super().__init__(**kwargs)
        self.goal_distribution = GoalDistribution(tuple(float(w) for w in kind_weights))  # type: ignore[arg-type]
        if not (math.isfinite(orientation_max_tilt) and 0 <= orientation_max_tilt <= math.pi):
            raise ValueError(f"orientation_max_tilt must be in [0, π] rad, got {orientation_max_tilt!r}")
        self.orientation_max_tilt = float(orientation_max_tilt)
        self.fixed_goal: Target | None = None if goal is None else parse_goal(goal, self.params)
        if self.fixed_goal is not None:
            self.default_target = self.fixed_goal
        state = self.observation_space
        goal_box = spaces.Box(-np.inf, np.inf, shape=(Goal.size,), dtype=np.float64)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(state.low[STATE], state.high[STATE], dtype=np.float64),
                "achieved_goal": goal_box,
                "desired_goal": goal_box,
            }
        )
        self._goal = goal_vector(self.default_target)

    # ------------------------------------------------------------------ reset and step
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        options = dict(options or {})
        if "target" in options:
            raise ValueError("TwinBody-Goal-v0 takes a goal, not a target: reset(options={'goal': ...})")
        gym.Env.reset(self, seed=seed)  # seed first: the goal is drawn from the same generator as the drop
        if "goal" in options:
            target = parse_goal(options.pop("goal"), self.params)
        elif self.fixed_goal is not None:
            target = self.fixed_goal
        else:
            target = self.goal_distribution.sample(self.np_random, self.params)
        if not target.yaw_free and "posture" not in options and self.orientation_max_tilt < math.pi:
            # An orientation goal is asked of a drop released within orientation_max_tilt of it.
            tilt = self.np_random.uniform(0.0, self.orientation_max_tilt)
            drop = tilted_drop(self.np_random, self.params, tilt, self.np_random.uniform(*self.height_range), target)
            options = {"posture": drop.posture, "height": drop.height, **options}
        flat, info = super().reset(options={**options, "target": target})
        self._goal = goal_vector(target)
        info["goal_kind"] = goal_kind(target)
        return self._dict_obs(flat), info

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict[str, Any]]:
        flat, _, terminated, truncated, info = super().step(action)
        obs = self._dict_obs(flat)
        true = self.true_observation  # the reward and the achieved goal: the true state, not the sensors'
        rates = np.r_[true[Obs.omega_L], true[Obs.omega_R], true[Obs.theta_R_dot]]
        info["landed"] = terminated
        info["landing_rates"] = float(np.linalg.norm(rates)) if terminated else 0.0
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        if terminated:
            info["reward_posture"] = reward - info["reward_energy"]
            info["goal_kind"] = goal_kind(self.target)
        return obs, reward, terminated, truncated, info

    def _dict_obs(self, flat: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        true = self.true_observation  # the same as flat unless sensor perturbations are on
        return {
            "observation": flat[STATE].copy(),
            "achieved_goal": achieved_goal(true[Obs.R_L], true[Obs.theta_R], self._goal),
            "desired_goal": self._goal.copy(),
        }

    # ------------------------------------------------------------------ the goal convention
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> NDArray[np.float64] | float:
        """The step reward for these goals: ``info``'s energy term, plus the posture term where
        ``info`` says the step landed. Goals of shape (13,) or (n, 13); ``info`` a dict or n dicts."""
        energy, landed, rates = _from_info(info, ("reward_energy", "landed", "landing_rates"))
        orientation, hinge = goal_errors(achieved_goal, desired_goal)
        posture = -self.orientation_weight * (orientation + hinge) - self.velocity_weight * rates
        return energy + np.where(landed > 0.5, posture, 0.0)

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> NDArray[np.bool_] | bool:
        """Whether the step landed (the goal does not change when the device touches)."""
        return _from_info(info, ("landed",))[0] > 0.5

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> NDArray[np.bool_] | bool:
        """Whether the step ran out of flight time without landing."""
        landed, time = _from_info(info, ("landed", "time"))
        return (landed < 0.5) & (time >= self.max_flight_time - 1e-9)


def _from_info(info: Any, keys: tuple[str, ...]) -> list[Any]:
    """``info[key]`` for one info dict (floats), or arrays over a sequence of them."""
    infos = [info] if isinstance(info, Mapping) else list(info)
    missing = sorted({k for i in infos for k in keys if k not in i})
    if missing:
        raise ValueError(
            f"the step's info lacks {missing}: the reward depends on the torques and on the landing, not on the "
            "goals alone; pass the info that step() returned (stable-baselines3: HerReplayBuffer with "
            "replay_buffer_kwargs={'copy_info_dict': True})"
        )
    values = [np.array([float(i[k]) for i in infos]) for k in keys]
    return [float(v[0]) for v in values] if isinstance(info, Mapping) else values
