"""`mstactile collect`: roll out a policy in TactileGrasp-v1 and write a LeRobot dataset.

OUT (the --out folder) holds the collection's config (OUT/mstactile_collection.json, what
--resume checks against) and, while collecting, the journal and shards of
`maniskill_tactile.data.shards`. The episodes to collect are cut into runs of consecutive
indices (at most --shard-episodes long). A worker is two processes: one takes the next run from
a queue and simulates it into the journal, the other writes the run's episodes into one shard
meanwhile. At the end the shards are merged into OUT. Episode
i always uses seed `seed + i` and object `objects[i % len]`, so the dataset is the same
whatever the number of workers or interruptions.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import multiprocessing.forkserver
import os
import queue
import shutil
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from maniskill_tactile.data.policies import POLICIES, make_policy
from maniskill_tactile.data.schema import WRIST_KEY, features, tactile_key
from maniskill_tactile.data.shards import (EPISODES_FILE, VIDEO_CRF, Episode, ShardWriter, finished_shards,
                                           journal_path, journaled, load_from_journal, merge_shards, save_to_journal)
from maniskill_tactile.objects import resolve_object
from maniskill_tactile.objects.splits import expand_objects, split_names
from maniskill_tactile.tactile import TactileSpec, TouchState

CONFIG_FILE = "mstactile_collection.json"


@dataclass
class CollectConfig:
    """Collect vision + tactile episodes from TactileGrasp-v1 into a LeRobot dataset (v3.0)."""

    out: Path
    """output folder: becomes the LeRobot dataset root"""
    objects: tuple[str, ...] = ("train10",)
    """split names (train10, train100, heldout, ycb_train10, ...) and/or object ids"""
    episodes: int = 10
    workers: int = 1
    """worker processes, one env each (one per core is the fastest)"""
    shard_episodes: int = 100
    """episodes per intermediate LeRobot shard: fewer shards merge faster; a kill -9 leaves the
    episodes of unfinished shards in OUT/journal, which --resume writes"""
    policy: str = "scripted"
    """scripted (antipodal grasp from the mesh) or random"""
    policy_noise: float = 0.0
    """scripted policy: std of the grasp-position error, metres"""
    tactile: tuple[str, ...] = ("V", "VK")
    """tactile modes recorded as their own features, beside the full per-taxel field"""
    taxels: int = 12
    """K of the BK/MK/VK modes: 5, 9 or 12"""
    seed: int = 0
    """episode i uses seed + i"""
    wrist_camera_size: int = 64
    images: bool = False
    """store wrist frames as PNG images instead of video"""
    video_codec: str = "h264"
    """h264 or libsvtav1 (AV1, LeRobot's default): the same picture quality, h264 at a third of
    the encoding CPU for the wrist camera's small frames (datasets/README.md)"""
    visual_noise_offset: float = 0.3
    visual_noise_ou: float = 0.3
    texture_folder: Path | None = None
    randomize_texture: bool = True
    randomize_lighting: bool = True
    episode_steps: int = 100
    resume: bool = False
    """continue an interrupted collection in OUT to the requested episode count"""
    overwrite: bool = False
    """delete OUT first"""
    object_ids: list[str] = field(default_factory=list, init=False)

    def env_kwargs(self) -> dict:
        return dict(objects=self.object_ids, obs_mode="rgb", tactile="E", taxels=self.taxels,
                    wrist_camera_size=self.wrist_camera_size, episode_steps=self.episode_steps,
                    visual_noise_offset=self.visual_noise_offset, visual_noise_ou=self.visual_noise_ou,
                    texture_folder=str(self.texture_folder) if self.texture_folder else None,
                    randomize_texture=self.randomize_texture, randomize_lighting=self.randomize_lighting)

    def record(self) -> dict:
        """What defines the dataset's content (resume must match it; episodes may grow)."""
        data = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items()}
        for key in ("out", "episodes", "workers", "shard_episodes", "resume", "overwrite"):
            data.pop(key)
        return json.loads(json.dumps(data))  # as it reads back from the file (tuples become lists)


def validate(cfg: CollectConfig):
    for name, value in dict(episodes=cfg.episodes, workers=cfg.workers, episode_steps=cfg.episode_steps,
                            wrist_camera_size=cfg.wrist_camera_size, shard_episodes=cfg.shard_episodes).items():
        if value < 1:
            raise ValueError(f"--{name.replace('_', '-')}={value} is not allowed; it must be >= 1")
    if cfg.policy not in POLICIES:
        raise ValueError(f"--policy={cfg.policy!r} is not allowed; allowed: {', '.join(POLICIES)}")
    for mode in cfg.tactile:
        TactileSpec.parse(mode, cfg.taxels)
    if cfg.video_codec not in VIDEO_CRF:
        raise ValueError(f"--video-codec={cfg.video_codec!r} is not allowed; allowed: {', '.join(VIDEO_CRF)}")
    if cfg.policy_noise < 0:
        raise ValueError(f"--policy-noise={cfg.policy_noise} is not allowed; it must be >= 0")
    if cfg.resume and cfg.overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    cfg.object_ids = expand_objects(cfg.objects)
    for object_id in cfg.object_ids:  # a bad id is named here, not in a worker
        try:
            resolve_object(object_id)
        except ValueError:
            if ":" in object_id or "." in object_id:
                raise
            raise ValueError(f"unknown split or object {object_id!r}; splits: {', '.join(split_names())}") from None


# ---------------------------------------------------------------- workers
def _observation(base, obs, touch: TouchState) -> dict:
    """The recorded features of the current state (before the action), but for the tactile
    ones, which `rollout` derives from the episode's touch states at its end; the TCP and
    object poses are the touch state's."""
    return {
        WRIST_KEY: obs["sensor_data"]["hand_camera"]["rgb"][0],
        "observation.state": torch.cat([touch.hand_pose[0], obs["agent"]["gripper_width"][0, -1:]]),
        "observation.environment_state": torch.cat([touch.object_pose[0], base.noisy_object_pose()[0]]),
    }


def rollout(cfg: CollectConfig, env, policy, index: int, stop: threading.Event | None = None) -> Episode | None:
    """Episode `index`, or None if `stop` was set before it ended."""
    base = env.unwrapped
    seed, object_index = cfg.seed + index, index % len(cfg.object_ids)
    obs, _ = base.reset(seed=seed, options=dict(reconfigure=True, object_index=object_index))
    policy.reset(seed)
    frames, touch, done = [], [], False
    while not done:
        if stop is not None and stop.is_set():
            return None
        touch.append(base.touch_state())
        observed = _observation(base, obs, touch[-1])
        action = policy.act(obs)
        obs, reward, terminated, truncated, info = base.step(action)
        done = bool(terminated[0] | truncated[0])
        frames.append({**observed, "action": action[0], "next.reward": reward[:1].float(),
                       "next.done": torch.tensor([done]), "next.success": info["success"][:1]})
    stacked = {key: torch.stack([f[key] for f in frames]) for key in frames[0]}
    field = base.recorded_tactile_field(TouchState.cat(touch))  # (T, 2, 50, 3)
    stacked["observation.tactile"] = field.flatten(1)
    for mode, spec in recorded_modes(cfg).items():
        stacked[tactile_key(mode)] = spec.features(field)
    arrays = {key: a.cpu().numpy() for key, a in stacked.items()}
    arrays = {key: a.astype(np.float32) if a.dtype.kind == "f" else a for key, a in arrays.items()}
    meta = dict(episode_index=index, object=cfg.object_ids[object_index], seed=seed,
                success=bool(info["success"][0]), grasp_reward=float(info["grasp_reward"][0]),
                frames=len(frames), **base.episode_params[0])
    return Episode(arrays, f"grasp the {meta['object']} and lift it", meta)


def recorded_modes(cfg: CollectConfig) -> dict[str, TactileSpec]:
    specs = {m: TactileSpec.parse(m, cfg.taxels) for m in cfg.tactile}
    return {m: spec for m, spec in specs.items() if spec.dim}


def _stop_on_ctrl_c() -> threading.Event:
    """Ctrl-C reaches every process of the group; a simulating process then drops its episode
    in flight and tells its writer to finalize what it has, instead of dying mid-write."""
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    return stop


END_OF_RUN = -1  # on a writer's queue: finalize the shard in progress
WRITER_NICENESS = 10  # a writer's CPU share beside a simulation on one core: ~10%


def simulate(cfg: CollectConfig, runs: mp.Queue, episodes: mp.Queue):
    """A worker's simulating process: take runs of episode indices until the queue says None,
    put each finished episode in the journal and its index on the writer's queue."""
    from maniskill_tactile import make_cpu_env

    stop = _stop_on_ctrl_c()
    env = make_cpu_env(**cfg.env_kwargs())
    policy = make_policy(cfg.policy, env.unwrapped, cfg.policy_noise)
    while not stop.is_set() and (run := runs.get()) is not None:
        for index in run:
            if not journal_path(cfg.out, index).is_file():  # else simulated before an interruption
                episode = rollout(cfg, env, policy, index, stop)
                if episode is None:
                    break
                save_to_journal(cfg.out, episode)
            episodes.put(index)
            if stop.is_set():
                break
        episodes.put(END_OF_RUN)
    episodes.put(None)
    env.close()


def write(cfg: CollectConfig, episodes: mp.Queue, results: mp.Queue):
    """A worker's writing process: each run's episodes, from the journal, into one shard. It
    runs beside the simulation because LeRobot's writing (episode stats, parquet, video) costs
    a seventh to a fifth of simulating; on Ctrl-C it writes what it was given, then stops."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # its simulating process says when to stop
    # Simulation sets the pace; writing can wait (the journal holds its episodes). Where there are
    # fewer cores than processes, the simulating processes go first, this import (~2.8 s) included.
    os.nice(WRITER_NICENESS)
    from maniskill_tactile.data.lerobot_patches import prepare_lerobot_writing

    prepare_lerobot_writing()
    feats = features(cfg.wrist_camera_size, list(recorded_modes(cfg)), cfg.taxels, not cfg.images)
    shard = None
    while (index := episodes.get()) is not None:
        if index == END_OF_RUN:
            if shard is not None:
                shard.commit()
            shard = None
            continue
        episode = load_from_journal(cfg.out, index)
        shard = shard or ShardWriter(cfg.out, index, feats, None if cfg.images else cfg.video_codec)
        shard.add(episode)
        results.put(episode.meta)


# ---------------------------------------------------------------- the job
def _prepare_output(cfg: CollectConfig) -> list[int]:
    """Create or check OUT; return the episode indices still to collect."""
    config_path = cfg.out / CONFIG_FILE
    if cfg.out.exists() and cfg.overwrite:
        shutil.rmtree(cfg.out)
    if cfg.out.exists() and not cfg.resume:
        raise ValueError(f"output folder {str(cfg.out)!r} exists; pass --resume to continue it or --overwrite to replace it")
    if cfg.resume:
        if not config_path.is_file():
            raise ValueError(f"--resume: {str(cfg.out)!r} holds no collection to resume ({CONFIG_FILE} missing)")
        recorded, requested = json.loads(config_path.read_text()), cfg.record()
        changed = sorted(k for k in set(recorded) | set(requested) if recorded.get(k) != requested.get(k))
        if changed:
            raise ValueError(f"--resume: option {changed[0]!r} differs from the collection in {str(cfg.out)!r}")
        if (cfg.out / "meta" / "info.json").is_file():
            have = sum(1 for _ in open(cfg.out / "meta" / EPISODES_FILE))
            raise ValueError(f"--resume: {str(cfg.out)!r} is already a finished dataset of {have} episodes")
    for folder in ("shards", "journal"):
        (cfg.out / folder).mkdir(parents=True, exist_ok=True)
    config_path.write_text(json.dumps(cfg.record(), indent=1))
    for stale in (cfg.out / "shards").glob(".tmp-*"):  # shards in progress when killed
        shutil.rmtree(stale)
    finished = {i for run in finished_shards(cfg.out).values() for i in run}
    for index in finished & set(journaled(cfg.out)):  # killed between a shard's move and its cleanup
        journal_path(cfg.out, index).unlink()
    return [i for i in range(cfg.episodes) if i not in finished]


def split_into_runs(todo: list[int], workers: int, longest: int) -> list[list[int]]:
    """Runs of consecutive indices, at most `longest` long and of equal length, as many as a
    multiple of `workers`: the workers take runs from one queue, so they end together instead
    of one simulating the last run alone (100 episodes in 5 runs of 20 gave one of 2 workers
    60 episodes to simulate and the other 40)."""
    runs_per_worker = -(-len(todo) // (workers * longest))
    length = max(1, -(-len(todo) // (workers * runs_per_worker)))
    runs: list[list[int]] = []
    for index in todo:
        if runs and index == runs[-1][-1] + 1 and len(runs[-1]) < length:
            runs[-1].append(index)
        else:
            runs.append([index])
    return runs


def run_collect(cfg: CollectConfig) -> int:
    validate(cfg)
    todo = _prepare_output(cfg)
    from_journal = len(journaled(cfg.out))
    print(f"collecting {len(todo)} of {cfg.episodes} episodes ({cfg.episodes - len(todo)} already done"
          f"{f', {from_journal} to write from the journal' if from_journal else ''}) "
          f"with {cfg.workers} worker(s) into {cfg.out.resolve()}")
    runs = split_into_runs(todo, cfg.workers, cfg.shard_episodes)
    ctx = mp.get_context("forkserver")  # not fork: the caller may hold a renderer (a forked child hangs)
    # torch, SAPIEN and ManiSkill (~4.4 s here) imported once, in the fork server, instead of in
    # every process. LeRobot (~2.8 s more) is not: each writer imports it while the simulations
    # start (on a spare core, or niced), where preloading it held every simulation back by 2.8 s.
    ctx.set_forkserver_preload([__name__, "maniskill_tactile.envs"])
    run_queue, results, processes = ctx.Queue(), ctx.Queue(), []
    for run in runs:
        run_queue.put(run)
    # a queue per worker from simulation to writing, at most 2 episodes ahead; kept referenced
    # here, since a started Process drops its arguments before its child has unpickled them
    episode_queues = [ctx.Queue(maxsize=2) for _ in range(min(cfg.workers, len(runs)))]
    for episodes in episode_queues:
        run_queue.put(None)
        processes += [ctx.Process(target=simulate, args=(cfg, run_queue, episodes), daemon=True),
                      ctx.Process(target=write, args=(cfg, episodes, results), daemon=True)]
    start, frames, successes = time.perf_counter(), 0, 0
    try:  # from here on, Ctrl-C (even in the fork server's start-up) keeps what is finished
        multiprocessing.forkserver.ensure_running()  # returns at once; the server imports meanwhile
        import lerobot.datasets.aggregate  # noqa: F401  (the merge's ~2 s import, beside the server's)
        for process in processes:
            process.start()

        with tqdm(total=len(todo), unit="ep", dynamic_ncols=True) as bar:
            for done in range(1, len(todo) + 1):
                result = _next_result(results, processes)
                frames, successes = frames + result["frames"], successes + result["success"]
                elapsed = time.perf_counter() - start
                bar.set_postfix_str(f"{done / elapsed:.2f} ep/s, {frames / elapsed:.0f} frames/s, "
                                    f"success {successes / done:.0%}")
                bar.update()
    except RuntimeError as exc:  # a worker died; what it finished is on disk
        _stop(processes, terminate=True)
        print(f"mstactile: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        _stop(processes, terminate=False)  # the writers finalize what they have (see _stop_on_ctrl_c)
        kept = sum(len(run) for run in finished_shards(cfg.out).values()) + len(journaled(cfg.out))
        print(f"\nmstactile: interrupted; {kept} finished episodes kept in {cfg.out}; "
              "rerun with --resume to finish", file=sys.stderr)
        return 130
    _stop(processes, terminate=False)
    episodes = merge_shards(cfg.out, CONFIG_FILE)
    print(f"wrote a LeRobot dataset of {episodes} episodes to {cfg.out.resolve()} "
          f"({time.perf_counter() - start:.1f} s)")
    return 0


def _stop(processes: list, terminate: bool, grace_s: float = 120.0):
    """Wait for the processes (a writer stopping on Ctrl-C still finalizes its shard); kill those
    still running after `grace_s` or, with `terminate`, at once."""
    deadline = time.monotonic() + grace_s
    for process in (p for p in processes if p.pid is not None):  # started ones
        if terminate:
            process.terminate()
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join()


def _next_result(results: mp.Queue, processes: list) -> dict:
    """The next written episode; raises if a process died (what it finished is on disk)."""
    while True:
        try:
            return results.get(timeout=1.0)
        except queue.Empty:
            dead = [p for p in processes if p.exitcode not in (None, 0)]
            if dead:
                raise RuntimeError(f"a collection worker exited with code {dead[0].exitcode}; "
                                   "finished episodes are kept, rerun with --resume") from None
