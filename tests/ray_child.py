"""The Ray half of tests/test_ray.py, in a process of its own.

When Ray marks a local node dead (a raylet killed, or heartbeats missed on a loaded machine) it
ends the driver process at once, exit 1 and no traceback: run here, that ends this process and
not the test session, which reports it.

    python tests/ray_child.py OUT.npz DROPS BATCH

Starts a local cluster through ``RayBackend`` (2 CPUs), prints one JSON line with the order check,
then extends the library ``OUT.npz`` to ``DROPS`` drops on Ray. Exit 0: done; exit 3: the
project's code raised; exit 4: Ray itself failed (tracebacks on stderr).
"""

from __future__ import annotations

import functools
import json
import sys
import traceback
from pathlib import Path

import ray

import twinbody_gym.library.build as library_build
from twinbody_gym.parallel import RayBackend

FAILED = 3  # the project's code raised
RAY_FAILED = 4  # Ray itself failed under the tasks: a raylet or worker died, a node marked dead


def scaled(factor: int, items: list[int]) -> list[int]:
    return [factor * i for i in items]


def main(out: Path, drops: int, batch: int) -> int:
    with RayBackend(num_cpus=2) as backend:
        try:
            order = backend.map(functools.partial(scaled, 3), list(range(11)), chunk=3, progress=False)
            print(json.dumps({"order": order}), flush=True)
            library_build.build(out, drops, batch=batch, jit=False, progress=False, backend=backend)
        except Exception as err:
            traceback.print_exc()
            ray_own = isinstance(err, ray.exceptions.RayError) and not isinstance(err, ray.exceptions.RayTaskError)
            return RAY_FAILED if ray_own else FAILED
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])))
