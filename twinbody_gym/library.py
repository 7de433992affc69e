"""A library of solved drops, and warm starts for new drops from their nearest neighbours.

Why it works (``docs/paper-reading.md`` section 4): for a face target, gravity is
vertical and the target is free about the vertical, so a drop released at rest is decided, up to a
turn about the vertical, by three things: the direction of gravity in the L-body frame at release
(a unit vector), the two hinge angles and the release height. Torques do not depend on the turn:
rolled out from the new drop's own initial state they turn the trajectory with it. So the library
keys each solved drop by that descriptor and a new drop takes the torques of its nearest neighbours.

Two more symmetries:

* **Mirror.** The plates and the hinge ranges are symmetric under the reflection ``x_L → -x_L``
  (diagonal inertia, ``θR2`` range symmetric about 0): it keeps ``θR1`` and the torque ``τx``,
  changes the sign of ``θR2`` and ``τy``, and maps gravity ``(gx, gy, gz)`` to ``(-gx, gy, gz)``
  in the L frame; the back, front and end faces map to themselves. A drop's mirror image is solved
  by the mirrored torques (tested in both models, ``tests/test_library.py``), so each entry serves
  two drops.
* **Time.** With zero angular momentum and no joint damping the hinge dynamics are those of a pure
  kinetic energy: following the same hinge path ``α`` times slower takes ``1/α²`` the torque and
  turns the L-body the same way (the turn depends on the path only). A neighbour's torques are
  stretched to the new horizon that way, then clipped to ``τmax``.

File format (``.npz``, :data:`FORMAT_VERSION`): a JSON ``header`` (format name and version,
package version, the :class:`~twinbody_gym.params.TwinBodyParams` and the OCP settings it was
solved with, the env id, target and seed base) and one row per drop: its ``seed``
(``env.reset(seed=seed)`` of the env id gives it), ``height``, ``posture`` (paper angles),
``gravity_L``, ``status`` (index in :data:`STATUSES`), ``n`` intervals, horizon ``t_f``, torques
``tau`` and model states ``x`` (zero-padded to the longest horizon, float32), and the plan's
figures (``energy``, ``orientation_error_deg``, ``max_final_rate``, ``clearance``, ``iterations``,
``solve_time``, ``stage``). Infeasible drops keep their best soft plan, marked by the status.

Build or extend one (all cores, progress bar, resumable)::

    python -m twinbody_gym.library build --drops 3000 --out twinbody_gym/data/plans_TwinBody-v0.npz
    python -m twinbody_gym.library info twinbody_gym/data/plans_TwinBody-v0.npz
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import os
import time
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinbody_gym import __version__, posture, seeds
from twinbody_gym.cases import Drop
from twinbody_gym.optimal_control import STAGES, LandingOCP, Solution, TerminalSet
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array
from twinbody_gym.targets import face_target

FORMAT = "twinbody_gym.plan_library"
FORMAT_VERSION = 1
#: The library shipped with the package: drops of ``TwinBody-v0`` at its default parameters.
DEFAULT_LIBRARY = Path(__file__).parent / "data" / "plans_TwinBody-v0.npz"
#: Library drops are ``env.reset(seed=LIBRARY_SEED_BASE + i)``. Every evaluation in this project
#: draws from far below it (report drops 0-199, bench drops 0-99, training evaluation 1,000,000+,
#: SAC's own demonstrations 2,000,000+), so no library drop is ever an evaluation drop
#: (``tests/test_library.py`` checks the seeds and the drops themselves).
LIBRARY_SEED_BASE = seeds.LIBRARY_SEED_BASE  # re-exported: the library's own name for it
STATUSES = ("optimal", "feasible", "infeasible", "failed")
_ROWS = ("seed", "height", "posture", "gravity_L", "status", "n", "t_f", "tau", "x", "energy",
         "orientation_error_deg", "max_final_rate", "clearance", "iterations", "solve_time", "stage")  # fmt: skip
#: Neighbour distance: radians of gravity direction and hinge angles, plus this many per metre of height.
HEIGHT_WEIGHT = 1.0


class LibraryError(ValueError):
    """A library file that cannot be used: missing, unreadable, of another format, or solved for
    other parameters or settings than asked for."""


def gravity_in_L(theta_L: Array) -> Array:
    """Direction of gravity (unit vector) in the L-body frame for the paper's angles ``θL1..3``."""
    return posture.euler123_to_matrix(theta_L).T @ np.array([0.0, 0.0, -1.0])


def _mirror_applies(face_normal: Array) -> bool:
    return abs(float(face_normal[0])) < 1e-12  # faces that the reflection x_L -> -x_L maps to themselves


@dataclass
class Neighbour:
    """A library entry near a drop: its row, whether it is the drop's mirror image, its distance."""

    index: int
    mirrored: bool
    distance: float


class PlanLibrary:
    """Solved drops of one env, loaded from a file (see the module docstring for the format).

    Args:
        header: what the drops were solved for (see :meth:`header_for`).
        rows: one array per field of :data:`_ROWS`, all of the same length.
        path: the file it came from (for messages).
        k: how many neighbours :meth:`guesses` returns.
    """

    def __init__(self, header: dict[str, Any], rows: dict[str, Array], path: Path | None = None, k: int = 3) -> None:
        self.header = header
        self.path = path
        self.k = k
        self.skipped = 0
        self._set_rows(rows)

    def _set_rows(self, rows: dict[str, Array]) -> None:
        self.rows = rows
        solved = [STATUSES.index("optimal"), STATUSES.index("feasible")]
        self._usable = np.flatnonzero(np.isin(rows["status"], solved))  # the entries warm starts come from

    # ------------------------------------------------------------------ files
    @staticmethod
    def header_for(ocp: LandingOCP, env_id: str, target: str, seed_base: int = LIBRARY_SEED_BASE) -> dict[str, Any]:
        """The header of a library solved by ``ocp`` on drops of ``env_id`` with a face target."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "package_version": __version__,
            "env_id": env_id,
            "target": target,
            "seed_base": seed_base,
            "params": ocp.params.to_dict(),
            "ocp": ocp.settings(face_target(target)),
        }

    @classmethod
    def empty(cls, header: dict[str, Any]) -> PlanLibrary:
        rows: dict[str, Array] = {name: np.zeros((0,)) for name in _ROWS}
        rows.update(
            posture=np.zeros((0, 5)), gravity_L=np.zeros((0, 3)), tau=np.zeros((0, 0, 2)), x=np.zeros((0, 1, 11))
        )
        rows.update({k: rows[k].astype(int) for k in ("seed", "status", "n", "iterations", "stage")})
        return cls(header, rows)

    @classmethod
    def load(
        cls,
        path: str | Path,
        params: TwinBodyParams | None = None,
        control_period: float | None = None,
        target: str | None = None,
    ) -> PlanLibrary:
        """Read a library; with ``params``, ``control_period`` or ``target`` given, refuse one
        solved for others (:class:`LibraryError` naming the file and the mismatch)."""
        path = Path(path)
        if not path.is_file():
            raise LibraryError(f"plan library {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                if header.get("format") != FORMAT or header.get("format_version") != FORMAT_VERSION:
                    raise LibraryError(
                        f"plan library {path} has format {header.get('format')!r} version "
                        f"{header.get('format_version')!r}; this package reads {FORMAT!r} version {FORMAT_VERSION}"
                    )
                rows = {name: data[name] for name in _ROWS}
        except LibraryError:
            raise
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as err:
            raise LibraryError(f"plan library {path} is unreadable (truncated or not a library): {err}") from None
        library = cls(header, rows, path)
        library.check(params, control_period, target)
        library._drop_corrupt_rows()
        return library

    @classmethod
    def default(cls, params: TwinBodyParams, control_period: float, target: str) -> PlanLibrary | None:
        """The shipped library if it fits ``params``, ``control_period`` and ``target``, else None
        (with a warning that says why)."""
        try:
            return cls.load(DEFAULT_LIBRARY, params, control_period, target)
        except LibraryError as err:
            warnings.warn(f"the expert plans without its default library: {err}", stacklevel=3)
            return None

    def check(self, params: TwinBodyParams | None, control_period: float | None, target: str | None) -> None:
        """Raise :class:`LibraryError` if the library was solved for other parameters than these."""
        where = self.path or "plan library"
        if params is not None:
            mine = self.header["params"]
            theirs = json.loads(json.dumps(params.to_dict()))  # tuples as lists, as in the header
            for name in sorted(set(mine) | set(theirs)):
                if not _same(mine.get(name), theirs.get(name)):
                    raise LibraryError(f"{where} was solved for {name}={mine.get(name)!r}, not {theirs.get(name)!r}")
        if control_period is not None and not _same(self.header["ocp"]["control_period"], control_period):
            raise LibraryError(
                f"{where} was solved at a control period of {self.header['ocp']['control_period']!r} s, not {control_period!r} s"
            )
        if target is not None and self.header["target"] != target:
            raise LibraryError(f"{where} was solved for target {self.header['target']!r}, not {target!r}")

    def _drop_corrupt_rows(self) -> None:
        """Skip (and report) rows that cannot be a plan: wrong lengths, non-finite numbers."""
        r = self.rows
        k = len(r["seed"])
        shapes_ok = all(len(r[name]) == k for name in _ROWS)
        if not shapes_ok:
            raise LibraryError(f"plan library {self.path} is corrupt: its columns have different lengths")
        n_max = r["tau"].shape[1] if r["tau"].ndim == 3 else 0
        good = (r["n"] >= 1) & (r["n"] <= n_max) & np.isin(r["status"], np.arange(len(STATUSES)))
        good &= np.all(np.isfinite(r["tau"]), axis=(1, 2)) & np.all(np.isfinite(r["gravity_L"]), axis=1)
        good &= np.isfinite(r["height"]) & np.isfinite(r["t_f"]) & (r["t_f"] > 0)
        if not np.all(good):
            self.skipped = int(k - good.sum())
            warnings.warn(f"plan library {self.path}: skipped {self.skipped} corrupt entries of {k}", stacklevel=3)
            self._set_rows({name: value[good] for name, value in r.items()})

    def save(self, path: str | Path) -> None:
        """Write atomically (a temporary file, then a rename); never over a larger library."""
        path = Path(path)
        if path.exists():
            try:
                with np.load(path, allow_pickle=False) as old:
                    existing = len(old["seed"])
            except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError):
                existing = 0
            if existing > len(self):
                raise LibraryError(
                    f"refusing to overwrite {path} ({existing} drops) with a smaller library ({len(self)})"
                )
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, header=np.array(json.dumps(self.header)), **self.rows)
        os.replace(tmp, path)

    def __len__(self) -> int:
        return len(self.rows["seed"])

    # ------------------------------------------------------------------ entries
    def add(self, entries: list[dict[str, Any]]) -> None:
        """Append entries (from :func:`entry`), padding the trajectories to a common length."""
        if not entries:
            return
        r = self.rows
        n_max = max([int(e["n"]) for e in entries] + ([r["tau"].shape[1]] if len(self) else []))
        new: dict[str, list] = {name: [] for name in _ROWS}
        for e in entries:
            for name in _ROWS:
                new[name].append(e[name])
        tau_new = np.zeros((len(entries), n_max, 2), np.float32)
        x_new = np.zeros((len(entries), n_max + 1, 11), np.float32)
        for i, e in enumerate(entries):
            tau_new[i, : e["n"]] = e["tau"]
            x_new[i, : e["n"] + 1] = e["x"]
        tau_old = np.zeros((len(self), n_max, 2), np.float32)
        x_old = np.zeros((len(self), n_max + 1, 11), np.float32)
        if len(self):
            tau_old[:, : r["tau"].shape[1]] = r["tau"]
            x_old[:, : r["x"].shape[1]] = r["x"]
        rows = {
            name: np.concatenate([r[name], np.asarray(new[name], dtype=r[name].dtype)])
            for name in _ROWS
            if name not in ("tau", "x")
        }
        rows["tau"], rows["x"] = np.concatenate([tau_old, tau_new]), np.concatenate([x_old, x_new])
        self._set_rows(rows)

    def before(self, seed: int) -> PlanLibrary:
        """The entries of seeds below ``seed`` (what an earlier batch of a build had)."""
        keep = self.rows["seed"] < seed
        return PlanLibrary(self.header, {name: v[keep] for name, v in self.rows.items()}, self.path, self.k)

    # ------------------------------------------------------------------ warm starts
    def applies_to(self, drop: Drop) -> bool:
        return drop.at_rest and drop.target.yaw_free and drop.target.face == self.header["target"]

    def neighbours(self, drop: Drop, k: int | None = None) -> list[Neighbour]:
        """The ``k`` solved entries nearest to ``drop`` (and to its mirror image, where it applies)."""
        if not self.applies_to(drop) or len(self._usable) == 0:
            return []
        r, idx = self.rows, self._usable
        g, theta_R, h = gravity_in_L(drop.posture[:3]), drop.posture[3:5], drop.height
        queries = [(False, g, theta_R)]
        if _mirror_applies(drop.target.face_normal):
            queries.append((True, g * [-1, 1, 1], theta_R * [1, -1]))
        best: dict[int, Neighbour] = {}
        for mirrored, gq, tq in queries:
            G = r["gravity_L"][idx]
            angle = np.arctan2(np.linalg.norm(np.cross(G, gq), axis=1), G @ gq)  # accurate near 0, unlike arccos
            d = angle + np.abs(r["posture"][idx, 3:5] - tq).sum(axis=1) + HEIGHT_WEIGHT * np.abs(r["height"][idx] - h)
            for j in np.argsort(d)[: k or self.k]:
                i = int(idx[j])
                if i not in best or d[j] < best[i].distance:
                    best[i] = Neighbour(i, mirrored, float(d[j]))
        return sorted(best.values(), key=lambda nb: nb.distance)[: k or self.k]

    def stored(self, drop: Drop, settings: dict[str, Any], dts: Array, terminal: TerminalSet) -> Solution | None:
        """The library's own solved plan of ``drop`` if it holds that very drop, solved with these OCP
        ``settings`` on the intervals ``dts``; else None. A library is then a cache of solutions:
        the expert flies a library drop without solving it again."""
        if not self.applies_to(drop) or len(self._usable) == 0:
            return None
        if not _same(self.header["ocp"], json.loads(json.dumps(settings))):
            return None
        r, idx = self.rows, self._usable
        same = (
            np.all(np.abs(r["gravity_L"][idx] - gravity_in_L(drop.posture[:3])) < 1e-9, axis=1)
            & np.all(np.abs(r["posture"][idx, 3:5] - drop.posture[3:5]) < 1e-9, axis=1)
            & (np.abs(r["height"][idx] - drop.height) < 1e-9)
            & (r["n"][idx] == len(dts))
        )
        if not same.any():
            return None
        i = int(idx[np.argmax(same)])
        n = len(dts)
        return Solution(
            status=STATUSES[int(r["status"][i])],
            t=np.r_[0.0, np.cumsum(dts)],
            x=r["x"][i, : n + 1].astype(float),
            tau=r["tau"][i, :n].astype(float),
            orientation_error_deg=float(r["orientation_error_deg"][i]),
            max_final_rate=float(r["max_final_rate"][i]),
            clearance=float(r["clearance"][i]),
            energy=float(r["energy"][i]),
            cost=math.nan,
            solve_time=0.0,
            iterations=0,
            message=f"stored in the plan library (seed {int(r['seed'][i])})",
            terminal=terminal,
            stage=STAGES[int(r["stage"][i])] if 0 <= r["stage"][i] < len(STAGES) else "",
            drop=drop,
        )

    def torques(self, neighbour: Neighbour, dts: Array) -> Array:
        """The neighbour's torques (N·m) stretched to the intervals ``dts`` (s) of a new horizon, and
        mirrored if it is the drop's mirror image (see the module docstring)."""
        r, i = self.rows, neighbour.index
        n = int(r["n"][i])
        tau = r["tau"][i, :n].astype(float)
        t_lib = np.r_[0.0, np.cumsum(np.full(n, r["t_f"][i] / n))]  # nearly uniform: only the last differs
        t_new = np.r_[0.0, np.cumsum(dts)]
        alpha = t_new[-1] / r["t_f"][i]
        middle = 0.5 * (t_new[1:] + t_new[:-1]) / alpha
        k = np.clip(np.searchsorted(t_lib, middle, side="right") - 1, 0, n - 1)
        out = tau[k] / alpha**2
        if neighbour.mirrored:
            out[:, 1] = -out[:, 1]
        return out

    def guesses(self, drop: Drop, dts: Array) -> list[Array]:
        """Torque sequences for ``drop`` on the intervals ``dts``: its nearest solved neighbours'."""
        return [self.torques(nb, dts) for nb in self.neighbours(drop)]

    def summary(self) -> dict[str, Any]:
        """Counts by status and stage, solve times, the header."""
        r = self.rows
        counts = {s: int(np.sum(r["status"] == i)) for i, s in enumerate(STATUSES)}
        stages = {s: int(np.sum((r["stage"] == i) & (r["status"] <= 1))) for i, s in enumerate(STAGES)}
        times = r["solve_time"]
        return {
            "drops": len(self),
            "status": counts,
            "solved_by_stage": stages,
            "solve_time_median_s": float(np.median(times)) if len(times) else math.nan,
            "solve_time_p95_s": float(np.percentile(times, 95)) if len(times) else math.nan,
            "header": self.header,
        }


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-15)
    return a == b


def entry(seed: int, drop: Drop, sol: Solution) -> dict[str, Any]:
    """One library row from a solved drop."""
    return {
        "seed": seed,
        "height": drop.height,
        "posture": drop.posture,
        "gravity_L": gravity_in_L(drop.posture[:3]),
        "status": STATUSES.index(sol.status),
        "n": len(sol.tau),
        "t_f": float(sol.t[-1]),
        "tau": sol.tau,
        "x": sol.x,
        "energy": sol.energy,
        "orientation_error_deg": sol.orientation_error_deg,
        "max_final_rate": sol.max_final_rate,
        "clearance": sol.clearance,
        "iterations": sol.iterations,
        "solve_time": sol.solve_time,
        "stage": STAGES.index(sol.stage) if sol.stage in STAGES else -1,
    }


# ---------------------------------------------------------------------- building
_WORKER: dict[str, Any] = {}


def _solve_seeds(env_id: str, out: str, batch_start: int, jit: bool, seeds: list[int]) -> list[dict[str, Any]]:
    """Solve drops in a worker process, warm-started from the library's earlier batches."""
    import gymnasium as gym

    import twinbody_gym  # noqa: F401  (registers the envs)

    if _WORKER.get("env_id") != env_id:
        env = gym.make(env_id)
        base = env.unwrapped
        _WORKER.update(env_id=env_id, env=env, ocp=LandingOCP(base.params, control_period=base.dt, jit=jit))
    env, ocp = _WORKER["env"], _WORKER["ocp"]
    if _WORKER.get("batch") != (out, batch_start):
        path = Path(out)
        ocp.library = PlanLibrary.load(path).before(batch_start) if path.exists() else None
        _WORKER["batch"] = (out, batch_start)
    rows = []
    for seed in seeds:
        env.reset(seed=seed)
        drop = env.unwrapped.drop
        rows.append(entry(seed, drop, ocp.solve(drop)))
    return rows


def _journal_path(out: Path) -> Path:
    return out.with_name(out.name + ".journal")


def _read_journal(path: Path) -> list[dict[str, Any]]:
    """Entries of an interrupted batch; a line cut short by the interruption is skipped."""
    entries = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                e = json.loads(line)
            except json.JSONDecodeError:
                continue
            entries.append({k: np.asarray(v) if isinstance(v, list) else v for k, v in e.items()})
    return entries


def _append_journal(path: Path, entries: list[dict[str, Any]]) -> None:
    with path.open("a") as f:
        for e in entries:
            f.write(json.dumps({k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in e.items()}) + "\n")
        f.flush()
        os.fsync(f.fileno())


def build(
    out: Path,
    drops: int,
    env_id: str = "TwinBody-v0",
    workers: int | None = None,
    batch: int = 200,
    jit: bool = True,
    progress: bool = True,
) -> PlanLibrary:
    """Build or extend the library at ``out`` to the drops ``LIBRARY_SEED_BASE + [0, drops)``.

    Drops are solved in batches of ``batch`` seeds; every drop of a batch starts from the library
    of the earlier batches (so the result does not depend on the number of workers). Each solved
    drop is appended to ``out.journal`` at once, and ``out`` is rewritten (atomically) at the end
    of each batch: an interrupted build, run again, resumes where it stopped and loses no solved drop.
    """
    import gymnasium as gym
    from tqdm.auto import tqdm

    import twinbody_gym  # noqa: F401
    from twinbody_gym.parallel import default_workers, iter_chunks, process_pool

    env = gym.make(env_id)
    base = env.unwrapped
    if not base.default_target.yaw_free:
        raise LibraryError(f"{env_id} has an orientation target; a plan library needs a face target")
    ocp = LandingOCP(base.params, control_period=base.dt)
    header = PlanLibrary.header_for(ocp, env_id, base.default_target.face)
    if out.exists():
        library = PlanLibrary.load(out, base.params, base.dt, base.default_target.face)
        if library.header["ocp"] != json.loads(json.dumps(header["ocp"])) or library.header["env_id"] != env_id:
            raise LibraryError(f"{out} was solved with other OCP settings or env: {library.header['ocp']}")
    else:
        library = PlanLibrary.empty(header)
    journal = _journal_path(out)
    known = set(library.rows["seed"].tolist())
    library.add([e for e in _read_journal(journal) if int(e["seed"]) not in known])
    done = set(library.rows["seed"].tolist())
    seeds = [LIBRARY_SEED_BASE + i for i in range(drops)]
    todo = [s for s in seeds if s not in done]
    workers = workers or default_workers(len(todo))
    bar = tqdm(total=len(seeds), initial=len(seeds) - len(todo), desc="plan library", unit="drop", disable=not progress)
    solved = int(np.sum(library.rows["status"] <= STATUSES.index("feasible")))
    # One pool for the whole build: each process compiles its NLPs once.
    with bar, process_pool(workers) if workers > 1 else contextlib.nullcontext() as pool:
        for b0 in range(0, drops, batch):
            batch_start = LIBRARY_SEED_BASE + b0
            part = [s for s in todo if batch_start <= s < batch_start + batch]
            if not part:
                continue
            if len(library):
                library.save(out)  # the earlier batches, which this batch's workers start from
            journal.unlink(missing_ok=True)
            work = functools.partial(_solve_seeds, env_id, str(out), batch_start, jit)
            new: list[dict[str, Any]] = []
            try:
                # One drop per task, journalled at once: an interruption loses only the drops being solved.
                for done_seeds, rows in iter_chunks(work, part, workers, 1, pool):
                    _append_journal(journal, rows)
                    new += rows
                    solved += sum(r["status"] <= STATUSES.index("feasible") for r in rows)
                    bar.update(len(done_seeds))
                    bar.set_postfix(solved=f"{solved}/{len(library) + len(new)}")
            finally:
                library.add(new)  # once per batch: the file is rewritten from it
        library.save(out)
        journal.unlink(missing_ok=True)
    return library


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Build, extend or describe a plan library of solved drops.")
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="solve drops of an env into a library (resumes an interrupted build)")
    b.add_argument("--out", type=Path, default=DEFAULT_LIBRARY)
    b.add_argument("--drops", type=int, default=3000, help="library size to reach (default 3000)")
    b.add_argument("--env", default="TwinBody-v0")
    b.add_argument("--workers", type=int, default=None, help="processes (default: one per core, at most 8)")
    b.add_argument("--batch", type=int, default=200, help="drops per batch (later batches start from earlier ones)")
    b.add_argument("--no-jit", dest="jit", action="store_false")
    b.add_argument("--no-progress", dest="progress", action="store_false")
    i = sub.add_parser("info", help="print a library's summary")
    i.add_argument("path", type=Path, nargs="?", default=DEFAULT_LIBRARY)
    args = parser.parse_args(argv)
    try:
        if args.command == "build":
            if args.drops < 1 or args.batch < 1:
                parser.error(f"--drops and --batch must be >= 1, got {args.drops} and {args.batch}")
            start = time.time()
            library = build(args.out, args.drops, args.env, args.workers, args.batch, args.jit, args.progress)
            print(f"{args.out}: {len(library)} drops ({time.time() - start:.0f} s this run)")
        else:
            library = PlanLibrary.load(args.path)
        print(json.dumps(library.summary(), indent=1))
    except LibraryError as err:
        print(f"error: {err}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
