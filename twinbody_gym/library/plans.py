"""A library of solved drops: the solver's cache of plans and its warm starts from neighbours.

Why it works (``docs/paper-reading.md`` section 4): for a face target, gravity is vertical and the
target is free about the vertical, so a drop released at rest is decided, up to a turn about the
vertical, by three things: the direction of gravity in the L-body frame at release (a unit
vector), the two hinge angles and the release height. Torques do not depend on the turn: rolled
out from the new drop's own initial state they turn the trajectory with it. So the library keys
each solved drop by that descriptor and a new drop takes the torques of its nearest neighbours.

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
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinbody_gym.cases import Drop
from twinbody_gym.library import format as fmt
from twinbody_gym.library.format import LibraryError, PlanRecord, gravity_in_L
from twinbody_gym.ocp import STAGES, STATUSES, LandingOCP, Solution, TerminalSet
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array

#: The library shipped with the package: drops of ``TwinBody-v0`` at its default parameters.
DEFAULT_LIBRARY = Path(__file__).parent.parent / "data" / "plans_TwinBody-v0.npz"
#: The statuses of a plan that meets its terminal set: the drops warm starts and training come from.
SOLVED = ("optimal", "feasible")
#: Neighbour distance: radians of gravity direction and hinge angles, plus this many per metre of height.
HEIGHT_WEIGHT = 1.0


def _mirror_applies(face_normal: Array) -> bool:
    return abs(float(face_normal[0])) < 1e-12  # faces that the reflection x_L -> -x_L maps to themselves


@dataclass
class Neighbour:
    """A library entry near a drop: its row, whether it is the drop's mirror image, its distance."""

    index: int
    mirrored: bool
    distance: float


class PlanLibrary:
    """Solved drops of one env (see :mod:`twinbody_gym.library.format` for the file).

    Args:
        header: what the drops were solved for (see :meth:`header_for`).
        rows: one array per field of :class:`PlanRecord`, all of the same length.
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
        self._usable = np.flatnonzero(np.isin(rows["status"], SOLVED))  # the entries warm starts come from

    # ------------------------------------------------------------------ files
    @staticmethod
    def header_for(ocp: LandingOCP, env_id: str, target: str, seed_base: int = fmt.LIBRARY_SEED_BASE) -> dict[str, Any]:
        """The header of a library solved by ``ocp`` on drops of ``env_id`` with a face target."""
        return fmt.header_for(ocp, env_id, target, seed_base)

    @classmethod
    def empty(cls, header: dict[str, Any]) -> PlanLibrary:
        return cls(header, fmt.empty_rows())

    @classmethod
    def load(
        cls,
        path: str | Path,
        params: TwinBodyParams | None = None,
        control_period: float | None = None,
        target: str | None = None,
    ) -> PlanLibrary:
        """Read a library (format version 1 or 2); with ``params``, ``control_period`` or ``target``
        given, refuse one solved for others (:class:`LibraryError` naming the file and the mismatch)."""
        path = Path(path)
        header, rows = fmt.read(path)
        library = cls(header, rows, path)
        library.check(params, control_period, target)
        library._drop_corrupt_rows()
        return library

    @classmethod
    def for_env(cls, path: str | Path, env: Any) -> PlanLibrary:
        """The library at ``path`` for a made env: refused unless it was solved for the env's id,
        parameters, control period and (face) target."""
        base = env.unwrapped
        env_id = env.spec.id if env.spec is not None else "this env"
        if not base.default_target.yaw_free:
            raise LibraryError(f"{env_id} has an orientation target, which no plan library serves")
        library = cls.load(path, base.params, base.dt, base.default_target.face)
        if library.header["env_id"] != env_id:
            raise LibraryError(f"{path} holds drops of {library.header['env_id']}, not of {env_id}")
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
        fmt.check_header(self.header, self.path or "plan library", params, control_period, target)

    def _drop_corrupt_rows(self) -> None:
        """Skip (and report) rows that cannot be a plan: wrong lengths, non-finite numbers, unknown status."""
        r = self.rows
        k = len(r["seed"])
        if not all(len(r[name]) == k for name in fmt.ROWS):
            raise LibraryError(f"plan library {self.path} is corrupt: its columns have different lengths")
        n_max = r["tau"].shape[1] if r["tau"].ndim == 3 else 0
        good = (r["n"] >= 1) & (r["n"] <= n_max) & np.isin(r["status"], STATUSES)
        good &= np.all(np.isfinite(r["tau"]), axis=(1, 2)) & np.all(np.isfinite(r["gravity_L"]), axis=1)
        good &= np.isfinite(r["height"]) & np.isfinite(r["t_f"]) & (r["t_f"] > 0)
        if not np.all(good):
            self.skipped = int(k - good.sum())
            warnings.warn(f"plan library {self.path}: skipped {self.skipped} corrupt entries of {k}", stacklevel=3)
            self._set_rows({name: value[good] for name, value in r.items()})

    def save(self, path: str | Path) -> None:
        """Write (format version 2) atomically; never over a larger library."""
        fmt.write(Path(path), self.header, self.rows)

    def __len__(self) -> int:
        return len(self.rows["seed"])

    # ------------------------------------------------------------------ entries
    def solved_seeds(self, among_first: int | None = None) -> list[int]:
        """Seeds of the solved drops (:data:`SOLVED`), in seed order; with ``among_first``, only
        those among the library's first ``among_first`` seeds."""
        order = np.argsort(self.rows["seed"], kind="stable")[:among_first]
        return [int(s) for s in self.rows["seed"][order[np.isin(self.rows["status"][order], SOLVED)]]]

    def add(self, records: list[PlanRecord]) -> None:
        """Append records, padding the trajectories to a common length."""
        if not records:
            return
        r = self.rows
        n_max = max([int(e.n) for e in records] + ([r["tau"].shape[1]] if len(self) else []))
        tau_new = np.zeros((len(records), n_max, 2), np.float32)
        x_new = np.zeros((len(records), n_max + 1, 11), np.float32)
        for i, e in enumerate(records):
            tau_new[i, : e.n] = e.tau
            x_new[i, : e.n + 1] = e.x
        tau_old = np.zeros((len(self), n_max, 2), np.float32)
        x_old = np.zeros((len(self), n_max + 1, 11), np.float32)
        if len(self):
            tau_old[:, : r["tau"].shape[1]] = r["tau"]
            x_old[:, : r["x"].shape[1]] = r["x"]
        rows = {}
        for name in fmt.ROWS:
            if name in ("tau", "x"):
                continue
            values = [getattr(e, name) for e in records]
            new = fmt.names(values) if name in ("status", "stage") else np.asarray(values, dtype=r[name].dtype)
            rows[name] = np.concatenate([r[name], new])
        rows["tau"], rows["x"] = np.concatenate([tau_old, tau_new]), np.concatenate([x_old, x_new])
        self._set_rows(rows)

    def before(self, seed: int) -> PlanLibrary:
        """The entries of seeds below ``seed`` (what an earlier batch of a build had)."""
        keep = self.rows["seed"] < seed
        return PlanLibrary(self.header, {name: v[keep] for name, v in self.rows.items()}, self.path, self.k)

    # ------------------------------------------------------------------ warm starts
    def applies_to(self, drop: Drop) -> bool:
        target = drop.target  # a library holds face targets that leave the hinges free
        return drop.at_rest and target.yaw_free and not target.fixes_hinges and target.face == self.header["target"]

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
        if not fmt.same(self.header["ocp"], settings):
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
        stage = str(r["stage"][i])
        return Solution(
            status=str(r["status"][i]),
            t=np.r_[0.0, np.cumsum(dts)],
            x=r["x"][i, : n + 1].astype(float),
            tau=r["tau"][i, :n].astype(float),
            orientation_error_deg=float(r["orientation_error_deg"][i]),
            max_final_rate=float(r["max_final_rate"][i]),
            clearance=float(r["clearance"][i]),
            energy=float(r["energy"][i]),
            cost=math.nan,
            message=f"stored in the plan library (seed {int(r['seed'][i])})",
            terminal=terminal,
            stage=stage if stage in STAGES else "",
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
        solved = np.isin(r["status"], SOLVED)
        times = r["solve_time"]
        return {
            "drops": len(self),
            "status": {s: int(np.sum(r["status"] == s)) for s in STATUSES},
            "solved_by_stage": {s: int(np.sum((r["stage"] == s) & solved)) for s in STAGES},
            "solve_time_median_s": float(np.median(times)) if len(times) else math.nan,
            "solve_time_p95_s": float(np.percentile(times, 95)) if len(times) else math.nan,
            "header": self.header,
        }
