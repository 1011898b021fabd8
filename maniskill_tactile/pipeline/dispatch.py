"""Running the grid's independent train + evaluate runs: one after the other in this process
(inline), in worker processes, or as Ray tasks (a local Ray instance, or a cluster's address).

Every mode calls the same `steps.train_and_evaluate`, which writes into the run folder, so a
cluster needs that folder on a file system all its nodes share. Results come back as each run
finishes; a run that fails is reported with its error and the others go on.
"""

from __future__ import annotations

import multiprocessing as mp
import re
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed

from maniskill_tactile.pipeline.plan import TrainRun
from maniskill_tactile.pipeline.steps import train_and_evaluate

DISPATCH_MODES = ("ray", "processes", "inline")
RAY_ADDRESS = re.compile(r"auto|local|(ray://)?[\w.\-\[\]:]+:\d+")  # what ray.init(address=...) takes


def check_dispatch(mode: str, workers: int, ray_address: str | None = None) -> None:
    if mode not in DISPATCH_MODES:
        raise ValueError(f"--dispatch={mode!r} is not allowed; allowed: {', '.join(DISPATCH_MODES)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers={workers!r} is not allowed; it must be an integer >= 1")
    if mode == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ValueError("--dispatch ray needs the package ray (in requirements.lock); "
                             "install it or use --dispatch processes") from None
    if ray_address is not None and (mode != "ray" or not RAY_ADDRESS.fullmatch(ray_address)):
        raise ValueError(f"--ray-address={ray_address!r} is not allowed; it takes auto, local, HOST:PORT or "
                         f"ray://HOST:PORT, with --dispatch ray")


def dispatch(runs: list[TrainRun], mode: str, workers: int, cpus_per_run: int,
             ray_address: str | None = None) -> Iterator[tuple[TrainRun, list[dict] | BaseException]]:
    """Yield (run, its step records) as runs finish, or (run, the exception it raised)."""
    if not runs:
        return
    if mode == "inline":
        for run in runs:
            try:
                yield run, train_and_evaluate(run)
            except (RuntimeError, ValueError) as exc:
                yield run, exc
    elif mode == "processes":
        yield from _processes(runs, workers)
    else:
        yield from _ray(runs, workers, cpus_per_run, ray_address)


def _processes(runs: list[TrainRun], workers: int):
    # forkserver, not fork: this process may hold a renderer (a forked child hangs); the pool's
    # workers are not daemons, so a run can start its own env and evaluation processes
    with ProcessPoolExecutor(max_workers=min(workers, len(runs)), mp_context=mp.get_context("forkserver")) as pool:
        futures = {pool.submit(train_and_evaluate, run): run for run in runs}
        for future in as_completed(futures):
            exc = future.exception()
            yield futures[future], exc if exc is not None else future.result()


def _ray(runs: list[TrainRun], workers: int, cpus_per_run: int, address: str | None):
    import ray

    if address is None:  # a local instance sized for `workers` runs at once
        ray.init(num_cpus=workers * cpus_per_run, include_dashboard=False)
    else:
        ray.init(address=address)
    try:
        yield from ray_tasks(train_and_evaluate, runs, cpus_per_run)
    finally:
        ray.shutdown()


def ray_tasks(function, items: list, cpus_per_item: int) -> Iterator[tuple[object, object | BaseException]]:
    """On a started Ray instance: `function(item)` as one task per item; yield (item, its result)
    as each finishes, or (item, the exception it raised), as a worker process's would be."""
    import ray

    task = ray.remote(num_cpus=cpus_per_item, max_retries=0)(function)
    pending = {task.remote(item): item for item in items}
    while pending:
        [ref], _ = ray.wait(list(pending), num_returns=1)
        item = pending.pop(ref)
        try:
            yield item, ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            if isinstance(exc.cause, BaseException) and not isinstance(exc.cause, ray.exceptions.RayError):
                yield item, exc.cause  # the item's own exception, without Ray's remote traceback
            else:  # Ray's stand-in for an exception that did not pickle in the worker
                yield item, _last_line(exc.cause or exc)
        except ray.exceptions.UnserializableException as exc:  # one that pickled but does not unpickle here
            yield item, _last_line(exc)


def _last_line(exc: BaseException) -> RuntimeError:
    """A Ray report of an exception it could not carry, as its last line: the original's "Type: message"."""
    return RuntimeError(str(exc).strip().splitlines()[-1])
