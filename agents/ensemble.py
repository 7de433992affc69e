"""An ensemble of DAgger policies: the mean of their actions.

Runs of the same recipe with other seeds (:mod:`bench.dagger_seeds`) land about as many drops, but
not the same ones: each network errs its own way between the drops it was trained on. Their mean
action averages those errors out (0.12.0's ensemble, three seeds on 2,801 training drops, landed
69% of the validation drops, its members 63-66%, and 0.86 of the expert's landings on the report's
drops against 0.80-0.84 for its members; ``docs/results.md``). The members keep their own input
normalisation; the weights of members of one architecture are stacked so that they fly as one
batched network (one :func:`~agents.dagger.features` call, one batched matrix product per layer):
three members decided in 0.54 ms a step in 0.12.0's report, one network in 0.29 ms.

    python -m agents.ensemble runs/vh4000/seed0 runs/vh4000/seed1 runs/vh4000/seed2 \\
        --out agents/pretrained/dagger_TwinBody-v0.pt --validate

Each argument is a DAgger run folder (its ``best.pt``) or a DAgger ``.pt`` file; an ensemble's file
adds its members (0.19.0's goal policy was 0.18.0's three members and three new seeds):

    python -m agents.ensemble OLD_ENSEMBLE.pt runs/goal_1339/seed0 runs/goal_1339/seed1 \\
        runs/goal_1339/seed2 --out six.pt --validate
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from torch import nn

from agents.bc import TorchPolicy
from agents.dagger import BEST_FILE, DAggerPolicy


class _Stack(nn.Module):
    """Members of one architecture with their weights stacked, for flying only (not saved: the
    members are): one :func:`~agents.dagger.features` call and one batched matrix product per layer
    give every member's action, ``(members, n, 2)``."""

    def __init__(self, members: list[DAggerPolicy]) -> None:
        super().__init__()
        self.features = members[0].features
        stack = {
            "mean": th.stack([m.obs_mean for m in members])[:, None],
            "std": th.stack([m.obs_std for m in members])[:, None],
        }
        linears = [[layer for layer in m.net if isinstance(layer, nn.Linear)] for m in members]
        for j in range(len(linears[0])):
            stack[f"w{j}"] = th.stack([ls[j].weight.detach().T for ls in linears])
            stack[f"b{j}"] = th.stack([ls[j].bias.detach()[None] for ls in linears])
        self.layers = len(linears[0])
        for k, v in stack.items():
            self.register_buffer(f"stacked_{k}", v.clone(), persistent=False)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        z = (self.features(obs)[None] - self.stacked_mean) / self.stacked_std
        for j in range(self.layers):
            z = th.baddbmm(getattr(self, f"stacked_b{j}"), z, getattr(self, f"stacked_w{j}"))
            if j < self.layers - 1:
                z = th.relu(z)
        return th.tanh(z)


class DAggerEnsemble(TorchPolicy):
    """``a = mean_k π_k(o)`` over DAgger policies ``π_k`` of one observation.

    Members of one architecture (the same :func:`~agents.dagger.features` and layer sizes) fly
    stacked, as one batched network; members whose inputs or layers differ (0.25.0: the goal env's
    tilt members beside members that also see the R-body's vertex heights) fly as one such stack
    per architecture, and the mean is over every member."""

    KIND = "dagger_ensemble"
    LABEL = "DAgger ensemble"

    def __init__(self, members: list[DAggerPolicy], meta: dict[str, Any] | None = None) -> None:
        super().__init__()
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least two members, got {len(members)}")
        first = members[0]
        for m in members[1:]:
            if m.obs_size != first.obs_size:
                raise ValueError(
                    f"ensemble members fly different observations: {first.obs_size} / {m.obs_size} entries "
                    f"(features {first.obs_mean.shape[-1]} / {m.obs_mean.shape[-1]})"
                )
        self.members = nn.ModuleList(members)
        self.meta = {"env_id": first.meta.get("env_id"), **(meta or {})}
        groups: dict[tuple[Any, ...], list[DAggerPolicy]] = {}
        for m in members:
            groups.setdefault((m.inputs, tuple(m.hidden)), []).append(m)
        #: One stack of members per architecture, in the order of their first member.
        self.stacks = nn.ModuleList(_Stack(group) for group in groups.values())

    @property
    def obs_size(self) -> int:
        return self.members[0].obs_size

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return th.cat([stack(obs) for stack in self.stacks]).mean(0)

    def payload(self) -> dict[str, Any]:
        return {"members": [{**m.payload(), "meta": m.meta} for m in self.members]}

    @classmethod
    def from_payload(cls, payload: dict[str, Any]) -> DAggerEnsemble:
        members = [DAggerPolicy.from_payload(p) for p in payload["members"]]
        return cls(members, {k: v for k, v in payload["meta"].items() if k != "kind"})


#: What a DAgger policy file may hold: one network or an ensemble.
DAGGER_KINDS: tuple[type[TorchPolicy], ...] = (DAggerPolicy, DAggerEnsemble)


def load_dagger(path: str | Path) -> DAggerPolicy | DAggerEnsemble:
    """The DAgger policy of ``path``, one network or an ensemble as the file says (``ValueError``
    naming the file if it is neither)."""
    return DAggerPolicy.load(path, kinds=DAGGER_KINDS)  # type: ignore[return-value]


def member_file(source: str | Path) -> Path:
    """A member's file: a run folder's ``best.pt``, or the ``.pt`` file itself."""
    source = Path(source)
    return source / BEST_FILE if source.is_dir() else source


def from_sources(sources: list[str | Path]) -> DAggerEnsemble:
    """The ensemble of the DAgger policies of ``sources`` (run folders or ``.pt`` files); an
    ensemble's file adds each of its members (named ``FILE#k`` in the ``sources`` record, one
    entry per member)."""
    members: list[DAggerPolicy] = []
    names: list[str] = []
    for f in (member_file(s) for s in sources):
        policy = load_dagger(f)
        if isinstance(policy, DAggerEnsemble):
            members += list(policy.members)
            names += [f"{f}#{k}" for k in range(len(policy.members))]
        else:
            members.append(policy)
            names.append(str(f))
    return DAggerEnsemble(members, {"sources": names})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "sources", nargs="+", help="DAgger run folders (their best.pt) or .pt files (an ensemble's: its members)"
    )
    parser.add_argument("--out", type=Path, required=True, help="the ensemble's file")
    parser.add_argument(
        "--validate", action="store_true",
        help="fly the validation drops, each member and the ensemble, and record the landings in the file",
    )  # fmt: skip
    args = parser.parse_args(argv)
    try:
        ensemble = from_sources(args.sources)
    except ValueError as err:
        print(f"ensemble: error: {err}", file=sys.stderr)
        return 2
    if args.validate:
        from agents.evaluation import run_policy
        from twinbody_gym.seeds import VALIDATION_SEED
        from twinbody_gym.wrappers import make_flat

        th.set_num_threads(1)
        env = make_flat(ensemble.meta["env_id"] or "TwinBody-v0")
        seeds = [VALIDATION_SEED + k for k in range(100)]
        landed = {}
        for name, policy in [*zip(ensemble.meta["sources"], ensemble.members, strict=True), ("ensemble", ensemble)]:
            landed[name] = float(np.mean([r.success for r in run_policy(env, policy, seeds, name, progress=False)]))
            print(f"{name}: {landed[name]:.0%} of the {len(seeds)} validation drops")
        ensemble.meta["validation_success"] = landed.pop("ensemble")
        ensemble.meta["members_validation_success"] = list(landed.values())
    ensemble.save(args.out)
    print(f"saved {args.out} ({args.out.stat().st_size / 1e6:.1f} MB, {len(ensemble.members)} members)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
