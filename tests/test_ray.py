"""The Ray backend: clear errors when it cannot start, and the same results as local processes.

The error tests come first: they need Ray not started in this process."""

from __future__ import annotations

import functools
import sys

import numpy as np
import pytest

import twinbody_gym.library.build as library_build
from twinbody_gym import parallel
from twinbody_gym.library import DEFAULT_LIBRARY, LIBRARY_SEED_BASE, PlanLibrary
from twinbody_gym.parallel import BackendError, ProcessBackend, RayBackend

ray = pytest.importorskip("ray")  # the optional extra: pip install "twinbody-gym[ray]"


def _scaled(factor: int, items: list[int]) -> list[int]:
    return [factor * i for i in items]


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


@pytest.fixture(scope="module")
def local_ray():
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import tests/
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_the_ray_backend_keeps_the_order(local_ray) -> None:
    items = list(range(11))
    with RayBackend() as backend:
        assert backend.map(functools.partial(_scaled, 3), items, chunk=3, progress=False) == [3 * i for i in items]


def test_a_library_built_on_ray_has_the_rows_of_the_process_pool(local_ray, tmp_path) -> None:
    # Library seeds 0 and 2 are slow to solve (73 s and 2.5 s in the shipped build): they are taken
    # from the shipped library, so each build solves seeds 1, 3 and 4, in two batches.
    shipped = PlanLibrary.load(DEFAULT_LIBRARY)
    keep = np.isin(shipped.rows["seed"], [LIBRARY_SEED_BASE, LIBRARY_SEED_BASE + 2])
    start = PlanLibrary(shipped.header, {k: v[keep] for k, v in shipped.rows.items()})
    built = {}
    for name, backend in (("processes", ProcessBackend(2)), ("ray", RayBackend())):
        start.save(tmp_path / f"{name}.npz")
        built[name] = library_build.build(tmp_path / f"{name}.npz", 5, batch=3, jit=False, progress=False, backend=backend)
    assert len(built["ray"]) == len(built["processes"]) == 5
    for name in ("seed", "status", "stage", "n", "tau", "x", "energy", "orientation_error_deg"):
        np.testing.assert_array_equal(built["ray"].rows[name], built["processes"].rows[name], err_msg=name)
