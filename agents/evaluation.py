"""Run policies on the same drops and summarise their landings (used by ``evaluate.py`` and ``train.py``).

Drop ``i`` of an evaluation with seed ``S`` is ``env.reset(seed=S + i)``, so every policy meets
exactly the same drops. Success is the env's ``info["is_success"]`` at landing
(:func:`twinbody_gym.success.landing_success`); energies are the env's SI torque energy
``Σ τᵀτ Δt`` (N²·m²·s, the paper's Eq. 31 with K = I).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from twinbody_gym.rollout import rollout


@dataclass
class Trajectory:
    """One episode step by step, for the Fig. 3/4 view: time, torques, Euler angles and rates."""

    t: list[float] = field(default_factory=list)
    tau: list[list[float]] = field(default_factory=list)  # N·m, applied over [t, t + dt)
    q: list[list[float]] = field(default_factory=list)  # [θL1, θL2, θL3, θR1, θR2] (rad)
    q_dot: list[list[float]] = field(default_factory=list)  # rad/s

    def add_state(self, env: Any) -> None:
        """Append the time and posture of an unwrapped TwinBodyEnv."""
        q, q_dot = env.get_posture()
        self.t.append(float(env.data.time))
        self.q.append(q.tolist())
        self.q_dot.append(q_dot.tolist())


@dataclass
class EpisodeRecord:
    """The landing of one policy on one drop."""

    policy: str
    seed: int
    success: bool
    energy: float  # N²·m²·s
    orientation_error_deg: float
    max_rate: float  # rad/s, the largest body angular speed or hinge rate at landing
    landing_time: float  # s
    contact_body: str
    steps: int
    decision_time_mean_ms: float
    decision_time_max_ms: float
    decision_time_first_ms: float  # the expert plans the whole landing at the first decision
    goal_kind: str | None = None  # TwinBody-Goal-v0's kind of goal of the drop (twinbody_gym.goals)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_episode(
    env: gym.Env,
    policy: Any,
    seed: int,
    name: str = "policy",
    trajectory: Trajectory | None = None,
    options: dict[str, Any] | None = None,
) -> EpisodeRecord:
    """One drop (``env.reset(seed=seed, options=options)``) with ``policy.predict``.

    Fills ``trajectory`` if given; ``options`` replays a given drop (see the env's reset options).
    """
    base = env.unwrapped
    obs, reset_info = env.reset(seed=seed, options=options)
    if trajectory is not None:
        trajectory.add_state(base)
    times: list[float] = []
    for step in rollout(env, policy, obs=obs):
        times.append(step.decision_time)
        if trajectory is not None:  # the torque over [t, t + dt), then the state at t + dt
            tau = np.clip(np.asarray(step.action, dtype=float).reshape(2), -1, 1) * base.params.tau_max
            trajectory.tau.append(tau.tolist())
            trajectory.add_state(base)
    terminated, info = step.terminated, step.info
    landed = terminated and "orientation_error_deg" in info
    return EpisodeRecord(
        policy=name,
        seed=int(seed),
        success=bool(info.get("is_success", False)),
        energy=float(info["torque_energy_total"]),
        orientation_error_deg=float(info["orientation_error_deg"]) if landed else math.nan,
        max_rate=float(info["max_rate"]) if landed else math.nan,
        landing_time=float(info["landing_time"]) if landed else math.nan,
        contact_body=str(info.get("contact_body", "")),
        steps=len(times),
        decision_time_mean_ms=1e3 * float(np.mean(times)),
        decision_time_max_ms=1e3 * float(np.max(times)),
        decision_time_first_ms=1e3 * times[0],
        goal_kind=reset_info.get("goal_kind"),
    )


def run_policy(
    env: gym.Env, policy: Any, seeds: list[int], name: str = "policy", progress: bool = True
) -> list[EpisodeRecord]:
    """``policy`` on every drop of ``seeds``, with a progress bar."""
    bar = tqdm(seeds, desc=f"{name:>8}", unit="drop", disable=not progress, leave=False)
    records = []
    for seed in bar:
        records.append(run_episode(env, policy, seed, name))
        bar.set_postfix(success=f"{np.mean([r.success for r in records]):.2f}")
    return records


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a success rate (sound at 0 and n successes, unlike the normal one)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def _finite(values: list[float]) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    return arr[np.isfinite(arr)]


def _quantile(values: list[float], q: float) -> float | None:
    arr = _finite(values)
    return float(np.quantile(arr, q)) if arr.size else None


def summarize(records: list[EpisodeRecord], expert: list[EpisodeRecord] | None = None) -> dict[str, Any]:
    """Success rate with its 95% CI, energy (and its ratio to the expert on drops both land), errors, timing.

    ``energy_ratio_to_expert`` is ``Σ energy / Σ expert energy`` over the drops both land; ``None``
    without an expert or without a common landing.
    """
    n = len(records)
    wins = sum(r.success for r in records)
    ratio = None
    common = None
    if expert is not None:
        by_seed = {r.seed: r for r in expert}
        pairs = [(r, by_seed[r.seed]) for r in records if r.success and r.seed in by_seed and by_seed[r.seed].success]
        common = len(pairs)
        expert_energy = sum(e.energy for _, e in pairs)
        if pairs and expert_energy > 0:
            ratio = sum(r.energy for r, _ in pairs) / expert_energy
    errors = [r.orientation_error_deg for r in records]
    rates = [r.max_rate for r in records]
    steps = sum(r.steps for r in records)
    return {
        "success_rate": wins / n if n else 0.0,
        "success_ci95": list(wilson_interval(wins, n)),
        "successes": wins,
        "episodes": n,
        "energy_mean": float(np.mean([r.energy for r in records])) if n else None,
        "energy_ratio_to_expert": ratio,
        "both_landed": common,
        "orientation_error_deg_median": _quantile(errors, 0.5),
        "orientation_error_deg_p95": _quantile(errors, 0.95),
        "max_rate_median": _quantile(rates, 0.5),
        "max_rate_p95": _quantile(rates, 0.95),
        "decision_time_ms_mean": sum(r.decision_time_mean_ms * r.steps for r in records) / steps if steps else None,
        "decision_time_ms_max": max((r.decision_time_max_ms for r in records), default=None),
        "first_decision_ms_median": _quantile([r.decision_time_first_ms for r in records], 0.5),
        "first_decision_ms_p95": _quantile([r.decision_time_first_ms for r in records], 0.95),
    }
