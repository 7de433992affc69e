"""The Ray backend: clear errors when it cannot start, and the same results as local processes.

Ray runs in a child process (``tests/ray_child.py``): a local cluster that dies ends its driver
with it, and this way that driver is not the test session."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import ray_child

import twinbody_gym.library.build as library_build
from twinbody_gym import parallel
from twinbody_gym.library import DEFAULT_LIBRARY, LIBRARY_SEED_BASE, PlanLibrary
from twinbody_gym.parallel import BackendError, ProcessBackend

pytest.importorskip("ray")  # the optional extra: pip install "twinbody-gym[ray]"

CHILD = Path(ray_child.__file__)


def test_a_cluster_that_does_not_answer_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    argv = ["build", "--out", str(tmp_path / "x.npz"), "--drops", "2", "--backend", "ray", "--address", "127.0.0.1:9"]
    assert library_build.main(argv) == 2
    out = capsys.readouterr().out.strip()
    assert out == "error: no Ray cluster answers at 127.0.0.1:9; start one (ray start --head) or fix --address"


def test_without_the_ray_extra_the_error_says_what_to_install(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
    with pytest.raises(BackendError, match=r'pip install "twinbody-gym\[ray\]"'):
        parallel.make_backend("ray")
    with pytest.raises(BackendError, match="--address is for --backend ray"):
        parallel.make_backend("process", address="auto")


def _on_ray(out: Path, drops: int, batch: int) -> list[int]:
    """``tests/ray_child.py`` in a process of its own; the order check's result. A cluster that dies
    under it (the driver gone with no traceback of ours) skips, saying how and with Ray's own log."""
    proc = subprocess.run(
        [sys.executable, str(CHILD), str(out), str(drops), str(batch)],
        capture_output=True, text=True, timeout=900, cwd=CHILD.parents[1],
    )  # fmt: skip
    if proc.returncode == ray_child.FAILED:
        pytest.fail(f"the project's code raised on Ray:\n{proc.stderr}")
    if proc.returncode != 0:
        logs = sorted(Path("/tmp/ray/session_latest/logs").glob("raylet*.*"))
        ray_log = "".join(
            f"\n--- {p.name}\n" + "".join(p.read_text(errors="replace").splitlines(True)[-15:]) for p in logs
        )
        pytest.skip(
            f"the local Ray cluster died here (exit {proc.returncode}):\n{proc.stderr[-2000:]}{ray_log[-3000:]}"
        )
    reports = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert reports, f"ray_child.py printed no report:\n{proc.stdout}\n{proc.stderr}"
    return reports[0]["order"]


def test_a_library_built_on_ray_has_the_rows_of_the_process_pool(tmp_path) -> None:
    # Library seeds 0 and 2 are slow to solve (73 s and 2.5 s in the shipped build): they are taken
    # from the shipped library, so each build solves seeds 1, 3 and 4, in two batches.
    shipped = PlanLibrary.load(DEFAULT_LIBRARY)
    keep = np.isin(shipped.rows["seed"], [LIBRARY_SEED_BASE, LIBRARY_SEED_BASE + 2])
    start = PlanLibrary(shipped.header, {k: v[keep] for k, v in shipped.rows.items()})
    for name in ("processes", "ray"):
        start.save(tmp_path / f"{name}.npz")
    processes = library_build.build(
        tmp_path / "processes.npz", 5, batch=3, jit=False, progress=False, backend=ProcessBackend(2)
    )
    order = _on_ray(tmp_path / "ray.npz", 5, 3)
    assert order == [3 * i for i in range(11)]  # the Ray backend keeps the order of the items
    ray_built = PlanLibrary.load(tmp_path / "ray.npz")
    assert len(ray_built) == len(processes) == 5
    for name in ("seed", "status", "stage", "n", "tau", "x", "energy", "orientation_error_deg"):
        np.testing.assert_array_equal(ray_built.rows[name], processes.rows[name], err_msg=name)
