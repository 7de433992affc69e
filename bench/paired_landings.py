"""Two policies' landings on the same drops, drop by drop: which one lands more, and is it noise?

Reads ``evaluate.py --json`` reports, one or more for each policy (``--a`` the baseline, ``--b``
the candidate, in the same order: the i-th report of each must hold the same drops of the same env).
The two fly the same drops, so the comparison is paired: the drops both land or both miss say
nothing about which is better, the drops only one lands decide. With ``n`` such drops of which
``k`` are the candidate's, the exact two-sided sign test (McNemar's) gives the probability of a
split at least that uneven if neither were better. The ratio of their landings comes with a paired
bootstrap 95% interval (the drops resampled, both policies' outcomes kept together; seeded).

The two may be different policies of the same reports (``--a-policy``, ``--b-policy``): a learned
policy's landings over the expert's, ``evaluate.py``'s "learned landings / expert landings".

    python evaluate.py --policies dagger --dagger-model A.pt --seed 3000400 --episodes 500 --no-cases --json a.json
    python evaluate.py --policies dagger --dagger-model B.pt --seed 3000400 --episodes 500 --no-cases --json b.json
    python bench/paired_landings.py --a a.json --b b.json [--policy dagger] [--json out.json]
    python bench/paired_landings.py --a report.json --a-policy expert --b report.json --b-policy dagger

Last line: ``landed_b_over_a: X`` (the candidate's landings over the baseline's, all reports).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

#: Bootstrap resamples of the ratio's interval, and their seed (the same interval on every run).
RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def sign_test_p(k: int, n: int) -> float:
    """Two-sided exact binomial test of ``k`` of ``n`` at 1/2."""
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(k, n - k) + 1)) / 2**n
    return min(1.0, 2 * tail)


def ratio_interval(a: np.ndarray, b: np.ndarray, resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED) -> list[float]:
    """Paired bootstrap 95% interval of ``b.sum() / a.sum()`` (booleans per drop, same drops)."""
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(a), size=(resamples, len(a)))
    ratios = b[picks].sum(axis=1) / np.maximum(a[picks].sum(axis=1), 1)
    return [float(x) for x in np.percentile(ratios, [2.5, 97.5])]


def records(report: dict, policy: str, path: Path) -> dict[int, dict]:
    """Each drop's record of ``policy`` in one report, by seed."""
    drops = {d["seed"]: d for d in report["drops"] if d["policy"] == policy}
    if not drops:
        raise ValueError(f"{path} holds no drops of policy {policy!r} (it has {sorted(report['policies'])})")
    return drops


def paired_reports(
    a_paths: list[Path], b_paths: list[Path], a_policy: str, b_policy: str, env: str | None = None
) -> list[tuple[Path, Path, dict, dict, dict[int, dict], dict[int, dict]]]:
    """Each pair of reports (the i-th of ``a_paths`` and of ``b_paths``): the two paths, the two
    reports, and the two policies' records by seed. Pairs of other envs or other drops are refused,
    and with ``env`` reports of any other env."""
    if len(a_paths) != len(b_paths):
        raise ValueError(f"--a names {len(a_paths)} reports, --b {len(b_paths)}: give them in pairs")
    pairs = []
    for a_path, b_path in zip(a_paths, b_paths, strict=True):
        a_report, b_report = (json.loads(p.read_text()) for p in (a_path, b_path))
        for path, report in ((a_path, a_report), (b_path, b_report)):
            if env is not None and report["env"] != env:
                raise ValueError(f"{path} is a report of {report['env']}, not of {env}")
        if a_report["env"] != b_report["env"]:
            raise ValueError(f"{a_path} is of {a_report['env']}, {b_path} of {b_report['env']}")
        a, b = records(a_report, a_policy, a_path), records(b_report, b_policy, b_path)
        if a.keys() != b.keys():
            raise ValueError(f"{a_path} and {b_path} hold other drops (seeds {min(a)}.. / {min(b)}..)")
        pairs.append((a_path, b_path, a_report, b_report, a, b))
    return pairs


def models(report: dict) -> dict[str, str | None]:
    """The policy files a report names (``evaluate.py``'s ``--model``, ``--dagger-model``, ...; None: shipped)."""
    return {k: v for k, v in report.items() if k.endswith("model")}


def compare(a_paths: list[Path], b_paths: list[Path], policy: str, b_policy: str | None = None) -> dict:
    """``policy`` of the ``a_paths`` reports against ``b_policy`` (default ``policy``) of the ``b_paths``."""
    b_policy = b_policy or policy
    sets, outcomes = [], []
    for a_path, b_path, a_report, b_report, a_records, b_records in paired_reports(a_paths, b_paths, policy, b_policy):
        a = {s: bool(r["success"]) for s, r in a_records.items()}
        b = {s: bool(r["success"]) for s, r in b_records.items()}
        outcomes += [(a[s], b[s]) for s in sorted(a)]
        only_a = sum(a[s] and not b[s] for s in a)
        only_b = sum(b[s] and not a[s] for s in a)
        sets.append({
            "a": str(a_path), "b": str(b_path), "a_models": models(a_report), "b_models": models(b_report),
            "env": a_report["env"], "first_seed": min(a), "drops": len(a),
            "a_landed": sum(a.values()), "b_landed": sum(b.values()), "both": sum(a[s] and b[s] for s in a),
            "only_a": only_a, "only_b": only_b, "sign_test_p": sign_test_p(only_b, only_a + only_b),
        })  # fmt: skip
    total = {k: sum(s[k] for s in sets) for k in ("drops", "a_landed", "b_landed", "both", "only_a", "only_b")}
    total["sign_test_p"] = sign_test_p(total["only_b"], total["only_a"] + total["only_b"])
    a_all, b_all = np.array(outcomes, dtype=bool).T
    total["b_over_a"] = total["b_landed"] / max(total["a_landed"], 1)
    total["b_over_a_ci95"] = ratio_interval(a_all, b_all)
    return {"policy": policy, "b_policy": b_policy, "sets": sets, "total": total}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--a", type=Path, nargs="+", required=True, help="the baseline's reports")
    parser.add_argument("--b", type=Path, nargs="+", required=True, help="the candidate's reports, same drops")
    parser.add_argument("--policy", default="dagger", help="the policy row of the reports to compare")
    parser.add_argument("--a-policy", default=None, help="the baseline's row, if not --policy")
    parser.add_argument("--b-policy", default=None, help="the candidate's row, if not --policy")
    parser.add_argument("--json", type=Path, default=None, help="write the comparison here")
    args = parser.parse_args(argv)
    try:
        result = compare(args.a, args.b, args.a_policy or args.policy, args.b_policy)
    except (OSError, ValueError, KeyError) as err:
        print(f"paired_landings: error: {err}", file=sys.stderr)
        return 2
    print(f"{'drops':>16} {'n':>5} {'a':>5} {'b':>5} {'both':>5} {'only a':>7} {'only b':>7} {'p':>7}")
    rows = [(f"{row['first_seed']}..", row) for row in result["sets"]] + [("all", result["total"])]
    for name, row in rows:
        print(f"{name:>16} {row['drops']:5d} {row['a_landed']:5d} {row['b_landed']:5d} {row['both']:5d} "
              f"{row['only_a']:7d} {row['only_b']:7d} {row['sign_test_p']:7.3f}")  # fmt: skip
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    total = result["total"]
    lo, hi = total["b_over_a_ci95"]
    print(f"b over a: {total['b_over_a']:.3f} (paired bootstrap 95%: {lo:.3f}-{hi:.3f})")
    print(f"landed_b_over_a: {total['b_over_a']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
