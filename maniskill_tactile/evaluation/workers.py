"""Running an evaluation's episodes in worker processes, one CPU env each.

The jobs go on one queue that every worker takes from; each finished episode's summary comes
back on a result queue (the caller journals it at once). Workers ignore Ctrl-C: the caller
stops them, and only the episodes in flight are lost.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Iterator
from pathlib import Path

from maniskill_tactile.config import EnvConfig
from maniskill_tactile.episodes import run_episode
from maniskill_tactile.evaluation.plan import EpisodeJob
from maniskill_tactile.evaluation.video import write_video
from maniskill_tactile.policies import load_policy
from maniskill_tactile.processes import next_result


def _record_video(base, obs) -> dict:
    return dict(wrist=obs["sensor_data"]["hand_camera"]["rgb"], field=base.tactile_field().clone())


def video_name(job: EpisodeJob) -> str:
    return f"{job.set_name}_s{job.eval_seed}_{job.index:04d}_{job.object_id.replace(':', '_').replace('/', '_')}.mp4"


def run_job(env, policy, job: EpisodeJob, env_config: EnvConfig, video_dir: Path) -> dict:
    """One episode; its summary with the job's key (and the video's file name if rendered)."""
    object_index = env_config.object_ids.index(job.object_id)
    record = run_episode(env, policy, job.env_seed, object_index, _record_video if job.video else None)
    summary = {k: v for k, v in record.summaries[0].items() if k != "object_index"}  # an index into env_config's list
    result = dict(set=job.set_name, eval_seed=job.eval_seed, index=job.index, **summary)
    if job.video:
        steps = {k: record.steps[k][:, 0].cpu().numpy() for k in ("wrist", "field")}
        video_dir.mkdir(parents=True, exist_ok=True)
        write_video(video_dir / video_name(job), steps["wrist"], steps["field"])
        result["video"] = f"{video_dir.name}/{video_name(job)}"
    return result


def worker(policy_spec: str, env_config: EnvConfig, video_dir: Path, jobs: mp.Queue, results: mp.Queue):
    from maniskill_tactile.cpu_env import configure_env_process, freeze_process_objects, make_cpu_env

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    configure_env_process()
    env = make_cpu_env(env_config, obs_mode="rgb")
    freeze_process_objects()
    policy = load_policy(policy_spec, env.unwrapped)
    while (job := jobs.get()) is not None:
        results.put(run_job(env, policy, job, env_config, video_dir))
    env.close()


def run_jobs(policy_spec: str, env_config: EnvConfig, jobs: list[EpisodeJob], workers: int,
             video_dir: Path) -> Iterator[dict]:
    """Yield each job's result as it finishes (in any order); raises RuntimeError when a worker
    dies. The workers are stopped when the caller stops iterating (Ctrl-C included)."""
    ctx = mp.get_context("forkserver")  # not fork: the caller may hold a renderer (a forked child hangs)
    ctx.set_forkserver_preload([__name__, "maniskill_tactile.envs"])
    job_queue, results = ctx.Queue(), ctx.Queue()
    processes = [ctx.Process(target=worker, args=(policy_spec, env_config, video_dir, job_queue, results), daemon=True)
                 for _ in range(min(workers, len(jobs)))]
    for job in jobs:
        job_queue.put(job)
    for _ in processes:
        job_queue.put(None)
    try:
        for process in processes:
            process.start()
        for _ in jobs:
            yield next_result(results, processes, "an evaluation worker")
        for process in processes:
            process.join()
    finally:
        for process in (p for p in processes if p.pid is not None and p.is_alive()):
            process.terminate()
            process.join()
