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
        task = ray.remote(num_cpus=cpus_per_run, max_retries=0)(train_and_evaluate)
        pending = {task.remote(run): run for run in runs}
        while pending:
            [ref], _ = ray.wait(list(pending), num_returns=1)
            run = pending.pop(ref)
            try:
                yield run, ray.get(ref)
            except ray.exceptions.RayTaskError as exc:  # the run's own exception, without Ray's remote traceback
                yield run, exc.cause if isinstance(exc.cause, BaseException) else exc.as_instanceof_cause()
            except ray.exceptions.UnserializableException as exc:  # an error that does not pickle:
                yield run, RuntimeError(str(exc).strip().splitlines()[-1])  # its last line, "Type: message"
    finally:
        ray.shutdown()
