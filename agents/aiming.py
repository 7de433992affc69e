"""A goal-conditioned policy that chooses where to aim: aimed-off goals tried on the model first.

The goal DAgger misses about a quarter of the goals the expert lands, many of them by a little: of
the 28 face goals of the drops F it misses and the expert lands, 16 touch with the R-body first (12
of them with the L-body within the criterion's 10°; of 10 measured, 9 had the R-body 0.1-2.2 mm
low), and half of the rest land 10-20° off. Asked for a slightly different goal, the same network
flies a different flight, and flights toward goals tilted a few degrees off land drops that the
goal itself misses: of the 400 drops E (seeds 3,006,200-3,006,599) the shipped goal DAgger lands
166 as asked and 200 when any of its flights toward the goal and 18
goals tilted 3°, 6° and 10° off counts (``bench/aim_tilt.py``). Its members, each alone, err each
their own way: where none of the ensemble's 19 flights lands, one member's flight toward one of the
same 19 goals lands 16 more drops of E, every one a drop the expert lands (216 in all).

:class:`AimedPolicy` makes that a policy. At a drop's release it flies its policy on a private copy
of the nominal env (:class:`~agents.warm_start.PolicyGuess`'s: the model the expert is given, none
of the env's perturbations) toward the goal; if that flight misses by the success criterion of the
drop's own goal, it flies the aimed-off goals there side by side (one batched decision a step) and
takes the first that lands, in the order of :func:`aim_offsets`; where none lands, it flies each
member of the ensemble in turn toward the goal and every aimed-off goal, and takes the first
member's first landing (the policy toward the goal itself where nothing lands). It then flies the
drop with that network toward that goal. Every action is a network's: the model only picks which
of the shipped networks flies and which goal it is shown. An aimed-off goal is the goal's L-body orientation ``R*`` turned about a
horizontal axis by one of :data:`AIM_TILTS`, :data:`AIM_AXES` axes evenly around the vertical; a face
goal stays a face goal (the turn about the vertical free), its hinge angles are kept. On the
nominal env the copy is the env's own physics, so the drop lands when one of those flights did;
on ``TwinBody-Robust-v0`` the copy is the nominal model and the env is not.

On 1,200 drops nothing chose (F, G and H, seeds 3,006,630-3,007,829) it lands 631 of the expert's
669 landings, 0.943, against 0.734 as asked (``docs/results.md`` 0.30.0). The choice is a
planner's: up to 209 flights on the model, 1.83 s median at a drop's first decision alone on the
machine (0.10 s where the goal's own flight lands); every later decision is the network's.

    python evaluate.py --env TwinBody-Goal-v0 --policies dagger,dagger_aimed,expert
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.warm_start import PolicyGuess
from twinbody_gym import posture
from twinbody_gym.observation import Obs
from twinbody_gym.posture import Array
from twinbody_gym.wrappers import make_flat

#: How far the aimed-off goals' orientations are tilted from the goal's (rad): one ring of
#: :data:`AIM_AXES` goals per tilt, the smaller tilts tried first. Chosen on the drops E
#: (``bench/aim_tilt.py``, ``bench/results/aim_tilt.json``): the goal DAgger lands 166 of them as
#: asked; with a ring of 3°, 6° or 10° alone 192, 191, 187; with 3° and 6° 197; with all three 200.
AIM_TILTS = (math.radians(3.0), math.radians(6.0), math.radians(10.0))
#: How many tilt axes each ring has, evenly spaced around the vertical.
AIM_AXES = 6


def aim_offsets(tilts: tuple[float, ...] = AIM_TILTS, axes: int = AIM_AXES) -> Array:
    """The world-frame rotations (k, 3, 3) that turn a goal's ``R*`` into its aimed-off goals: the
    identity (the goal itself) first, then for each of ``tilts`` (rad) a tilt by it about each of
    ``axes`` horizontal axes."""
    if not tilts or not all(isinstance(t, (int, float)) and math.isfinite(t) and 0.0 < t < math.pi / 2 for t in tilts):
        raise ValueError(f"tilts must be one or more angles in (0, pi/2) rad, got {tilts!r}")
    if not (isinstance(axes, int) and axes >= 1):
        raise ValueError(f"axes must be an integer >= 1, got {axes!r}")
    turns = [2.0 * math.pi * k / axes for k in range(axes)]
    rings = [posture.rotation_from_vector([t * math.cos(a), t * math.sin(a), 0.0]) for t in tilts for a in turns]
    return np.array([np.eye(3), *rings])


def aim(observation: Array, offsets: Array) -> Array:
    """``observation`` (…, n) with its goal orientation ``R*`` turned by ``offsets`` (…, 3, 3: one
    rotation for all rows, or one per row); a copy, its precision kept."""
    obs = np.array(observation, dtype=np.result_type(observation, np.float32))
    R = obs[..., Obs.R_target]
    obs[..., Obs.R_target] = (np.asarray(offsets) @ R.reshape(*R.shape[:-1], 3, 3)).reshape(R.shape)
    return obs


class AimedGoal:
    """``policy`` shown the goal of its observations turned by ``offset`` (world frame, 3×3)."""

    def __init__(self, policy: Any, offset: Array) -> None:
        self.policy, self.offset = policy, np.asarray(offset, dtype=float)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return self.policy.predict(
            aim(observation, self.offset), state=state, episode_start=episode_start, deterministic=deterministic
        )


class AimedPolicy:
    """``policy`` flown toward the first of the goal and its aimed-off goals that it lands on the
    model, or, where it lands none of them, the first that one of ``members`` lands (see the
    module's docstring).

    Args:
        policy: a policy of the env's flat observation, which reads its goal (target) orientation at
            ``Obs.R_target``: the goal DAgger, or ``TwinBody-v0``'s DAgger and its face target.
        env_id: the env it flies; the flights on the model fly its nominal counterpart
            (:class:`~agents.warm_start.PolicyGuess`).
        tilts, axes: the aimed-off goals (:func:`aim_offsets`).
        members: policies of the same observation tried in turn where ``policy`` lands none of its
            goals, each toward the goal and every aimed-off goal: an ensemble's members, each alone
            (``make_aimed`` passes them).

    Attributes:
        pilots: ``policy``, then ``members``: who may fly a drop.
        chosen: per drop flown, ``(pilot, goal)``: the index in :attr:`pilots` of who flew it and of
            the goal it flew toward (0: the goal itself; ``k``: the ``k``-th aimed-off goal);
            ``None`` for a drop that began after its release, flown by ``policy`` toward the goal.
        flights: per drop, how many flights on the model the choice took.
    """

    def __init__(
        self,
        policy: Any,
        env_id: str,
        tilts: tuple[float, ...] = AIM_TILTS,
        axes: int = AIM_AXES,
        members: Sequence[Any] = (),
    ) -> None:
        self.policy = policy
        self.pilots = [policy, *members]
        self.offsets = aim_offsets(tilts, axes)
        self.guess = PolicyGuess(policy, env_id)  # the drop of a release observation, on the model
        self.models = [self.guess.env] + [make_flat(self.guess.env_id) for _ in range(len(self.offsets) - 1)]
        self.current = AimedGoal(policy, self.offsets[0])
        self.chosen: list[tuple[int, int] | None] = []
        self.flights: list[int] = []

    def landings(self, options: dict[str, Any], offsets: Array, pilot: Any = None) -> list[bool]:
        """Whether each flight of ``pilot`` (default: the policy) toward an aimed goal of ``offsets``
        (k, 3, 3) lands on the model, from the drop of ``options``: the flights side by side, one
        batched decision per control step."""
        if len(offsets) > len(self.models):
            raise ValueError(f"{len(offsets)} flights asked at once, the model has {len(self.models)} copies")
        pilot = self.policy if pilot is None else pilot
        envs = self.models[: len(offsets)]
        obs = np.stack([env.reset(options=options)[0] for env in envs])
        landed, flying, start = [False] * len(envs), list(range(len(envs))), True
        while flying:
            actions, _ = pilot.predict(aim(obs[flying], offsets[flying]), episode_start=np.full(len(flying), start))
            start, still = False, []
            for i, action in zip(flying, np.reshape(actions, (len(flying), -1))):
                obs[i], _, terminated, truncated, info = envs[i].step(action)
                if terminated or truncated:
                    landed[i] = bool(terminated and info.get("is_success", False))
                else:
                    still.append(i)
            flying = still
        return landed

    def choose(self, observation: Array) -> tuple[int, int] | None:
        """Who flies the drop of the release ``observation`` and toward which goal, ``(pilot, goal)``
        (``None``: not a release). Flown on the model in this order until one lands: the policy
        toward the goal; the policy toward every aimed-off goal (side by side); each member in turn
        toward the goal and every aimed-off goal (side by side). The first landing wins, in the
        order of :func:`aim_offsets` within a batch; where none lands, the policy toward the goal."""
        obs = np.asarray(observation, dtype=float)
        if not self.guess.is_release(obs):  # nothing to reset the model to
            self.flights.append(0)
            return None
        options = self.guess.drop_options(obs)
        every = list(range(len(self.offsets)))
        batches = [(0, every[:1]), (0, every[1:])] + [(p, every) for p in range(1, len(self.pilots))]
        flown = 0
        for pilot, goals in batches:
            landed = self.landings(options, self.offsets[goals], self.pilots[pilot])
            flown += len(goals)
            if any(landed):
                self.flights.append(flown)
                return pilot, goals[landed.index(True)]
        self.flights.append(flown)
        return 0, 0

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if episode_start is not None and bool(np.any(episode_start)):
            choice = self.choose(np.asarray(observation).reshape(-1)[: Obs.flat_goal_size])
            self.chosen.append(choice)
            pilot, goal = choice or (0, 0)
            self.current = AimedGoal(self.pilots[pilot], self.offsets[goal])
        return self.current.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
