"""SAC for the twin-body landing task: every hyperparameter in one place.

:class:`SACConfig` is the single source of truth for a training run: ``train.py`` builds the env
and the model from it and writes it as ``config.json`` beside the model, so a run can be read,
repeated and resumed from its folder alone. The defaults are the configuration the shipped
policy was trained with (docs/training.md says how they were chosen and what they reach).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import twinbody_gym  # registers the env ids
from agents.shipped import PRETRAINED_MODEL  # noqa: F401  (re-exported)
from twinbody_gym import posture
from twinbody_gym.dynamics import TwinBodyDynamics
from twinbody_gym.ids import ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.ocp.problem import CLEARANCE
from twinbody_gym.seeds import DEMO_SOLVE_SEED, VALIDATION_SEED

CONFIG_FILE = "config.json"
ALGOS = ("sac", "tqc", "crossq")
#: The env keywords a run may set: the reward's weights and the control frequency, which leave the
#: physics, the drops and the success criterion as they are (so success rates stay comparable with
#: the expert's).
TRAINING_ENV_KWARGS = ("energy_weight", "orientation_weight", "velocity_weight", "control_frequency")


@dataclass
class SACConfig:
    """A SAC run on a twinbody_gym env (stable-baselines3 names and units).

    ``env_kwargs`` go to ``gymnasium.make``; they change the reward's weights and the control rate
    only, never the drop distribution or the success criterion, so success rates stay comparable
    with the expert's.
    """

    env_id: str = ENV_ID
    # The landing dominates the return: at the env's default weights (1/rad, 0.1 s/rad) full torque
    # through a whole fall costs as much as 1 rad of error, and SAC learned to stay still.
    env_kwargs: dict[str, Any] = field(default_factory=lambda: {"orientation_weight": 10.0, "velocity_weight": 1.0})
    # 60,000 steps: 24.4 min a run from start to end, demonstrations included (three runs at once on
    # the 2 cores); the residual holds its prior through them and does not improve on it (docs/training.md).
    total_timesteps: int = 60_000
    seed: int = 0
    n_envs: int = 1
    learning_rate: float = 3e-4
    buffer_size: int = 200_000  # every transition of the default run (a checkpointed buffer is ~110 MB)
    learning_starts: int = 5_000
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.99
    # n-step returns carry the landing reward back faster than one-step TD (SB3's NStepReplayBuffer).
    n_steps: int = 1
    train_freq: int = 1
    # Two updates per env step, with critic_layer_norm: the ablation's best (bench/sac_ablation.py).
    gradient_steps: int = 2
    ent_coef: str | float = "auto"
    # 128-128: a gradient update costs 6.1 ms on one core against 10.8 ms at 256-256
    # (bench/sac_speed.py); most of the rest is SB3's per-update overhead, not arithmetic.
    net_arch: list[int] = field(default_factory=lambda: [128, 128])
    # Training-only reward terms (TrainingReward below); the env's own reward stays as documented.
    shaping_weight: float = 10.0
    success_bonus: float = 20.0
    contact_penalty: float = 10.0
    # Expert landings put in the replay buffer before learning starts (agents/demonstrations.py):
    # the solved drops among the plan library's first demo_drops (default: the whole shipped
    # library), flown from their stored plans; or, with demo_solve, demo_drops new drops solved.
    demo_drops: int = 3000
    demo_library: str = "default"
    demo_solve: bool = False
    demo_seed: int = DEMO_SOLVE_SEED
    # Share of every batch drawn from the demonstrations (RLPD's symmetric sampling); 0: they are
    # ordinary replay-buffer entries that the online data outnumbers.
    demo_fraction: float = 0.5
    # Periodic evaluation on fixed drops (seeds eval_seed, eval_seed + 1, ...), never seen in training.
    eval_freq: int = 10_000
    eval_episodes: int = 100
    eval_seed: int = VALIDATION_SEED
    checkpoint_freq: int = 10_000
    # Off-policy algorithm: "sac" (stable-baselines3), or sb3-contrib's "tqc" or "crossq".
    algo: str = "sac"
    # LayerNorm after every hidden layer of the critics (RLPD, Ball et al. 2023): keeps the Q
    # values bounded on actions the demonstrations never took, so more updates per step pay.
    critic_layer_norm: bool = True
    # Networks see the observation without its yaw for face targets (agents.models.YawInvariantExtractor).
    yaw_invariant: bool = False
    # Epochs of behaviour cloning of the actor on the demonstrations before the first RL update.
    bc_epochs: int = 0
    # Potential-based shaping on the R-body's clearance below the L-body (TrainingReward).
    clearance_weight: float = 0.0
    # Torch threads of the training process (on two cores, one thread per run is fastest).
    torch_threads: int = 1
    # SAC's action as a residual on a frozen imitation policy (agents.residual): "dagger" (the
    # shipped DAgger policy) or the path of a BC or DAgger .pt file; None: SAC flies alone (the
    # default until 0.12.0; bench/sac_ablation.py's residual arms chose this one).
    residual_of: str | None = "dagger"
    # SHA-256 of residual_of's file, recorded by train.py when the run starts: the run's model is
    # flown only on the prior it was trained on.
    residual_of_sha256: str | None = None
    # How far (in units of tau_max) the residual may move the imitation policy's action.
    # 0.1: at 0.3 the validation landings fell from the prior's 69% to 52-55% in 40,000 steps.
    residual_scale: float = 0.1
    # The next three apply to residual runs only (residual_of set).
    # The actor starts exactly at the prior (its mean layer zeroed) with this log
    # standard deviation before the tanh; None keeps SB3's initialisation (std about 1, so the
    # residual's exploration is about ±scale at every step and the mean starts off zero).
    residual_log_std: float | None = -2.0
    # Env steps after learning_starts during which the actor is frozen and only the critics (and the
    # entropy coefficient) learn: the actor then follows the gradient of a critic that knows the
    # prior's values instead of an untrained one (agents.callbacks.ActorWarmup).
    actor_warmup: int = 10_000
    # The training reward takes residual_cost · |a_RL|² at every step (a pull towards
    # the prior, as a KL term to it would: the critics learn what leaving the prior costs, so the
    # actor leaves it only where the landing pays; agents.residual.ResidualCost).
    residual_cost: float = 0.5
    # The actions are wanted torques, commanded through the motors' lag by the env's data sheet
    # (agents.lead.LeadAction; flown led, agents.lead.MotorLead): the agent learns what the lead
    # leaves, not the lag. No effect on an env whose motors act at once. On TwinBody-Robust-v0 two
    # seeds land what the default run led after training lands (docs/results.md, 0.32.0).
    lead_motors: bool = False

    def __post_init__(self) -> None:
        for name in (
            "total_timesteps",
            "n_envs",
            "n_steps",
            "batch_size",
            "eval_freq",
            "eval_episodes",
            "checkpoint_freq",
        ):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.bc_epochs < 0 or self.torch_threads < 1:
            raise ValueError(
                f"bc_epochs must be >= 0 and torch_threads >= 1, got {self.bc_epochs!r}, {self.torch_threads!r}"
            )
        if self.critic_layer_norm and self.algo != "sac":
            raise ValueError(
                f"critic_layer_norm is for algo 'sac' (TQC and CrossQ have critics of their own), got "
                f"{self.algo!r}: set critic_layer_norm=False"
            )
        if self.demo_drops < 0:
            raise ValueError(f"demo_drops must be >= 0, got {self.demo_drops!r}")
        for name in ("shaping_weight", "success_bonus", "contact_penalty", "clearance_weight"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not 0 <= self.demo_fraction < 1:
            raise ValueError(f"demo_fraction must be in [0, 1), got {self.demo_fraction!r}")
        if self.demo_fraction and self.n_steps > 1:
            raise ValueError("demo_fraction > 0 and n_steps > 1 cannot be combined (SB3 has one buffer class per run)")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        unknown = sorted(set(self.env_kwargs) - set(TRAINING_ENV_KWARGS))
        if unknown:
            raise ValueError(
                f"env_kwargs may set the reward's weights and the control frequency only "
                f"({', '.join(TRAINING_ENV_KWARGS)}), got {unknown}: "
                "physics or drops changed there would train and evaluate on different problems"
            )
        if not (isinstance(self.residual_scale, int | float) and 0 < self.residual_scale <= 2):
            raise ValueError(f"residual_scale must be in (0, 2], got {self.residual_scale!r}")
        if not isinstance(self.lead_motors, bool):
            raise ValueError(f"lead_motors must be True or False, got {self.lead_motors!r}")
        if self.lead_motors and self.demo_solve:
            # The solving expert leads the lag itself: its commands are not the wanted torques.
            raise ValueError("lead_motors cannot be combined with demo_solve (the expert's commands already lead the lag)")
        if not isinstance(self.actor_warmup, int | np.integer) or self.actor_warmup < 0:
            raise ValueError(f"actor_warmup must be an integer >= 0, got {self.actor_warmup!r}")
        if not (isinstance(self.residual_cost, int | float) and 0 <= self.residual_cost < np.inf):
            raise ValueError(f"residual_cost must be finite and >= 0, got {self.residual_cost!r}")
        if self.residual_log_std is not None and not (
            isinstance(self.residual_log_std, int | float) and -20 <= self.residual_log_std <= 2
        ):
            raise ValueError(f"residual_log_std must be in [-20, 2] (SB3's clip), got {self.residual_log_std!r}")
        if self.env_id not in twinbody_gym.ENV_IDS:
            raise ValueError(f"unknown env id {self.env_id!r}; train.py knows {', '.join(twinbody_gym.ENV_IDS)}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SACConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown SACConfig fields {unknown}")
        return cls(**values)

    def save(self, directory: str | Path) -> Path:
        path = Path(directory) / CONFIG_FILE
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def read(cls, path: str | Path) -> SACConfig:
        """A configuration from a JSON file (``config.json`` of a run). Fields it lacks take their
        dataclass defaults, but for :data:`ABSENT_MEANS_OFF`'s: a file without ``residual_of`` is
        a run of SAC alone, as every run was before 0.13.0."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"config file not found: {path}")
        try:
            values = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"config file {path} is not JSON: {err}") from None
        # A field the file lacks did not exist when its run was made: that run trained without it.
        return cls.from_dict({**ABSENT_MEANS_OFF, **values})

    @classmethod
    def load(cls, directory: str | Path) -> SACConfig:
        """The configuration of the run in ``directory``."""
        return cls.read(Path(directory) / CONFIG_FILE)

    def sac_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.SAC`` (besides policy, env, seed, logging)."""
        return {
            "learning_rate": self.learning_rate,
            "buffer_size": self.buffer_size,
            "learning_starts": self.learning_starts,
            "batch_size": self.batch_size,
            "tau": self.tau,
            "gamma": self.gamma,
            "n_steps": self.n_steps,
            "train_freq": self.train_freq,
            "gradient_steps": self.gradient_steps,
            "ent_coef": self.ent_coef,
            "policy_kwargs": {"net_arch": list(self.net_arch)},
        }


#: Fields a stored configuration may lack, and what their absence means (the release that added
#: them changed the defaults, not the runs made before it).
ABSENT_MEANS_OFF: dict[str, Any] = {"residual_of": None, "residual_log_std": None, "actor_warmup": 0, "residual_cost": 0.0}


class TrainingReward(gym.Wrapper):
    r"""The env's reward plus potential-based shaping and a success bonus, for training only.

    ``r' = r + Φ(s) - γ Φ(s')`` with the potential ``Φ = w e + w_c d``: ``e`` the L-body's current
    orientation error to the target (rad) and ``d`` the R-body's clearance shortfall (cm below
    :data:`CLEARANCE_MARGIN` above the L-body's lowest point, world frame; face targets only), and
    ``Φ(s') = 0`` after landing. Ng et al.'s (1999) potential-based shaping gives a dense signal
    while leaving the optimal policy of the env's return unchanged (the terms telescope to
    ``Φ(s_0)``, a constant of the drop). On landing, ``success_bonus`` is added to a success and
    ``contact_penalty`` taken from a first contact off the target face (R-body first, or another
    face of L): the env's reward holds the rate bound only weakly and the face-contact rule not at all.
    """

    def __init__(
        self,
        env: gym.Env,
        shaping_weight: float,
        success_bonus: float,
        gamma: float,
        contact_penalty: float = 0.0,
        clearance_weight: float = 0.0,
    ) -> None:
        super().__init__(env)
        self.shaping_weight = shaping_weight
        self.success_bonus = success_bonus
        self.contact_penalty = contact_penalty
        self.clearance_weight = clearance_weight
        self.gamma = gamma
        self._potential = 0.0
        base = env.unwrapped
        self._clearance = (
            TwinBodyDynamics(base.params).clearance if clearance_weight and base.default_target.yaw_free else None
        )

    @property
    def potential(self) -> float:
        """Φ of the current state (0 once landed)."""
        return self._potential

    def _phi(self, obs: np.ndarray) -> float:
        R_L = obs[Obs.R_L].reshape(3, 3)
        phi = self.shaping_weight * float(self.env.unwrapped.target.orientation_error(R_L))
        if self._clearance is not None:
            heights = np.asarray(self._clearance(posture.matrix_to_quat(R_L), obs[Obs.theta_R], 0.0))
            phi += self.clearance_weight * max(CLEARANCE_MARGIN - float(heights.min()), 0.0) / CLEARANCE_SCALE
        return phi

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._potential = self._phi(obs)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        potential = 0.0 if terminated else self._phi(obs)
        reward += self._potential - self.gamma * potential
        self._potential = potential
        if terminated:
            if info.get("is_success"):
                reward += self.success_bonus
            if info["first_contact_on_face"] is False:
                reward -= self.contact_penalty
        return obs, reward, terminated, truncated, info


#: The clearance the shaping asks of the R-body (m): the expert's margin (its terminal set's) and
#: as much again.
CLEARANCE_MARGIN = 2 * CLEARANCE
#: The shaping's unit of clearance shortfall (m): a centimetre.
CLEARANCE_SCALE = 0.01


def make_env(config: SACConfig, residual: bool = True) -> gym.Env:
    """The env a run's model acts in: ``gym.make(env_id, **env_kwargs)``, behind
    :class:`agents.residual.ResidualAction` if the run is a residual on an imitation policy (and
    ``residual``: the expert's demonstrations are flown without it)."""
    env = gym.make(config.env_id, **config.env_kwargs)
    if config.lead_motors:  # innermost: the residual's and the demonstrations' actions are wanted torques
        from agents.lead import LeadAction

        env = LeadAction(env)
    if config.residual_of is None or not residual:
        return env
    from agents.residual import ResidualAction, load_imitation  # torch: only for residual runs

    return ResidualAction(env, load_imitation(config.residual_of, config.residual_of_sha256), config.residual_scale)


def make_training_env(config: SACConfig, residual: bool = True) -> gym.Env:
    """One training env of a run: :func:`make_env` with :class:`TrainingReward` (and, for a
    residual run with ``residual_cost``, :class:`agents.residual.ResidualCost`)."""
    env = make_env(config, residual)
    if config.residual_of is not None and residual and config.residual_cost:
        from agents.residual import ResidualCost

        env = ResidualCost(env, config.residual_cost)
    return TrainingReward(
        env, config.shaping_weight, config.success_bonus, config.gamma, config.contact_penalty, config.clearance_weight
    )


class FixedDrops(gym.Wrapper):
    """Resets through a fixed list of seeds, in order and cycling: every evaluation sees the same drops."""

    def __init__(self, env: gym.Env, seeds: list[int]) -> None:
        super().__init__(env)
        if not seeds:
            raise ValueError("FixedDrops needs at least one seed")
        self.seeds = list(seeds)
        self._next = 0

    def rewind(self) -> None:
        """Start again from the first drop (before each evaluation: SB3's ``evaluate_policy`` resets
        ``n + 1`` times for ``n`` episodes, which would shift every later evaluation by one drop)."""
        self._next = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        drop_seed = self.seeds[self._next % len(self.seeds)]
        self._next += 1
        return self.env.reset(seed=drop_seed, options=options)


def eval_seeds(config: SACConfig) -> list[int]:
    return list(range(config.eval_seed, config.eval_seed + config.eval_episodes))
