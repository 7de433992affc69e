"""The plan library's file: a header, one record per solved drop, versions 1 to 3.

A library is an ``.npz`` file (numpy's zip of arrays, read without pickle):

* ``header``: a JSON string: format name and version, package version, the
  :class:`~twinbody_gym.params.TwinBodyParams` and the OCP settings the drops were solved with, the
  env id, the target face (``None`` for a library of many goals) and seed base (:func:`header_for`);
* one array per field of :class:`PlanRecord`, one row per drop (:data:`ROWS`); the trajectories
  ``tau`` and ``x`` are zero-padded to the longest horizon (float32).

Version 3 (0.9.0) stores each drop's goal (:class:`~twinbody_gym.observation.Goal` vector, 13), so
that one library holds the drops of ``TwinBody-Goal-v0``, each with its own goal; its header's
``target`` is then ``None`` and its OCP settings' ``terminal`` is ``None`` (each goal's default,
:meth:`~twinbody_gym.ocp.TerminalSet.for_target`), with the margins of the goals whose set is the
success criterion under ``criterion`` where they are not the default (since 0.18.0: libraries of
labels, ``library build --max-error-deg``; absent in older files, which read as the default).
Version 2 (0.7.0) stores a record's ``status`` and ``stage`` by name (strings); its drops all
have the header's face target. Version 1 (0.5.0 to 0.6.0, the shipped library among them) stored
them as indices into the tuples of that time, :data:`V1_STATUSES` and :data:`V1_STAGES`, frozen
here: reordering the solver's stages can no longer relabel a file. All three are read; version 3 is written.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from twinbody_gym import __version__, posture
from twinbody_gym.cases import Drop
from twinbody_gym.goals import goal_vector
from twinbody_gym.observation import Goal
from twinbody_gym.ocp import LandingOCP, Solution
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.params import same_values as same
from twinbody_gym.posture import Array
from twinbody_gym.seeds import LIBRARY_SEED_BASE
from twinbody_gym.targets import face_target

FORMAT = "twinbody_gym.plan_library"
FORMAT_VERSION = 3
READS_VERSIONS = (1, 2, 3)
#: Version 1's status and stage indices (the solver's tuples as of 0.6.0).
V1_STATUSES = ("optimal", "feasible", "infeasible", "failed")
V1_STAGES = ("warm_start", "library", "soft", "continuation", "loops", "relaxed")
_NAME_DTYPE = "<U16"


class LibraryError(ValueError):
    """A library file that cannot be used: missing, unreadable, of another format, or solved for
    other parameters or settings than asked for."""


def gravity_in_L(theta_L: Array) -> Array:
    """Direction of gravity (unit vector) in the L-body frame for the paper's angles ``θL1..3``."""
    return posture.euler123_to_matrix(theta_L).T @ np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class PlanRecord:
    """One solved drop, as a library stores it.

    Attributes:
        seed: ``env.reset(seed=seed)`` of the library's env id gives the drop.
        height: release height (m).
        posture: paper angles ``[θL1..3, θR1, θR2]`` at release (rad).
        gravity_L: direction of gravity in the L-body frame (the descriptor's first part).
        status: the plan's :attr:`~twinbody_gym.ocp.Solution.status`; infeasible drops keep their
            best soft plan.
        n: shooting intervals.
        t_f: horizon (s).
        tau: torques (N·m), shape (n, 2).
        x: model states at the nodes, shape (n+1, 11).
        energy, orientation_error_deg, max_final_rate, clearance, iterations, solve_time: the
            plan's figures (see :class:`~twinbody_gym.ocp.Solution`).
        stage: the cascade stage that made the plan (``""`` if none).
        goal: the drop's goal, its :func:`~twinbody_gym.goals.goal_vector` (13).
        hinge_error_deg: the plan's final hinge angle error to the goal (degrees; 0 where it leaves
            the hinges free).
    """

    seed: int
    height: float
    posture: Array
    gravity_L: Array
    status: str
    n: int
    t_f: float
    tau: Array
    x: Array
    energy: float
    orientation_error_deg: float
    max_final_rate: float
    clearance: float
    iterations: int
    solve_time: float
    stage: str
    goal: Array
    hinge_error_deg: float

    @classmethod
    def from_solution(cls, seed: int, drop: Drop, sol: Solution) -> PlanRecord:
        return cls(
            seed=seed,
            height=drop.height,
            posture=np.asarray(drop.posture, dtype=float),
            gravity_L=gravity_in_L(drop.posture[:3]),
            status=sol.status,
            n=len(sol.tau),
            t_f=float(sol.t[-1]),
            tau=sol.tau,
            x=sol.x,
            energy=sol.energy,
            orientation_error_deg=sol.orientation_error_deg,
            max_final_rate=sol.max_final_rate,
            clearance=sol.clearance,
            iterations=sol.iterations,
            solve_time=sol.solve_time,
            stage=sol.stage,
            goal=goal_vector(drop.target),
            hinge_error_deg=sol.hinge_error_deg,
        )

    def to_json(self) -> str:
        return json.dumps({k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in self.__dict__.items()})

    @classmethod
    def from_json(cls, line: str) -> PlanRecord:
        data = json.loads(line)
        return cls(**{k: np.asarray(v, dtype=float) if isinstance(v, list) else v for k, v in data.items()})


#: The arrays of a library file, one per record field.
ROWS = tuple(f.name for f in fields(PlanRecord))
#: The arrays that version 3 added (earlier versions' drops have the header's face target, hinges free).
V3_ROWS = ("goal", "hinge_error_deg")


def empty_rows() -> dict[str, Array]:
    rows: dict[str, Array] = {name: np.zeros((0,)) for name in ROWS}
    rows.update(posture=np.zeros((0, 5)), gravity_L=np.zeros((0, 3)), tau=np.zeros((0, 0, 2)), x=np.zeros((0, 1, 11)))
    rows.update(goal=np.zeros((0, Goal.size)))
    rows.update({k: rows[k].astype(int) for k in ("seed", "n", "iterations")})
    rows.update(status=np.zeros(0, _NAME_DTYPE), stage=np.zeros(0, _NAME_DTYPE))
    return rows


def names(values: list[str]) -> Array:
    """Status or stage names as a library stores them."""
    return np.asarray(values, dtype=_NAME_DTYPE)


def header_for(ocp: LandingOCP, env_id: str, target: str | None, seed_base: int = LIBRARY_SEED_BASE) -> dict[str, Any]:
    """The header of a library solved by ``ocp`` on drops of ``env_id``, all with the face target
    ``target``, or (``None``) each with its own goal."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "package_version": __version__,
        "env_id": env_id,
        "target": target,
        "seed_base": seed_base,
        "params": ocp.params.to_dict(),
        "ocp": ocp.settings(None if target is None else face_target(target)),
    }


def _from_v1(rows: dict[str, Array]) -> dict[str, Array]:
    """Version 1's indices as names (a stage index of -1, or one out of range, is no stage)."""
    status, stage = rows["status"].astype(int), rows["stage"].astype(int)
    ok = (status >= 0) & (status < len(V1_STATUSES))
    rows["status"] = names([V1_STATUSES[s] if good else "" for s, good in zip(status, ok)])
    rows["stage"] = names([V1_STAGES[s] if 0 <= s < len(V1_STAGES) else "" for s in stage])
    return rows


def read(path: Path) -> tuple[dict[str, Any], dict[str, Array]]:
    """The header and rows of a library file (any version this package reads)."""
    if not path.is_file():
        raise LibraryError(f"plan library {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            version = header.get("format_version")
            if header.get("format") != FORMAT or version not in READS_VERSIONS:
                raise LibraryError(
                    f"plan library {path} has format {header.get('format')!r} version {version!r}; "
                    f"this package reads {FORMAT!r} versions {', '.join(map(str, READS_VERSIONS))}"
                )
            rows = {name: data[name] for name in ROWS if name not in V3_ROWS or version >= 3}
    except LibraryError:
        raise
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise LibraryError(f"plan library {path} is unreadable (truncated or not a library): {err}") from None
    if version == 1:
        rows = _from_v1(rows)
    if version < 3:  # every drop has the header's face target
        rows["goal"] = np.tile(goal_vector(face_target(header["target"])), (len(rows["seed"]), 1))
        rows["hinge_error_deg"] = np.zeros(len(rows["seed"]))
    return header, rows


def stored_drops(path: Path) -> int:
    """How many drops the file at ``path`` holds (0 if it is not a readable library)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return len(data["seed"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError):
        return 0


def write(path: Path, header: dict[str, Any], rows: dict[str, Array]) -> None:
    """Write as the current version, atomically (a temporary file, then a rename); never over a
    larger library."""
    existing = stored_drops(path) if path.exists() else 0
    if existing > len(rows["seed"]):
        raise LibraryError(f"refusing to overwrite {path} ({existing} drops) with a smaller library ({len(rows['seed'])})")
    header = {**header, "format": FORMAT, "format_version": FORMAT_VERSION}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, header=np.array(json.dumps(header)), **rows)
    os.replace(tmp, path)


def check_header(
    header: dict[str, Any],
    where: object,
    params: TwinBodyParams | None = None,
    control_period: float | None = None,
    target: str | None = None,
) -> None:
    """Raise :class:`LibraryError` if the header says the drops were solved for other parameters,
    another control period or another target than these (those given)."""
    if params is not None:
        mine, theirs, differ = header["params"], params.to_dict(), params.differences(header["params"])
        if differ:  # the first, by name
            name = differ[0]
            raise LibraryError(f"{where} was solved for {name}={mine.get(name)!r}, not {theirs.get(name)!r}")
    if control_period is not None and not same(header["ocp"]["control_period"], control_period):
        raise LibraryError(
            f"{where} was solved at a control period of {header['ocp']['control_period']!r} s, not {control_period!r} s"
        )
    if target is not None and header["target"] is not None and header["target"] != target:
        raise LibraryError(f"{where} was solved for target {header['target']!r}, not {target!r}")

