"""A learned policy's flight as the expert's first guess: the expert guided by DAgger.

The plan-once expert's plan at a drop's release is fast when a library neighbour's torques
converge (most drops: 0.3 s median) and slow when they do not: its late landings are found by the
cascade's late stages after 400-1,700 IPOPT iterations, and its misses run the whole cascade (the
p95 of 8-10 s; ``docs/results.md``, 0.18.0). A DAgger policy lands most of what the expert lands
and flies every drop in milliseconds; its flight ends near the terminal set even where it misses,
so its torques are a start from which the hard problem, or the same with the criterion's thinnest
margins from their soft plan (the cascade's ``warm_relaxed`` stage), converges in tens of iterations.

:class:`PolicyGuess` flies a policy on a private copy of the nominal env, from the drop its
release observation describes, and returns the policy's torques:
:class:`~twinbody_gym.expert.ExpertPolicy`'s ``first_guess``. :func:`guided_expert` is the expert
so guided, with its stages and time budget (:data:`GUIDED_STAGES`, :data:`GUIDED_TIME_BUDGET`):
``evaluate.py --policies expert_guided``. On the 200 report drops of ``TwinBody-v0`` it lands 162
against the plan-once expert's 159 (+4 / -1), its first plan in 1.91 s at the 95th percentile
against 10.7 s in the same run (``docs/results.md``, 0.24.0).

With ``replanning``, :func:`guided_expert` is the re-planning expert
(:class:`~twinbody_gym.replanning.ReplanningExpert`, a re-plan every 50 ms within 30 ms) with that
first plan, and plans that end with the R-body :data:`REPLAN_CLEARANCE` clear of an R-body touch
rather than 1 mm: ``evaluate.py --policies expert_replan`` (0.26.0). On ``TwinBody-Robust-v0``'s
30 robustness drops it lands 19, 20 and 14 at half, once and twice its level against the plan-once
expert's 17, 14 and 12 (on 120 drops 84, 80, 58 against 77, 69, 51), its re-plans in 40 ms median,
48 ms p95 (``bench/robustness.py``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from agents.dagger import LABEL_CLEARANCE
from twinbody_gym import posture
from twinbody_gym.goals import target_from_observation
from twinbody_gym.ids import ENV_ID, GOAL_ENV_ID, SAME_DROPS_AS
from twinbody_gym.observation import Obs
from twinbody_gym.posture import Array
from twinbody_gym.rollout import rollout
from twinbody_gym.wrappers import make_flat

#: The guided expert's cascade: the guess's hard and relaxed starts first, then the plan-once
#: expert's own stages in their order.
GUIDED_STAGES = ("warm_start", "warm_relaxed", "library", "soft", "continuation", "loops", "relaxed")
#: Wall-clock seconds the guided expert's first plan may spend (IPOPT stopped, the best plan so
#: far returned: :class:`~twinbody_gym.ocp.LandingOCP`'s ``time_budget``): a first decision takes
#: up to 0.25 s more (the flight, the plan's rollout and TVLQR gains), and 2 s is the goal.
GUIDED_TIME_BUDGET = 1.6
#: The guided expert's first plan with ``reproducible``: IPOPT iterations over its cascade, the NLP
#: that spends the last one stopped there (``LandingOCP``'s ``iteration_budget``, ``stop_at_budget``):
#: the median at which :data:`GUIDED_TIME_BUDGET` stopped the first plans it stopped on the 2-core
#: machine of 0.28.0 (168 on 30 drops of ``TwinBody-Robust-v0``, ``bench/replan_budgets.py``).
GUIDED_ITERATION_BUDGET = 160
#: The guided re-planner's clearance (m) at touchdown, the DAgger labels' margin: its flights, off
#: the model, cross a 1 mm margin both ways, and with 4 mm the plan-once expert lands 320 of the
#: robustness table's 450 perturbed flights against 292 (``docs/results.md``, 0.17.0).
REPLAN_CLEARANCE = LABEL_CLEARANCE


class PolicyGuess:
    """``policy``'s flight of a drop, from its release observation, on the nominal ``env_id``.

    The copy is reset to the drop the observation describes (the L-body's orientation and rates,
    the hinge angles and rates, the release height, the target) and flown to its landing; the
    result is the actions, normalised torques, one per control period. Only a release can be
    described so (the centre of mass at rest): called with a later observation it returns ``None``.
    ``TwinBody-Robust-v0``'s guesses fly nominal ``TwinBody-v0`` (:data:`~twinbody_gym.ids.SAME_DROPS_AS`):
    the model the expert knows.
    """

    def __init__(self, policy: Any, env_id: str) -> None:
        self.policy = policy
        self.env_id = SAME_DROPS_AS.get(env_id, env_id)
        self.env = make_flat(self.env_id)

    def drop_options(self, obs: Array) -> dict[str, Any]:
        """The ``reset(options=...)`` of the drop whose release ``obs`` is."""
        obs = np.asarray(obs, dtype=float)
        theta_L = posture.matrix_to_euler123(obs[Obs.R_L].reshape(3, 3))
        theta_L_dot = posture.body_rates_to_euler_rates(theta_L, obs[Obs.omega_L])
        target = target_from_observation(obs)
        return {
            "posture": np.r_[theta_L, obs[Obs.theta_R]],
            "velocity": np.r_[theta_L_dot, obs[Obs.theta_R_dot]],
            "height": float(obs[Obs.com_height]),
            ("goal" if self.env_id == GOAL_ENV_ID else "target"): target,
        }

    @staticmethod
    def is_release(obs: Array) -> bool:
        """Whether ``obs`` describes a release (the centre of mass at rest), the only state the copy
        can be reset to."""
        return abs(float(np.asarray(obs)[Obs.com_speed])) <= 1e-9

    def __call__(self, obs: Array) -> Array | None:
        obs = np.asarray(obs, dtype=float)
        if not self.is_release(obs):  # no drop to reset the copy to
            return None
        first, _ = self.env.reset(options=self.drop_options(obs))
        return np.array([np.clip(step.action, -1.0, 1.0) for step in rollout(self.env, self.policy, obs=first)])


def guided_expert(
    env: gym.Env, policy: Any, jit: bool = True, replanning: bool = False, reproducible: bool = False, **kwargs: Any
) -> Any:
    """The expert for ``env`` whose first plans start from ``policy``'s flights (:class:`PolicyGuess`),
    with :data:`GUIDED_STAGES` and :data:`GUIDED_TIME_BUDGET` unless ``kwargs`` say otherwise; with
    ``replanning``, the :class:`~twinbody_gym.replanning.ReplanningExpert` so guided, its first plan
    and its re-plans for the success criterion :data:`REPLAN_CLEARANCE` clear of an R-body touch.

    With ``reproducible``, iteration budgets stand for the time budgets (:data:`GUIDED_ITERATION_BUDGET`
    for the first plan, :data:`~twinbody_gym.replanning.REPLAN_ITERATIONS` for each re-plan): the
    same drop then flies the same in every run, however fast the machine."""
    from twinbody_gym.expert import ExpertPolicy
    from twinbody_gym.ocp import TerminalSet
    from twinbody_gym.replanning import REPLAN_ITERATIONS, ReplanningExpert

    kwargs.setdefault("stages", GUIDED_STAGES)
    guess = PolicyGuess(policy, env.spec.id if env.spec is not None else ENV_ID)
    if replanning:
        if reproducible:
            kwargs.setdefault("first_plan_iterations", GUIDED_ITERATION_BUDGET)
            kwargs.setdefault("replan_budget", None)
            kwargs.setdefault("replan_iterations", REPLAN_ITERATIONS)
        kwargs.setdefault("first_plan_budget", None if reproducible else GUIDED_TIME_BUDGET)
        kwargs.setdefault("criterion", TerminalSet(clearance=REPLAN_CLEARANCE))
        return ReplanningExpert.for_env(env, jit=jit, first_guess=guess, **kwargs)
    if reproducible:
        kwargs.setdefault("iteration_budget", GUIDED_ITERATION_BUDGET)
        kwargs.setdefault("stop_at_budget", True)
    kwargs.setdefault("time_budget", None if reproducible else GUIDED_TIME_BUDGET)
    return ExpertPolicy.for_env(env, jit=jit, first_guess=guess, **kwargs)
