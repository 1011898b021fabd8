"""Env steps/s of TactileGrasp-v1 (tactile E, V, VK12; wrist 64/128; 1 and 2 processes) and of
the stock PickSingleYCB-v1 with panda_wristcam at the same camera resolution.

Our env runs the scripted grasp (so contacts and tactile are live); its figure includes the
stability check that runs inside each episode's last step. The stock env runs random actions.
Only env.step calls are timed; resets are not. N processes run one env each, in parallel.
"""

import json
import multiprocessing as mp
import os
import platform
import time
from pathlib import Path

STEPS = 300
OURS, STOCK = "TactileGrasp-v1", "PickSingleYCB-v1"
WARMUP = 20
DEFAULT_OBJECTS = ("box:0.04x0.04x0.05", "cylinder:0.022x0.09", "box:0.03x0.06x0.04")  # the rows before EnvConfig
SHARED_ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "maniskill"


def _ours(tactile: str, size: int, steps: int) -> float:
    from maniskill_tactile.cpu_env import configure_env_process, make_cpu_env
    from maniskill_tactile.scripted import ScriptedGrasp

    configure_env_process()
    env = make_cpu_env(obs_mode="rgb", objects=DEFAULT_OBJECTS, tactile=tactile, taxel_count=12, wrist_camera_size=size)
    base, policy, timed, done, seed = env.unwrapped, None, 0.0, True, 0
    for i in range(WARMUP + steps):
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


def _stock(size: int, steps: int) -> float:
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401
    import torch

    torch.set_num_threads(1)  # as configure_env_process does for ours
    env = gym.make("PickSingleYCB-v1", robot_uids="panda_wristcam", obs_mode="rgb", num_envs=1,
                   sim_backend="physx_cpu", render_backend="cpu", sensor_configs=dict(width=size, height=size))
    env.reset(seed=0)
    timed = 0.0
    for i in range(WARMUP + steps):
        action = torch.as_tensor(env.action_space.sample())
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        if i >= WARMUP:
            timed += time.perf_counter() - start
        if (terminated | truncated).any():
            env.reset()
    env.close()
    return timed


def _worker(args):
    kind, tactile, size, steps, barrier = args
    barrier.wait()
    start = time.perf_counter()
    timed = _ours(tactile, size, steps) if kind == "ours" else _stock(size, steps)
    return timed, time.perf_counter() - start


def steps_per_second(kind: str, tactile: str | None, size: int, processes: int) -> float:
    """Total env steps/s. One process: steps / stepping time. N processes: N * steps / the
    slowest process's stepping time (they run side by side on the same cores)."""
    if processes == 1:
        timed = _ours(tactile, size, STEPS) if kind == "ours" else _stock(size, STEPS)
        return STEPS / timed
    ctx = mp.get_context("forkserver")
    with ctx.Manager() as manager:
        barrier = manager.Barrier(processes)
        with ctx.Pool(processes) as pool:
            results = pool.map(_worker, [(kind, tactile, size, STEPS, barrier)] * processes)
    return processes * STEPS / max(timed for timed, _ in results)


def main():
    os.environ.setdefault("MS_ASSET_DIR", str(SHARED_ASSETS))
    stock_available = (Path(os.environ["MS_ASSET_DIR"]) / "data/assets/mani_skill2_ycb").is_dir()
    rows = []
    for size in (64, 128):
        for processes in (1, 2):
            for tactile in ("E", "V", "VK"):
                rows.append(dict(env=OURS, tactile=tactile, wrist=size, processes=processes,
                                 steps_per_s=steps_per_second("ours", tactile, size, processes)))
                print(f"{OURS} {tactile:>2} wrist {size:>3} x{processes}: {rows[-1]['steps_per_s']:6.1f} steps/s",
                      flush=True)
            if stock_available:
                rows.append(dict(env=STOCK, tactile="-", wrist=size, processes=processes,
                                 steps_per_s=steps_per_second("stock", None, size, processes)))
                print(f"{STOCK} (stock)  {size:>3} x{processes}: {rows[-1]['steps_per_s']:6.1f} steps/s", flush=True)

    def rate(env, tactile, size, processes):
        key = (env, tactile, size, processes)
        return next(r["steps_per_s"] for r in rows if (r["env"], r["tactile"], r["wrist"], r["processes"]) == key)

    print("\nratios (targets on the 2-core machine)")
    ratios = {}
    for size in (64, 128):
        vk = rate(OURS, "VK", size, 1)
        ratios[f"VK/E time per step, wrist {size}"] = rate(OURS, "E", size, 1) / vk
        ratios[f"2 processes / 1, VK wrist {size}"] = rate(OURS, "VK", size, 2) / vk
        if stock_available:
            ratios[f"VK / stock steps/s, wrist {size}"] = vk / rate(STOCK, "-", size, 1)
    targets = {"VK/E": "<= 1.15", "stock": ">= 2.0", "processes": "(reported)"}
    for name, value in ratios.items():
        target = next(t for key, t in targets.items() if key in name)
        print(f"  {name}: {value:.2f}  target {target}")
    single_64 = rate("TactileGrasp-v1", "VK", 64, 1)
    print(f"  VK wrist 64 single process: {single_64:.1f} steps/s  target >= 60")
    if not stock_available:
        print("  (stock PickSingleYCB-v1 skipped: no YCB assets at $MS_ASSET_DIR)")
    out = Path(__file__).parent / "results" / "env_step.json"
    out.parent.mkdir(exist_ok=True)
    machine = f"{platform.node()} {os.cpu_count()} cores, {platform.processor() or platform.machine()}"
    out.write_text(json.dumps(dict(machine=machine, rows=rows, ratios=ratios), indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
