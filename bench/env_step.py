"""Env steps/s of TactileGrasp-v1, this tree's code beside an earlier commit's (`--before REF`,
default the commit before the collision-model work), in the same run; and the stock
PickSingleYCB-v1 with panda_wristcam at the same camera resolution.

Our env runs the scripted grasp (so contacts and tactile are live); its figure includes the
stability check that runs inside each episode's last step. Only env.step calls are timed, not
resets. N processes run one env each, in parallel, and start timing together (after every one has
built its env and taken its warm-up steps): N * steps / the slowest one's time. Each row
is measured in PAIRS back-to-back pairs (before, after; a fresh process each time); the figures
are the medians over the pairs, the ratio the median of the pairs' own ratios, so that a drift
of the shared VM between pairs cancels and one disturbed process does not set a figure. YCB rows
need ../shared/maniskill (or $MS_ASSET_DIR).
"""

import argparse
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from machine import cpu_name, cpu_steal, stolen_share

REPO = Path(__file__).resolve().parents[1]
SHARED_ASSETS = REPO.parent / "shared" / "maniskill"
BEFORE_REF = "cfb6b06"  # the last commit before the hull budget, the pad model and the contact walk
STEPS, WARMUP = 300, 20
PAIRS = 3
# (objects, obs mode, tactile, wrist px, processes)
ROWS = [
    ("train10", "rgb", "VK", 64, 1),
    ("train10", "rgb", "E", 64, 1),
    ("train10", "state", "VK", 64, 1),
    ("train10", "rgb", "VK", 128, 1),
    ("train10", "rgb", "VK", 64, 2),
    ("ycb_train10", "rgb", "VK", 64, 1),
    ("ycb_train10", "state", "VK", 64, 1),
]


_start_together = None  # a worker process's barrier: the N processes of a row time the same interval


def _share_barrier(barrier):
    global _start_together
    _start_together = barrier


def _wait_for_the_others(step: int) -> None:
    """At the first timed step, in a process of a multi-process row: wait until all are there."""
    if step == WARMUP and _start_together is not None:
        _start_together.wait()


def _ours(objects: str, obs_mode: str, tactile: str, size: int) -> float:
    from maniskill_tactile.cpu_env import configure_env_process, make_cpu_env

    configure_env_process()
    return timed_scripted_steps(make_cpu_env(obs_mode=obs_mode, objects=(objects,), tactile=tactile, taxel_count=12,
                                             wrist_camera_size=size))


def timed_scripted_steps(env) -> float:
    """Seconds spent in env.step over STEPS scripted-grasp steps after WARMUP ones (resets not
    timed; the API both trees share); closes the env."""
    from maniskill_tactile.scripted import ScriptedGrasp

    base, policy, timed, done, seed = env.unwrapped, None, 0.0, True, 0
    for i in range(WARMUP + STEPS):
        _wait_for_the_others(i)
        if done:
            env.reset(seed=seed)
            seed += 1
            policy = ScriptedGrasp(base, seed=seed)
            policy.reset()
        action = policy.act()[0].numpy()
        start = time.perf_counter()
        _, _, done, _, _ = env.step(action)
        if i >= WARMUP:
            timed += time.perf_counter() - start
    env.close()
    return timed


def _stock(size: int) -> float:
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401
    import torch

    torch.set_num_threads(1)  # as configure_env_process does for ours
    env = gym.make("PickSingleYCB-v1", robot_uids="panda_wristcam", obs_mode="rgb", num_envs=1,
                   sim_backend="physx_cpu", render_backend="cpu", sensor_configs=dict(width=size, height=size))
    env.reset(seed=0)
    timed = 0.0
    for i in range(WARMUP + STEPS):
        _wait_for_the_others(i)
        action = torch.as_tensor(env.action_space.sample())
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        if i >= WARMUP:
            timed += time.perf_counter() - start
        if (terminated | truncated).any():
            env.reset()
    env.close()
    return timed


def _timed(row: tuple) -> float:
    objects, obs_mode, tactile, size = row
    return _stock(size) if objects == "stock" else _ours(objects, obs_mode, tactile, size)


def measure(row: tuple) -> float:
    """Total steps/s of one row, in this process's tree (what `--measure` runs)."""
    *spec, processes = row
    if processes == 1:
        return STEPS / _timed(tuple(spec))
    context = mp.get_context("spawn")
    with context.Pool(processes, initializer=_share_barrier, initargs=(context.Barrier(processes),)) as pool:
        times = pool.map(_timed, [tuple(spec)] * processes)
    return processes * STEPS / max(times)


@contextmanager
def worktree(ref: str, path: Path):
    """This repository's commit `ref` checked out at `path` for the block (a git worktree)."""
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(path), ref], check=True,
                   capture_output=True)
    try:
        yield path
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(path)], check=False)


def run_in(tree: Path, script: str, *args: str) -> str:
    """Run a bench script in a fresh process that imports the package of `tree`; -> its stdout."""
    env = dict(os.environ, PYTHONPATH=str(tree), HF_HUB_OFFLINE="1")
    return subprocess.run([sys.executable, script, *args], env=env, cwd=tree, capture_output=True, text=True,
                          check=True).stdout


def measure_in(tree: Path, row: tuple) -> float:
    """steps/s of `row` with the package of `tree`, in a fresh process."""
    return float(run_in(tree, __file__, "--measure", json.dumps(row)).strip().splitlines()[-1])


def main(before_ref: str, objects: list[str] | None):
    # Absolute: the 'before' tree's processes run in its own folder.
    os.environ["MS_ASSET_DIR"] = str(Path(os.environ.get("MS_ASSET_DIR", SHARED_ASSETS)).resolve())
    ycb = (Path(os.environ["MS_ASSET_DIR"]) / "data/assets/mani_skill2_ycb").is_dir()
    rows = [r for r in ROWS if (ycb or not r[0].startswith("ycb")) and (not objects or r[0] in objects)]
    if not rows:
        raise SystemExit(f"no rows to measure: {objects} needs $MS_ASSET_DIR with the YCB objects")
    steal, results = cpu_steal(), []
    with tempfile.TemporaryDirectory() as folder, worktree(before_ref, Path(folder) / "before") as before:
        for row in rows:
            pairs = [(measure_in(before, row), measure_in(REPO, row)) for _ in range(PAIRS)]
            old, new = (statistics.median(p[i] for p in pairs) for i in (0, 1))
            ratios = [a / b for b, a in pairs]
            ratio = statistics.median(ratios)
            results.append(dict(objects=row[0], obs_mode=row[1], tactile=row[2], wrist=row[3], processes=row[4],
                                before=old, after=new, ratio=ratio, pairs=pairs))
            print(f"{row[0]:12s} {row[1]:5s} {row[2]:2s} {row[3]:3d}px x{row[4]}: before {old:6.1f}  "
                  f"after {new:6.1f} steps/s  ({ratio:.2f}x; pairs "
                  f"{', '.join(f'{r:.2f}' for r in ratios)})", flush=True)
    stock = measure_in(REPO, ("stock", "rgb", "-", 64, 1)) if ycb and not objects else None
    if stock:
        print(f"PickSingleYCB-v1 + panda_wristcam (stock, random actions) 64 px: {stock:.1f} steps/s")
    share = stolen_share(steal)
    print(f"machine: {cpu_name()}, {os.cpu_count()} CPUs; CPU steal during the run {share:.1%}; before = {before_ref}")
    out = Path(__file__).parent / "results" / "env_step.json"
    out.write_text(json.dumps(dict(date=time.strftime("%Y-%m-%d"), machine=cpu_name(), cpus=os.cpu_count(),
                                   cpu_steal=share, before=before_ref, rows=results, stock_64=stock), indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=BEFORE_REF, help="git ref of the 'before' column")
    parser.add_argument("--objects", nargs="+", choices=sorted({r[0] for r in ROWS}), help="only these rows")
    parser.add_argument("--measure", help=argparse.SUPPRESS)  # internal: one row in this tree
    args = parser.parse_args()
    if args.measure:
        print(measure(tuple(json.loads(args.measure))))
    else:
        main(args.before, args.objects)
