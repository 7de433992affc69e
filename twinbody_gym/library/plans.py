"""A library of solved drops: the solver's cache of plans and its warm starts from neighbours.

Why it works (``docs/paper-reading.md`` section 4): gravity is vertical and nothing in the fall
depends on a turn about the vertical, so a drop released at rest with a goal is decided, up to such
a turn, by the rotation the L-body must make and by the two hinge angles and the release height.
For a **face goal** (free about the vertical) that rotation is set by the direction of gravity in
the L-body frame at release (a unit vector) and the face; for an **orientation goal** by
``R_0ᵀ R*``, the goal orientation seen from the L-body at release (the same for a drop and its
goal turned together about the vertical). Torques do not depend on the turn either: rolled out from
the new drop's own initial state they turn the trajectory with it. So the library keys each solved
drop by its goal's fixed part (the face, or that the whole orientation is fixed; the hinge angles it
fixes) and, among the drops with the same, by that descriptor: a new drop takes the torques of its
nearest neighbours with its goal.

Two more symmetries:

* **Mirror.** The plates and the hinge ranges are symmetric under the reflection ``x_L → -x_L``
  (:mod:`twinbody_gym.symmetry`: diagonal inertia, ``θR2`` range symmetric about 0): it keeps
  ``θR1`` and the torque ``τx``, changes the sign of ``θR2`` and ``τy``, maps gravity
  ``(gx, gy, gz)`` to ``(-gx, gy, gz)`` in the L frame and a goal to its mirror image (``side_left``
  to ``side_right``, the other faces to themselves; ``R_0ᵀR* → M R_0ᵀR* M``). A drop's mirror image
  is solved by the mirrored torques (tested in both models, ``tests/test_library.py``), so each
  entry serves two drops.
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

from twinbody_gym import posture
from twinbody_gym.cases import Drop
from twinbody_gym.goals import GOAL_KINDS, goal_vector
from twinbody_gym.ids import ENV_ID, GOAL_ENV_ID, SAME_DROPS_AS
from twinbody_gym.library import format as fmt
from twinbody_gym.library.format import LibraryError, PlanRecord
from twinbody_gym.observation import Goal
from twinbody_gym.ocp import STAGES, STATUSES, LandingOCP, Solution, TerminalSet
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array
from twinbody_gym.symmetry import mirror_goal, mirror_posture

#: The libraries shipped with the package, by env id: drops of the env at its default parameters.
DEFAULT_LIBRARIES = {
    ENV_ID: Path(__file__).parent.parent / "data" / f"plans_{ENV_ID}.npz",
    GOAL_ENV_ID: Path(__file__).parent.parent / "data" / f"plans_{GOAL_ENV_ID}.npz",
}
#: ``TwinBody-v0``'s library (the default wherever an env id is not given).
DEFAULT_LIBRARY = DEFAULT_LIBRARIES[ENV_ID]


def shipped_library(env_id: str) -> Path:
    """The library file shipped for ``env_id``: its own (:data:`DEFAULT_LIBRARIES`), else ``TwinBody-v0``'s."""
    return DEFAULT_LIBRARIES.get(env_id, DEFAULT_LIBRARY)
#: The statuses of a plan that meets its terminal set: the drops warm starts and training come from.
SOLVED = ("optimal", "feasible")
#: Neighbour distance: radians of rotation (gravity direction or ``R_0ᵀR*``) and of hinge angles,
#: plus this many per metre of height.
HEIGHT_WEIGHT = 1.0
#: Neighbours farther than this are not handed to the solver as starts: each failed start costs a
#: hard NLP (up to 100 IPOPT iterations). On the goal env's 200 bench drops (0.9.0,
#: ``bench/expert_solve.py --env TwinBody-Goal-v0``) the library stage solved 5 of the 63 drops whose
#: nearest solved neighbour was farther, 90 of the 137 nearer; on ``TwinBody-v0``'s report drops
#: no neighbour is that far (the nearest at most 1.27).
MAX_NEIGHBOUR_DISTANCE = 1.5
#: Goals whose vectors differ by less than this are the same goal (the face, the hinge angles).
GOAL_TOLERANCE = 1e-6
#: Drops whose descriptors differ by less than this are the same drop (:meth:`PlanLibrary.stored`).
SAME_DROP = 1e-9


@dataclass(frozen=True)
class Descriptors:
    """What decides drops with goals, up to a turn about the vertical (see the module docstring),
    for ``n`` drops at once: the goal's fixed part (the key), then the descriptor.

    Attributes:
        yaw_free: (n,) the goal is a face goal.
        down: (n, 3) the L-frame direction that a face goal puts down (its face's outward normal).
        hinges_fixed: (n,) the goal fixes the hinge angles; ``goal_theta_R`` (n, 2) to these.
        gravity_L: (n, 3) gravity in the L frame at release.
        R_rel: (n, 3, 3) ``R_0ᵀ R*``, the goal orientation seen from the L-body at release.
        theta_R: (n, 2) the hinge angles at release; ``height``: (n,) the release height.
        R_0: (n, 3, 3) the L-body orientation at release (which the descriptor leaves out: the turn
            about the vertical).
    """

    yaw_free: Array
    down: Array
    hinges_fixed: Array
    goal_theta_R: Array
    gravity_L: Array
    R_rel: Array
    theta_R: Array
    height: Array
    R_0: Array

    @classmethod
    def of(cls, postures: Array, heights: Array, goals: Array) -> Descriptors:
        postures, goals = np.atleast_2d(postures), np.atleast_2d(goals)
        R0 = np.array([posture.euler123_to_matrix(q[:3]) for q in postures]).reshape(-1, 3, 3)
        R_goal = goals[:, Goal.R].reshape(-1, 3, 3)
        down = np.array([0.0, 0.0, -1.0])
        return cls(
            yaw_free=goals[:, Goal.yaw_free] > 0.5,
            down=np.einsum("nij,i->nj", R_goal, down),  # R*ᵀ (0, 0, -1)
            hinges_fixed=goals[:, Goal.hinges_fixed] > 0.5,
            goal_theta_R=goals[:, Goal.theta_R],
            gravity_L=np.einsum("nij,i->nj", R0, down),
            R_rel=np.einsum("nji,njk->nik", R0, R_goal),
            theta_R=postures[:, 3:5],
            height=np.atleast_1d(np.asarray(heights, dtype=float)),
            R_0=R0,
        )

    def same_goal(self, q: Descriptors) -> Array:
        """(n,) which of these drops have the goal of the one drop ``q`` (up to a turn about the vertical)."""
        same = (self.yaw_free == q.yaw_free[0]) & (self.hinges_fixed == q.hinges_fixed[0])
        if q.hinges_fixed[0]:
            same &= np.all(np.abs(self.goal_theta_R - q.goal_theta_R[0]) < GOAL_TOLERANCE, axis=1)
        if q.yaw_free[0]:
            same &= np.all(np.abs(self.down - q.down[0]) < GOAL_TOLERANCE, axis=1)
        return same

    def rotation_distance(self, q: Descriptors) -> Array:
        """(n,) angle (rad) between the rotations these drops and ``q`` ask of the L-body: between the
        gravity directions for a face goal, the geodesic angle between the ``R_0ᵀR*`` otherwise."""
        if q.yaw_free[0]:
            g = q.gravity_L[0]
            return np.arctan2(np.linalg.norm(np.cross(self.gravity_L, g), axis=1), self.gravity_L @ g)
        chord = np.linalg.norm(self.R_rel - q.R_rel[0], axis=(1, 2))  # = 2√2 sin(angle/2), exact near 0
        return 2.0 * np.arcsin(np.clip(chord / (2.0 * math.sqrt(2.0)), 0.0, 1.0))

    def distance(self, q: Descriptors) -> Array:
        """(n,) the neighbour distance to ``q``: rotation + hinge angles (rad) + height (per :data:`HEIGHT_WEIGHT`)."""
        hinge = np.abs(self.theta_R - q.theta_R[0]).sum(axis=1)
        return self.rotation_distance(q) + hinge + HEIGHT_WEIGHT * np.abs(self.height - q.height[0])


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
        u = self._usable
        self._descriptors = Descriptors.of(rows["posture"][u], rows["height"][u], rows["goal"][u])

    # ------------------------------------------------------------------ files
    @staticmethod
    def header_for(
        ocp: LandingOCP, env_id: str, target: str | None, seed_base: int = fmt.LIBRARY_SEED_BASE
    ) -> dict[str, Any]:
        """The header of a library solved by ``ocp`` on drops of ``env_id``, all with the face target
        ``target``, or (``None``) each with its own goal."""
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
        """Read a library (format version 1 to 3); with ``params``, ``control_period`` or ``target``
        given, refuse one solved for others (:class:`LibraryError` naming the file and the mismatch;
        a library of many goals serves any ``target`` face among them)."""
        path = Path(path)
        header, rows = fmt.read(path)
        library = cls(header, rows, path)
        library.check(params, control_period, target)
        library._drop_corrupt_rows()
        return library

    @classmethod
    def for_env(cls, path: str | Path, env: Any) -> PlanLibrary:
        """The library at ``path`` for a made env: refused unless it was solved for the env's id (or
        the env whose drops it draws, :data:`~twinbody_gym.ids.SAME_DROPS_AS`),
        parameters, control period and (a single-target library) the env's face target."""
        base = env.unwrapped
        env_id = env.spec.id if env.spec is not None else "this env"
        library = cls.load(path, base.params, base.dt, base.default_target.face)
        if library.header["env_id"] not in (env_id, SAME_DROPS_AS.get(env_id)):
            raise LibraryError(f"{path} holds drops of {library.header['env_id']}, not of {env_id}")
        return library

    @classmethod
    def default(
        cls, params: TwinBodyParams, control_period: float, target: str | None, env_id: str = ENV_ID
    ) -> PlanLibrary | None:
        """The library shipped for ``env_id`` (:func:`shipped_library`) if it fits ``params``,
        ``control_period`` and ``target``, else None (with a warning that says why)."""
        try:
            return cls.load(shipped_library(env_id), params, control_period, target)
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
        """Write (format version 3) atomically; never over a larger library."""
        fmt.write(Path(path), self.header, self.rows)

    def __len__(self) -> int:
        return len(self.rows["seed"])

    @property
    def terminal(self) -> TerminalSet | None:
        """The terminal set its drops were solved for (``None``: each goal's default set, a library
        of many goals). An expert that flies its plans without solving again must have the same."""
        recorded = self.header["ocp"].get("terminal")
        return None if recorded is None else TerminalSet(**recorded)

    @property
    def criterion(self) -> TerminalSet | None:
        """A library of many goals: the margins of its goals whose terminal set is the success
        criterion (:meth:`TerminalSet.for_target`), where they are not the default (``None``)."""
        recorded = self.header["ocp"].get("criterion")
        return None if recorded is None else TerminalSet(**recorded)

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
        """Whether the library can serve ``drop``: released at rest (zero angular momentum, what its
        descriptors assume) and with a goal that some solved entry, or its mirror image, has."""
        return bool(drop.at_rest and len(self._usable) and any(self._queries(drop, self._descriptors)))

    def _queries(self, drop: Drop, rows: Descriptors) -> list[tuple[bool, Descriptors, Array]]:
        """The drop and its mirror image as queries: ``(mirrored, descriptors, rows with its goal)``,
        those with any such row."""
        goal = goal_vector(drop.target)
        out = []
        for mirrored in (False, True):
            q = (mirror_posture(drop.posture), mirror_goal(goal)) if mirrored else (drop.posture, goal)
            d = Descriptors.of(q[0], drop.height, q[1])
            same = rows.same_goal(d)
            if same.any():
                out.append((mirrored, d, same))
        return out

    def neighbours(self, drop: Drop, k: int | None = None) -> list[Neighbour]:
        """The ``k`` solved entries with the drop's goal nearest to it (and those with its mirror
        image's goal nearest to its mirror image)."""
        if not drop.at_rest or len(self._usable) == 0:
            return []
        rows = self._descriptors
        best: dict[int, Neighbour] = {}
        for mirrored, q, same in self._queries(drop, rows):
            candidates = np.flatnonzero(same)
            d = rows.distance(q)[candidates]
            for j in np.argsort(d, kind="stable")[: k or self.k]:
                i = int(self._usable[candidates[j]])
                if i not in best or d[j] < best[i].distance:
                    best[i] = Neighbour(i, mirrored, float(d[j]))
        return sorted(best.values(), key=lambda nb: nb.distance)[: k or self.k]

    def _same_settings(self, settings: dict[str, Any], drop: Drop) -> bool:
        """Whether the library's drops were solved with these OCP ``settings`` for ``drop``'s goal
        (a library of many goals records ``terminal: None``: each goal's default set)."""
        mine = dict(self.header["ocp"])
        if mine.get("terminal") is None:
            mine["terminal"] = TerminalSet.for_target(drop.target, self.criterion).to_dict()
        return fmt.same(mine, settings)

    def stored(self, drop: Drop, settings: dict[str, Any], dts: Array, terminal: TerminalSet) -> Solution | None:
        """The library's own solved plan of ``drop`` if it holds that very drop and goal, solved with
        these OCP ``settings`` on the intervals ``dts``; else None. A library is then a cache of
        solutions: the expert flies a library drop without solving it again. (The very drop: its
        plan's states are in the world frame, so a drop turned about the vertical is not served.)"""
        if not drop.at_rest or len(self._usable) == 0 or not self._same_settings(settings, drop):
            return None
        rows, r = self._descriptors, self.rows
        q = Descriptors.of(drop.posture, drop.height, goal_vector(drop.target))
        same = (
            rows.same_goal(q)
            & (np.linalg.norm(rows.R_0 - q.R_0[0], axis=(1, 2)) < SAME_DROP)
            & (rows.rotation_distance(q) < SAME_DROP)
            & np.all(np.abs(rows.theta_R - q.theta_R[0]) < SAME_DROP, axis=1)
            & (np.abs(rows.height - q.height[0]) < SAME_DROP)
            & (r["n"][self._usable] == len(dts))
        )
        if not same.any():
            return None
        i = int(self._usable[np.argmax(same)])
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
            hinge_error_deg=float(r["hinge_error_deg"][i]),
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
        """Torque sequences for ``drop`` on the intervals ``dts``: its nearest solved neighbours', those
        within :data:`MAX_NEIGHBOUR_DISTANCE`."""
        return [self.torques(nb, dts) for nb in self.neighbours(drop) if nb.distance <= MAX_NEIGHBOUR_DISTANCE]

    def summary(self) -> dict[str, Any]:
        """Counts by status, goal kind and stage, solve times, the header."""
        r = self.rows
        solved = np.isin(r["status"], SOLVED)
        times = r["solve_time"]
        face, hinges = r["goal"][:, Goal.yaw_free] > 0.5, r["goal"][:, Goal.hinges_fixed] > 0.5
        kinds = np.where(face, "face", "orientation").astype(object) + np.where(hinges, "_hinge", "")
        return {
            "drops": len(self),
            "status": {s: int(np.sum(r["status"] == s)) for s in STATUSES},
            "solved_by_goal_kind": {k: f"{int(np.sum(solved & (kinds == k)))}/{int(np.sum(kinds == k))}" for k in GOAL_KINDS},
            "solved_by_stage": {s: int(np.sum((r["stage"] == s) & solved)) for s in STAGES},
            "solve_time_median_s": float(np.median(times)) if len(times) else math.nan,
            "solve_time_p95_s": float(np.percentile(times, 95)) if len(times) else math.nan,
            "header": self.header,
        }
