"""DAgger with the optimal-control expert as the labeller (Ross, Gordon & Bagnell 2011).

Behaviour cloning learns the expert's actions on the expert's own states; the learner then drifts
off them and meets states it never saw (compounding error). DAgger flies the learner instead and
asks the expert what it would do at every state the learner visits:

1. round 0 flies the expert on every training drop and fits the policy to its actions (cloning);
2. round ``i > 0`` flies, on every training drop, a mixture: at each step the expert's action with
   probability ``β_i = beta_decay**i``, else the learner's (default ``beta_decay = 0``: the learner
   alone); the **label** of every visited state is the expert's action there;
3. the labelled steps join the aggregate of all rounds, each also as its mirror image
   (:mod:`twinbody_gym.symmetry`), and the policy is refitted on the whole aggregate (warm-started
   from the previous round's weights, with about as many gradient steps each round);
4. after each round the policy flies the ``eval_episodes`` validation drops (the seeds SAC is
   validated on, never trained on); the round with the most landings is ``best.pt``.

**The label** is the expert's tracking action, ``u_ref(t) - K(t) δx`` (:mod:`twinbody_gym.expert`):
the optimal torque of the drop's own plan plus the TVLQR correction of the state's deviation ``δx``
from that plan, clipped to the torque bound. The training drops are the solved drops of a plan
library, so the plan is the stored one and labelling needs no solve (a drop the library does not
hold is refused, not solved in silence). Far from the plan the linear correction saturates at the
bound and steers back towards the plan rather than re-planning from the state; every round records
how far the visited states were from the plan (``deviation`` in ``rounds.json``) so that the share
of far labels is measured, not assumed.

**The margin** (``clearance``): the expert's plans end with the R-body 1 mm above the L-body's lowest
point (the terminal set's clearance), on the boundary of what lands; a learner lands within a few
millimetres of them, on either side (0.8.0's DAgger touched R-body first on 47 of the 58 report
drops the expert landed and it did not: ``bench/landing_clearance.py``). So the labels track the training
drops' plans re-solved with a wider margin (:data:`LABEL_CLEARANCE`), each from its own stored plan,
into the run's ``library.npz``; the expert that labels has that terminal set, so it flies the stored
plans without solving. The drops that do not converge with the margin are left out of training.

**The policy** (:class:`DAggerPolicy`) is an MLP on features of the observation that are invariant
to a turn about the vertical (:func:`features`): gravity and the target's down-facing normal in the
L frame, the orientation relative to an orientation target, the rates, hinge angles and heights.
Rotating a drop about the vertical changes neither its fall nor a face target, so the network need
not learn that symmetry; the mirror symmetry it learns from the doubled data. Optional inputs: the
R-body's vertex heights (``vertex_heights``, ``TwinBody-v0``'s shipped policy) and the target's
tilt from facing down (``tilt``, the goal env's shipped policy).

A run folder holds ``config.json``, ``library.npz`` (the margin's plans), ``rounds/round_<i>.npz``
(every labelled step of round ``i``), ``rounds/model_<i>.pt``, ``rounds.json`` (per round: labels,
landings in training and validation, deviations, times) and ``best.pt``. Every finished round is on disk: an interrupted run, started
again with ``--resume``, goes on from the first unfinished round and loses no finished one; a
finished run resumed with a larger ``--rounds`` goes on to more rounds.

    python -m agents.dagger                                   # all solved drops of the shipped library
    python -m agents.dagger --drops 500 --out runs/dagger_500  # the first 500 solved drops
    python -m agents.dagger --env TwinBody-Goal-v0            # goals: the goal env's shipped library
    python -m agents.dagger --resume runs/dagger_20261216-0900              # an interrupted run
    python -m agents.dagger --resume runs/dagger_20261216-0900 --rounds 10  # more rounds
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import json
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

import twinbody_gym  # noqa: F401  (registers the env ids)
from agents.bc import BCPolicy, fit
from agents.evaluation import run_policy
from agents.shipped import PRETRAINED_DAGGER  # noqa: F401  (re-exported)
from twinbody_gym.expert import process_expert
from twinbody_gym.ids import ENV_ID, GOAL_ENV_ID
from twinbody_gym.library import LIBRARY_SEED_BASE, LibraryError, PlanLibrary, shipped_library
from twinbody_gym.library.build import build, check_clearance
from twinbody_gym.observation import Obs
from twinbody_gym.ocp import JIT_MIN_SOLVES
from twinbody_gym.parallel import map_chunks
from twinbody_gym.params import VERTEX_SIGNS, TwinBodyParams, half_sizes, plate_vertices
from twinbody_gym.rollout import episode
from twinbody_gym.seeds import VALIDATION_SEED
from twinbody_gym.symmetry import mirror_action, mirror_observation
from twinbody_gym.wrappers import make_flat

CONFIG_FILE = "config.json"
ROUNDS_FILE = "rounds.json"
BEST_FILE = "best.pt"
LABELS_LIBRARY_FILE = "library.npz"
#: The labels' R-body clearance at touchdown (m), against the expert's 1 mm: the learner lands within
#: a few millimetres of the plans it imitates, and with 1 mm it touched R-body first on 47 of the 58
#: report drops that the expert landed and it did not (0.8.0's policy; 44 of them within the
#: orientation criterion). With 4 mm the three seeds land 64.0-64.5% of the report drops (50.5-54.0%).
LABEL_CLEARANCE = 0.004
#: Orientation deviations (deg) from the label's plan that ``rounds.json`` counts labels beyond.
DEVIATION_BANDS_DEG = (5.0, 20.0, 45.0)


class DAggerError(ValueError):
    """A run that cannot be made as asked (a library that does not fit, a drop it does not hold,
    a resumed folder of another configuration): one line naming the file or the value."""


# ---------------------------------------------------------------------- the policy
#: Length of :func:`features` of ``TwinBody-v0``'s observation (of 32 entries): 29.
FEATURES = 3 + 3 + 9 + 1 + 3 + 3 + 2 + 2 + 3
#: Length of :func:`features` of ``TwinBody-Goal-v0``'s flat observation (of 35 entries): 34, the goal's hinges added.
GOAL_FEATURES = FEATURES + 1 + 2 + 2
#: Features added by ``vertex_heights``: one height per R-body vertex (:func:`vertex_heights`).
VERTEX_FEATURES = len(VERTEX_SIGNS)
#: Features added by ``tilt``: the cosine and the sine-scaled axis of the target's tilt (:func:`tilt`).
TILT_FEATURES = 4
#: The width of every layout of :func:`features`: ``(goal, vertex_heights, tilt)`` by width.
_LAYOUTS = {
    (GOAL_FEATURES if goal else FEATURES) + VERTEX_FEATURES * vertex + TILT_FEATURES * tilted: (goal, vertex, tilted)
    for goal, vertex, tilted in itertools.product((False, True), repeat=3)
}

_NOMINAL = TwinBodyParams()


def _vertex_height_map() -> th.Tensor:
    """``C`` (30, 8): the R-body's vertex heights ``h = [a ⊗ b ⊗ up, |up|] @ C`` (:func:`vertex_heights`),
    ``a = (1, cos θR1, sin θR1)``, ``b = (1, cos θR2, sin θR2)``, ``up`` the world's up in the L frame.

    A vertex ``p_k`` (from the joint, R frame) lies at ``com + R_LR p_k`` from the L-body's centre of
    mass, with Eq. (3)'s ``R_LR = Rx(θR1) Ry(θR2) = Σ a_i b_j X_i Y_j``: its height is bilinear in
    ``a ⊗ b`` and ``up``; the L-body's lowest point lies ``|up| · half_sizes`` below its centre. One
    matrix product then gives the eight heights (a decision is a few dozen small tensor operations,
    and each one counts)."""
    X = np.array([np.diag([1.0, 0, 0]), np.diag([0.0, 1, 1]), [[0, 0, 0], [0, 0, -1], [0, 1, 0]]])
    Y = np.array([np.diag([0.0, 1, 0]), np.diag([1.0, 0, 1]), [[0, 0, 1], [0, 0, 0], [-1, 0, 0]]])
    com = np.array([0.0, _NOMINAL.com_offset, 0.0])  # L's CoM to the joint (L frame), the joint to R's CoM (R frame)
    vertices = com + plate_vertices(_NOMINAL)  # (8, 3)
    C = np.einsum("imn,jnl,kl->ijmk", X, Y, vertices)
    C[0, 0] += com[:, None]  # a_0 b_0 = 1: the joint's height above the L-body's centre
    half = np.repeat(half_sizes(_NOMINAL)[:, None], len(vertices), 1)
    return th.as_tensor(np.concatenate([C.reshape(27, -1), half]), dtype=th.float32)


_VERTEX_HEIGHT_MAP = _vertex_height_map()


def vertex_heights(obs: th.Tensor) -> th.Tensor:
    """Heights (m) of the R-body's 8 vertices above the L-body's lowest point, ``(n, ≥32) -> (n, 8)``,
    of the nominal body at the observed posture (:func:`twinbody_gym.goals.face_clearance` is their
    minimum): all positive means the L-body would touch the ground first if it landed now.

    The contact rule turns on their minimum at touchdown, and a learner that lands within a few
    millimetres of its labels' plans misses mostly by the R-body touching first (``docs/results.md``);
    the network is given them instead of having to learn the geometry to a millimetre.
    """
    up = obs[:, Obs.R_L.start + 6 : Obs.R_L.start + 9]  # the world's up in the L frame, R_L's last row
    t = obs[:, Obs.theta_R]
    ab = th.stack([th.ones_like(t), th.cos(t), th.sin(t)], 2)  # (n, 2, 3): a and b
    abu = (ab[:, 0, :, None] * ab[:, 1, None, :])[..., None] * up[:, None, None, :]
    return th.cat([abu.reshape(-1, 27), up.abs()], 1) @ _VERTEX_HEIGHT_MAP.to(obs.dtype)


def tilt(obs: th.Tensor) -> th.Tensor:
    """How far the face the target puts down is from facing down, ``(n, ≥32) -> (n, 4)``: ``n_L · d_L``
    and ``n_L × d_L``, with ``n_L`` the L-body normal the target puts down (``-R_target`` last row)
    and ``d_L`` the world's down in the L frame (``-R_L`` last row).

    The cosine of the angle that the body must still turn through, and the axis of the shortest
    such turn scaled by its sine (smooth everywhere, zero when the face is down): a product of the
    two directions that an MLP would otherwise have to learn from thin data. The face goals that
    need a large turn are where the goal DAgger fits its training drops and misses new ones
    (``bench/goal_tilt.py``).
    """
    n = -obs[:, Obs.R_target][:, 6:9]
    d = -obs[:, Obs.R_L][:, 6:9]
    return th.cat([(n * d).sum(1, keepdim=True), th.linalg.cross(n, d)], 1)


def features(obs: th.Tensor, with_vertex_heights: bool = False, with_tilt: bool = False) -> th.Tensor:
    """Inputs of the policy network, ``(n, 32) -> (n, FEATURES)`` or, for the goal env's flat
    observation, ``(n, 35) -> (n, GOAL_FEATURES)`` (``VERTEX_FEATURES`` more of each
    ``with_vertex_heights``, ``TILT_FEATURES`` more ``with_tilt``), unchanged by a turn of the drop
    about the vertical (of the L-body and, for an orientation target, of the target with it):

    ``g_L`` (the world's up in the L frame, the last row of ``R_L``), ``n_L`` (the L-body normal
    that the target puts down, ``-R_target`` last row), ``R_Lᵀ R_target`` (orientation targets
    only; zeros for a face target, which is free about the vertical), the yaw-free flag, ``ω_L``,
    ``ω_R``, ``θR``, ``θ̇R``, the height, vertical speed and time to landing; from a goal's
    observation also the hinges-fixed flag, the goal's hinge angles and their distance from the
    present ones ``θR* - θR`` (zeros where the goal leaves the hinges free); ``with_vertex_heights``,
    the R-body's vertex heights above the L-body's lowest point (:func:`vertex_heights`);
    ``with_tilt``, last, the target's tilt (:func:`tilt`).
    """
    R_L = obs[:, Obs.R_L].reshape(-1, 3, 3)
    R_t = obs[:, Obs.R_target].reshape(-1, 3, 3)
    yaw_free = obs[:, Obs.yaw_free : Obs.yaw_free + 1]
    relative = (R_L.transpose(1, 2) @ R_t).reshape(-1, 9) * (1 - yaw_free)
    goal: list[th.Tensor] = []
    if obs.shape[1] >= Obs.flat_goal_size:
        fixed = obs[:, Obs.hinges_fixed : Obs.hinges_fixed + 1]
        theta_t = obs[:, Obs.theta_R_target] * fixed
        goal = [fixed, theta_t, theta_t - obs[:, Obs.theta_R] * fixed]
    return th.cat(
        [
            R_L[:, 2, :],
            -R_t[:, 2, :],
            relative,
            yaw_free,
            obs[:, Obs.omega_L],
            obs[:, Obs.omega_R],
            obs[:, Obs.theta_R],
            obs[:, Obs.theta_R_dot],
            obs[:, Obs.com_height : Obs.time_to_landing + 1],
            *goal,
            *([vertex_heights(obs)] if with_vertex_heights else []),
            *([tilt(obs)] if with_tilt else []),
        ],
        dim=1,
    )


class DAggerPolicy(BCPolicy):
    """``a = tanh(MLP((features(o) - μ) / σ))``; ``μ, σ`` are the features' statistics on round 0.

    The width of the network's input says which :func:`features` it was trained on, so files of
    every version load as they were made.
    """

    KIND = "dagger"
    LABEL = "DAgger"

    @property
    def inputs(self) -> tuple[bool, bool, bool]:
        """``(goal, vertex_heights, tilt)``: whether it flies the goal env's flat observation and
        which optional :func:`features` it reads, as the width of its input says."""
        width = self.obs_mean.shape[-1]
        if width not in _LAYOUTS:
            raise ValueError(f"a DAgger network with {width} inputs matches no layout of features()")
        return _LAYOUTS[width]

    @property
    def with_vertex_heights(self) -> bool:
        """Whether its inputs hold :func:`vertex_heights` (``DAggerConfig.vertex_heights``)."""
        return self.inputs[1]

    @property
    def with_tilt(self) -> bool:
        """Whether its inputs end with :func:`tilt` (``DAggerConfig.tilt``)."""
        return self.inputs[2]

    @property
    def obs_size(self) -> int:
        """The observation it flies: the goal env's flat one (35) if it was trained there, else 32."""
        return Obs.flat_goal_size if self.inputs[0] else Obs.size

    def features(self, obs: th.Tensor) -> th.Tensor:
        """Its network's inputs (:func:`features`) of a batch of observations."""
        _, with_vertex_heights, with_tilt = self.inputs
        return features(obs, with_vertex_heights, with_tilt)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return th.tanh(self.net((self.features(obs) - self.obs_mean) / self.obs_std))


# ---------------------------------------------------------------------- configuration
@dataclass
class DAggerConfig:
    """A DAgger run: the training drops, the rounds, the network and its fit."""

    env_id: str = ENV_ID
    #: The plan library whose solved drops are the training drops ("default": the shipped one).
    library: str = "default"
    #: How many of its solved drops (lowest seeds first); ``None``: all of them.
    drops: int | None = None
    #: The labels' plans re-solved with this R-body clearance (m) at touchdown, from the library's
    #: own plans (:class:`twinbody_gym.library.build.BuildSolver`), into the run's ``library.npz``;
    #: the training drops are those solved with it. ``None``: the library's plans as they are.
    #: ``"auto"``: :data:`LABEL_CLEARANCE` for a face target's env, ``None`` for the goal env.
    clearance: float | str | None = "auto"
    #: Rounds, round 0 (the expert flies: cloning) included.
    rounds: int = 6
    #: β_i = beta_decay**i: the chance that the expert's action is flown at a step of round i.
    beta_decay: float = 0.0
    #: Standard deviation (units of ``tau_max``) of Gaussian noise added to every flown action,
    #: the expert's and the learner's, in every round (DART, Laskey et al. 2017): the flights then
    #: visit a tube around the paths they would fly, and each visited state is labelled as before
    #: (the label carries no noise). 0: none (the default, as the goal env's shipped policy was
    #: trained); ``TwinBody-v0``'s shipped members: 0.1 with ``beta_decay=1``, ``rounds=2`` and
    #: ``vertex_heights`` (docs/training.md).
    action_noise: float = 0.0
    #: Every labelled step also as its mirror image.
    mirror: bool = True
    hidden: list[int] = field(default_factory=lambda: [512, 512, 512])
    #: The R-body's vertex heights above the L-body's lowest point among the network's inputs
    #: (:func:`vertex_heights`).
    vertex_heights: bool = False
    #: The target's tilt from facing down among the network's inputs (:func:`tilt`).
    tilt: bool = False
    #: Epochs of the round-0 fit; round i makes ``max(1, round(epochs / (i + 1)))`` passes over its
    #: i + 1 rounds of data, about the same work each round. Learning rate cosine from lr to lr_final.
    #: 40 since 0.8.0: over three seeds 52.0% of the report drops against 48.3% with 20
    #: (``bench/results/dagger_seeds.json``, ``dagger_seeds_epochs20.json``).
    epochs: int = 40
    batch_size: int = 512
    lr: float = 1e-3
    lr_final: float = 1e-4
    seed: int = 0
    #: Validation drops (seeds eval_seed + i): the round kept as best is chosen on them.
    eval_episodes: int = 100
    eval_seed: int = VALIDATION_SEED
    #: Processes flying the rollouts (None: one per core, at most 8); results do not depend on it.
    workers: int | None = None
    torch_threads: int = 1

    def __post_init__(self) -> None:
        if self.clearance == "auto":
            self.clearance = None if self.env_id == GOAL_ENV_ID else LABEL_CLEARANCE
        if self.clearance is not None:
            try:
                check_clearance(self.clearance)
            except ValueError as err:
                raise DAggerError(f"{err} (or None: the library's own plans)") from None
        for name in ("rounds", "epochs", "batch_size", "eval_episodes", "torch_threads"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise DAggerError(f"{name} must be a positive integer, got {value!r}")
        if self.drops is not None and (not isinstance(self.drops, int) or self.drops < 1):
            raise DAggerError(f"drops must be a positive integer or None (all), got {self.drops!r}")
        if not 0 <= self.beta_decay <= 1:
            raise DAggerError(f"beta_decay must be in [0, 1], got {self.beta_decay!r}")
        if not (isinstance(self.action_noise, int | float) and 0 <= self.action_noise <= 1):
            raise DAggerError(f"action_noise must be in [0, 1] (units of tau_max), got {self.action_noise!r}")
        if not self.hidden or not all(isinstance(h, int) and h > 0 for h in self.hidden):
            raise DAggerError(f"hidden must be positive layer sizes, got {self.hidden!r}")
        if not (0 < self.lr_final <= self.lr):
            raise DAggerError(f"need 0 < lr_final <= lr, got lr={self.lr!r}, lr_final={self.lr_final!r}")

    def beta(self, round_: int) -> float:
        return 1.0 if round_ == 0 else float(self.beta_decay**round_)

    def library_path(self) -> Path:
        """The library file: ``"default"`` is the one shipped for the env."""
        return shipped_library(self.env_id) if self.library == "default" else Path(self.library)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def same_run(self, other: DAggerConfig) -> bool:
        """Equal but for how the work is spread (workers, threads), which changes no result."""
        ignore = ("workers", "torch_threads")
        a, b = self.to_dict(), other.to_dict()
        return all(a[k] == b[k] for k in a if k not in ignore)

    def write(self, path: Path) -> None:
        path.write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DAggerConfig:
        """A configuration as :meth:`to_dict` wrote it; one of 0.10.0 or before has no ``clearance``:
        its labels tracked the library's own plans; one of 0.13.0 or before no ``action_noise``: its
        flights had none; one of 0.16.0 or before no ``vertex_heights`` and one of 0.20.0 or before no
        ``tilt``: its network had neither."""
        return cls(**{"clearance": None, "action_noise": 0.0, "vertex_heights": False, "tilt": False, **values})

    @classmethod
    def read(cls, path: Path) -> DAggerConfig:
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError, TypeError) as err:
            raise DAggerError(f"cannot read the run configuration {path}: {err}") from None


def training_seeds(config: DAggerConfig) -> list[int]:
    """The training drops: the solved drops of the config's library, lowest seeds first, checked
    against the env (:class:`DAggerError` naming the file and the mismatch)."""
    path = config.library_path()
    try:
        solved = PlanLibrary.for_env(path, make_flat(config.env_id)).solved_seeds()
    except LibraryError as err:
        raise DAggerError(str(err)) from None
    if config.drops is not None and config.drops > len(solved):
        raise DAggerError(f"drops={config.drops} asked for, but {path} holds only {len(solved)} solved drops")
    return solved[: config.drops]


# ---------------------------------------------------------------------- rollouts and labels
_LEARNERS: dict[str, DAggerPolicy] = {}


def fly(
    env_id: str,
    library: str,
    model: str | None,
    beta: float,
    rng_key: tuple[int, int],
    seeds: list[int],
    noise: float = 0.0,
) -> list[dict[str, Any]]:
    """Fly the drops ``seeds`` (in a worker process): per drop its visited observations, the
    expert's label at each, who flew each step, the deviation from the plan and the landing; every
    flown action with Gaussian noise of standard deviation ``noise`` (``DAggerConfig.action_noise``)."""
    th.set_num_threads(1)
    env = make_flat(env_id)
    expert = process_expert(env, jit=False, library=library)  # the library's terminal set: its stored plans
    learner = None
    if model is not None:
        key = f"{model}@{Path(model).stat().st_mtime_ns}"
        if key not in _LEARNERS:
            _LEARNERS.clear()  # one round's model at a time
            _LEARNERS[key] = DAggerPolicy.load(model)
        learner = _LEARNERS[key]
    out = []
    for seed in seeds:
        rng = np.random.default_rng([*rng_key, seed])  # (run seed, round, drop): the same whatever the workers
        flier = _Mixture(expert, learner, beta, rng, f"drop {seed} is not stored in {library}", noise)
        last = episode(env, flier, seed)[-1]
        out.append({**{k: np.asarray(v) for k, v in flier.steps.items()}, "success": bool(last.info["is_success"])})
    return out


class _Mixture:
    """What flies a drop in a round: the expert with probability ``beta`` at each step, else the
    learner, plus Gaussian noise of standard deviation ``noise`` (clipped to the torque bound); it
    records the expert's label at every visited state (and the plan deviation)."""

    def __init__(
        self,
        expert: Any,
        learner: DAggerPolicy | None,
        beta: float,
        rng: np.random.Generator,
        what: str,
        noise: float = 0.0,
    ) -> None:
        self.expert, self.learner, self.beta, self.rng, self.what = expert, learner, beta, rng, what
        self.noise = noise
        self.steps: dict[str, list] = {"obs": [], "label": [], "by_expert": [], "deviation": []}

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        label, _ = self.expert.predict(obs, episode_start=episode_start)
        if episode_start[0] and self.expert.plans[0].solution.iterations > 0:
            raise DAggerError(f"{self.what}: its label would need a solve")
        by_expert = self.learner is None or self.rng.random() < self.beta
        action = label if by_expert else self.learner.predict(obs)[0]
        if self.noise:
            action = np.clip(action + self.rng.normal(0.0, self.noise, np.shape(action)), -1.0, 1.0).astype(np.float32)
        dx = self.expert.deviation[0]
        for key, value in zip(self.steps, (obs, label, by_expert, np.full(10, np.nan) if dx is None else dx)):
            self.steps[key].append(value)
        return action, state


def deviation_summary(deviation: np.ndarray) -> dict[str, Any]:
    """How far the labelled states were from the plans their labels track."""
    tracking = np.all(np.isfinite(deviation), axis=1)
    d = deviation[tracking]
    angle = np.degrees(np.linalg.norm(d[:, 0:3], axis=1))
    hinge = np.degrees(np.abs(d[:, 3:5]).max(axis=1))
    return {
        "labels": len(deviation),
        "holding": float(1 - tracking.mean()),  # past the plan's horizon: the rate regulator's labels
        "orientation_deg_median": float(np.median(angle)) if len(d) else None,
        "orientation_deg_p95": float(np.quantile(angle, 0.95)) if len(d) else None,
        "hinge_deg_median": float(np.median(hinge)) if len(d) else None,
        "beyond_deg": {f"{b:g}": float((angle > b).mean()) if len(d) else None for b in DEVIATION_BANDS_DEG},
    }


# ---------------------------------------------------------------------- the run
class DAggerRun:
    """One run folder: its rounds on disk, the next one flown, labelled and fitted."""

    def __init__(self, config: DAggerConfig, run_dir: Path, progress: bool = True) -> None:
        self.config, self.dir, self.progress = config, Path(run_dir), progress
        self.seeds = training_seeds(config)
        saved = self.dir / CONFIG_FILE
        if saved.exists():
            # More rounds may be asked of a run (its finished rounds stay as they are), nothing else;
            # asked for fewer than it has, it does no more.
            previous = DAggerConfig.read(saved)
            if not dataclasses.replace(previous, rounds=config.rounds).same_run(config):
                raise DAggerError(f"{self.dir} was started with another configuration ({saved})")
            config = dataclasses.replace(config, rounds=max(config.rounds, previous.rounds))
            self.config = config
        else:
            self.dir.mkdir(parents=True, exist_ok=True)
        config.write(saved)
        (self.dir / "rounds").mkdir(exist_ok=True)
        log = self.dir / ROUNDS_FILE
        self.log: list[dict[str, Any]] = json.loads(log.read_text()) if log.exists() else []
        #: The library whose plans the labels track: the config's, or its re-solve with the margin.
        self.library = config.library_path()
        if config.clearance is not None:
            self.library = self.dir / LABELS_LIBRARY_FILE
            solved = set(self._build_labels_library().solved_seeds())
            self.seeds = [s for s in self.seeds if s in solved]

    def _build_labels_library(self) -> PlanLibrary:
        """The run's library of the training drops re-solved with the margin, at :attr:`library`
        (built once, resumable: an interrupted build goes on where it stopped)."""
        cfg = self.config
        try:
            return build(
                self.library, self.seeds[-1] - LIBRARY_SEED_BASE + 1, cfg.env_id, workers=cfg.workers,
                progress=self.progress, clearance=cfg.clearance, warm_from=cfg.library_path(),
                jit=len(self.seeds) >= JIT_MIN_SOLVES,
            )  # fmt: skip
        except LibraryError as err:
            raise DAggerError(str(err)) from None

    def round_file(self, i: int) -> Path:
        return self.dir / "rounds" / f"round_{i}.npz"

    def model_file(self, i: int) -> Path:
        return self.dir / "rounds" / f"model_{i}.pt"

    def done(self) -> int:
        """Finished rounds (labelled, fitted, validated)."""
        return len(self.log)

    def run(self) -> DAggerPolicy:
        """Every round still to do; returns the best policy by validation landings."""
        th.set_num_threads(self.config.torch_threads)
        for i in range(self.done(), self.config.rounds):
            self.round(i)
        return self.best()

    def best_round(self) -> int:
        """The finished round whose policy landed most validation drops (the later one of a tie:
        it was fitted on more data)."""
        scores = [r["validation_success"] for r in self.log]
        return len(scores) - 1 - int(np.argmax(scores[::-1]))

    def best(self) -> DAggerPolicy:
        return DAggerPolicy.load(self.dir / BEST_FILE)

    def round(self, i: int) -> None:
        cfg = self.config
        started = time.time()
        if not self.round_file(i).exists():  # flown, not yet fitted: reuse the labels
            model = None if i == 0 else str(self.model_file(i - 1))
            work = functools.partial(
                fly, cfg.env_id, str(self.library), model, cfg.beta(i), (cfg.seed, i), noise=cfg.action_noise
            )
            flights = map_chunks(work, self.seeds, cfg.workers, chunk=25, desc=f"round {i} flights", progress=self.progress)
            arrays = {k: np.concatenate([f[k] for f in flights]) for k in ("obs", "label", "by_expert", "deviation")}
            arrays["success"] = np.array([f["success"] for f in flights])
            arrays["seed"] = np.array(self.seeds)
            tmp = self.round_file(i).with_suffix(".tmp.npz")
            np.savez_compressed(tmp, **arrays)
            tmp.replace(self.round_file(i))
        flown = time.time() - started
        with np.load(self.round_file(i)) as saved:
            success, deviation, by_expert = saved["success"], saved["deviation"], saved["by_expert"]
        policy, losses = self.fit(i)
        fitted = time.time() - started - flown
        validation = run_policy(make_flat(cfg.env_id), policy, self.validation_seeds(), f"round {i}", self.progress)
        val_success = float(np.mean([r.success for r in validation]))
        record = {
            "round": i,
            "beta": cfg.beta(i),
            "drops": len(self.seeds),
            "new_labels": len(deviation),
            "aggregate": int(sum(r["new_labels"] for r in self.log) + len(deviation)) * (2 if cfg.mirror else 1),
            "expert_steps": float(np.mean(by_expert)),
            "training_success": float(np.mean(success)),  # of the flights that made this round's labels
            "validation_success": val_success,
            "deviation": deviation_summary(deviation),
            "final_loss": losses[-1],
            "flight_seconds": flown,
            "fit_seconds": fitted,
            "seconds": time.time() - started,
        }
        policy.meta["dagger"] = {"round": i, "validation_success": val_success, "config": cfg.to_dict()}
        policy.save(self.model_file(i))
        self.log.append(record)
        if self.best_round() == i:
            shutil.copyfile(self.model_file(i), self.dir / BEST_FILE)
        tmp = self.dir / (ROUNDS_FILE + ".tmp")
        tmp.write_text(json.dumps(self.log, indent=1) + "\n")
        tmp.replace(self.dir / ROUNDS_FILE)
        print(
            f"round {i}: {record['new_labels']} labels (aggregate {record['aggregate']}), training flights "
            f"landed {record['training_success']:.1%}, validation {val_success:.1%}, {record['seconds']:.0f} s",
            flush=True,
        )

    def validation_seeds(self) -> list[int]:
        return [self.config.eval_seed + k for k in range(self.config.eval_episodes)]

    def passes(self, i: int) -> int:
        """Epochs of round ``i``'s fit over the aggregate of rounds 0..i."""
        return max(1, round(self.config.epochs / (i + 1)))

    def aggregate(self, i: int) -> tuple[th.Tensor, th.Tensor]:
        """The observations and labels of rounds 0..i (and their mirror images): what round i fits."""
        obs, labels = [], []
        for j in range(i + 1):
            with np.load(self.round_file(j)) as saved:
                obs.append(saved["obs"])
                labels.append(saved["label"])
        x, y = np.concatenate(obs), np.concatenate(labels).astype(np.float32)
        if self.config.mirror:
            x, y = np.concatenate([x, mirror_observation(x)]), np.concatenate([y, mirror_action(y)])
        return th.as_tensor(x, dtype=th.float32), th.as_tensor(y)

    def fit(self, i: int) -> tuple[DAggerPolicy, list[float]]:
        """Refit on rounds 0..i (and their mirror images), warm-started from round i - 1."""
        cfg = self.config
        x_t, y_t = self.aggregate(i)
        if i == 0:
            f = features(x_t, cfg.vertex_heights, cfg.tilt).numpy()
            meta = {"env_id": cfg.env_id, "library": cfg.library, "drops": len(self.seeds)}
            th.manual_seed(cfg.seed)  # the initial weights
            policy = DAggerPolicy(f.mean(0), np.maximum(f.std(0), 1e-3), cfg.hidden, meta)
        else:
            policy = DAggerPolicy.load(self.model_file(i - 1))
        rng = np.random.default_rng([cfg.seed, i])
        losses = fit(
            policy, x_t, y_t, self.passes(i), cfg.batch_size, cfg.lr, rng,
            lr_final=cfg.lr_final, progress=self.progress, desc=f"round {i} fit",
        )  # fmt: skip
        return policy.eval(), losses


# ---------------------------------------------------------------------- command line
#: The optional inputs of :func:`features`, as ``DAggerConfig`` fields and command-line flags.
INPUT_FLAGS = ("vertex_heights", "tilt")


def add_input_arguments(parser: argparse.ArgumentParser) -> None:
    """``--vertex-heights`` and ``--tilt`` (:data:`INPUT_FLAGS`), for every command that configures a run."""
    parser.add_argument(
        "--vertex-heights", action="store_true", help="the R-body's vertex heights among the network's inputs"
    )
    parser.add_argument("--tilt", action="store_true", help="the target's tilt from facing down among the inputs")


def parse_hidden(text: str) -> list[int]:
    """``--hidden``'s layer sizes from ``"512,512,512"`` (their sign is :class:`DAggerConfig`'s check)."""
    try:
        return [int(h) for h in text.split(",")]
    except ValueError:
        raise DAggerError(f"--hidden must be comma-separated integers, got {text!r}") from None


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    defaults = DAggerConfig()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", dest="env_id", default=None, help=f"env id (default {defaults.env_id}; {GOAL_ENV_ID} for goals)")
    parser.add_argument("--library", default=None, help="plan library of the training drops (default: the env's shipped one)")
    parser.add_argument("--drops", type=int, default=None, help="solved library drops to train on (default: all)")
    parser.add_argument(
        "--rounds", type=int, default=None, help=f"rounds, cloning included (default {defaults.rounds})"
    )
    parser.add_argument("--epochs", type=int, default=None, help=f"epochs per round (default {defaults.epochs})")
    parser.add_argument("--hidden", default=None, help="hidden layer sizes, comma-separated (default 512,512,512)")
    parser.add_argument("--beta-decay", type=float, default=None, help="β_i = BETA_DECAY**i (default 0)")
    parser.add_argument(
        "--action-noise", type=float, default=None, metavar="STD",
        help=f"Gaussian noise on every flown action, units of tau_max (DART; default {defaults.action_noise:g})",
    )  # fmt: skip
    parser.add_argument(
        "--clearance", type=float, default=None, metavar="M",
        help=f"the labels' R-body clearance at touchdown in metres (default {LABEL_CLEARANCE} for a face target)",
    )  # fmt: skip
    parser.add_argument("--no-clearance", action="store_true", help="the library's plans as they are (1 mm)")
    parser.add_argument("--no-mirror", action="store_true", help="do not add the mirror images")
    add_input_arguments(parser)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--workers", type=int, default=None, help="rollout processes (default: one per core)")
    parser.add_argument("--torch-threads", type=int, default=None, help="threads of the fits (default 1)")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default: runs/dagger_<env>_<time>)")
    parser.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR", help="go on with a run folder")
    parser.add_argument("--no-progress", dest="progress", action="store_false")
    return parser.parse_args(argv)


def config_from_args(args: argparse.Namespace) -> DAggerConfig:
    values: dict[str, Any] = {}
    names = ("env_id", "library", "drops", "rounds", "epochs", "beta_decay", "action_noise", "seed", "workers", "torch_threads")
    for name in names:
        if getattr(args, name) is not None:
            values[name] = getattr(args, name)
    if args.hidden is not None:
        values["hidden"] = parse_hidden(args.hidden)
    if args.no_mirror:
        values["mirror"] = False
    for flag in INPUT_FLAGS:
        if getattr(args, flag):
            values[flag] = True
    if args.no_clearance or args.clearance is not None:
        values["clearance"] = None if args.no_clearance else args.clearance
    return DAggerConfig(**values)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if args.resume is not None:
            if not (args.resume / CONFIG_FILE).is_file():
                raise DAggerError(f"{args.resume} is not a DAgger run folder (no {CONFIG_FILE})")
            config, run_dir = DAggerConfig.read(args.resume / CONFIG_FILE), args.resume
            if args.rounds is not None:  # go on to more rounds
                config = dataclasses.replace(config, rounds=args.rounds)
            for name in ("workers", "torch_threads"):  # how the work is spread may change; no result does
                if getattr(args, name) is not None:
                    config = dataclasses.replace(config, **{name: getattr(args, name)})
        else:
            config = config_from_args(args)
            stamp = time.strftime("%Y%m%d-%H%M%S")
            run_dir = args.out or Path("runs") / f"dagger_{config.env_id}_{stamp}"
            if (run_dir / CONFIG_FILE).exists():
                raise DAggerError(f"{run_dir} holds a run already; continue it with --resume {run_dir}")
        run = DAggerRun(config, run_dir, progress=args.progress)
        print(f"DAgger: {len(run.seeds)} training drops, rounds {run.done()}..{config.rounds - 1} -> {run_dir}")
        try:
            run.run()
        except KeyboardInterrupt:
            print(f"\ninterrupted after {run.done()} finished rounds; go on with: "
                  f"python -m agents.dagger --resume {run_dir}", file=sys.stderr)  # fmt: skip
            return 130
    except DAggerError as err:
        print(f"dagger: error: {err}", file=sys.stderr)
        return 2
    best = run.log[run.best_round()]
    print(
        f"best round {best['round']}: {best['validation_success']:.1%} of the validation drops -> {run_dir / BEST_FILE}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
