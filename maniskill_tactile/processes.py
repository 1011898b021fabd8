"""Worker processes of the multi-process stages (collection, evaluation)."""

import multiprocessing as mp
import queue


def next_result(results: mp.Queue, processes: list, who: str):
    """The next item on `results`; raises RuntimeError naming `who` when a process died first."""
    while True:
        try:
            return results.get(timeout=1.0)
        except queue.Empty:
            dead = [p for p in processes if p.exitcode not in (None, 0)]
            if dead:
                raise RuntimeError(f"{who} exited with code {dead[0].exitcode}") from None
