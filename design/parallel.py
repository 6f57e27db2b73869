"""A parallel search's evaluations as Ray tasks (design.search's Mapper), on a Ray cluster of
this machine or one that `ray start` set up across machines.

Each evaluation is one task. A task whose worker dies (a killed process, a lost node) is run
again by Ray, up to MAX_RETRIES times, and only its one result reaches the driver, which alone
writes the record: an evaluation is recorded once. An exception raised by the fitness itself
is not retried (it would raise again) and stops the search, as it stops a sequential one.

Every node needs this project installed (the tasks import it) and the search folder at the same
path, on a file system shared with the driver: the fine-tunes write there and the driver reads
the best one's policy back.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import ray

from design.search import Job, timed

MAX_RETRIES = 3  # runs of a task whose worker died, beyond the first


@contextlib.contextmanager
def ray_cluster(address: str | None = None, num_cpus: int | None = None) -> Iterator[None]:
    """Joins the Ray cluster at `address` ("HEAD:6379"), or starts one on this machine with
    `num_cpus` CPUs (default: all its cores), for the block; a cluster this process has already
    joined is used as it is and left running."""
    if ray.is_initialized():
        yield
        return
    if address is not None:
        ray.init(address=address)
    else:
        ray.init(num_cpus=num_cpus or os.cpu_count(), include_dashboard=False)
    try:
        yield
    finally:
        ray.shutdown()


def ray_map(fitness, jobs: list[Job], num_gpus: float = 0) -> Iterator[tuple[int, dict, float]]:
    """(index, result, wall_s) of each job as its task finishes, in any order; each task holds
    one CPU, or `num_gpus` GPUs. Tasks still running when the caller stops are cancelled."""
    shared = ray.put(fitness)  # sent to the cluster once, not once per task
    task = _evaluate.options(num_gpus=num_gpus, max_retries=MAX_RETRIES)
    pending = {task.remote(shared, xi, index): index for index, xi in jobs}
    try:
        while pending:
            [ref], _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(ref)
            yield (index, *ray.get(ref))
    finally:
        for ref in pending:
            ray.cancel(ref)


@ray.remote
def _evaluate(fitness, xi, index: int) -> tuple[dict, float]:
    return timed(fitness, xi, index)
