"""Gradient updates/s of our SAC, stable-baselines3's SAC and our MPO at the paper's sizes.

MLP [256, 256, 512], batch 256, a 400-float observation and 8 actions (about the size of the
frozen-encoder policy input), random data; one torch thread unless --threads (our overlapped
SAC: half of them for each of its two halves, at least one; with --threads 2 every row uses two
cores). The rows alternate twice and each keeps its better figure. The issue's reference: SB3's
update ~35 ms on this CPU (one such MLP's forward + backward + Adam ~4 ms).
"""

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.logger import configure
from torch.utils.flop_counter import FlopCounterMode

from maniskill_tactile.train.agent import Batch
from maniskill_tactile.train.mpo import MPOAgent, MPOConfig
from maniskill_tactile.train.sac import SACAgent, SACConfig
from maniskill_tactile.train.sb3_sac import SB3SAC

OBS_DIM, ACTION_DIM, BATCH, HIDDEN = 400, 8, 256, [256, 256, 512]


class RandomBoxEnv(gym.Env):
    """Only its spaces matter: SB3 builds its networks and buffer from them."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)

    def reset(self, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def timed(update, count: int) -> float:
    """Updates/s over `count` updates after a few warm-up ones."""
    for _ in range(3):
        update()
    start = time.perf_counter()
    for _ in range(count):
        update()
    return count / (time.perf_counter() - start)


def ours(agent) -> float:
    g = torch.Generator().manual_seed(0)
    batch = Batch(torch.randn(BATCH, OBS_DIM, generator=g), torch.rand(BATCH, ACTION_DIM, generator=g) * 2 - 1,
                  torch.randn(BATCH, generator=g), torch.randn(BATCH, OBS_DIM, generator=g), torch.full((BATCH,), 0.99))
    return lambda: agent.update(batch)


def update_gflop(update) -> float:
    """GFLOP of one update, by torch's FLOP counter (matrix products; elementwise work is not counted)."""
    with FlopCounterMode(display=False) as counter:
        update()
    return counter.get_total_flops() / 1e9


def matmul_gflop_per_s(seconds: float = 1.0) -> float:
    """This CPU's rate for the critics' middle layer (two (256 x 256) @ (256 x 512) products at once),
    at torch's current thread count: the ceiling for an update made of such products."""
    a, b = torch.randn(2, BATCH, HIDDEN[1]), torch.randn(2, HIDDEN[1], HIDDEN[2])
    flop, count, start = 2 * a.numel() * HIDDEN[2], 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        torch.bmm(a, b)
        count += 1
    return flop * count / (time.perf_counter() - start) / 1e9


def sb3() -> callable:
    model = SB3SAC("MlpPolicy", RandomBoxEnv(), batch_size=BATCH, learning_starts=0, device="cpu", seed=0,
                   policy_kwargs=dict(net_arch=HIDDEN), buffer_size=10_000)
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    for _ in range(2 * BATCH):
        model.replay_buffer.add(rng.normal(size=(1, OBS_DIM)), rng.normal(size=(1, OBS_DIM)),
                                rng.uniform(-1, 1, (1, ACTION_DIM)), rng.normal(size=1), np.zeros(1), [{}])
    return lambda: model.train(gradient_steps=1, batch_size=BATCH)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=100, help="timed updates per row")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="10 timed updates per row")
    args = parser.parse_args()
    count = 10 if args.quick else args.updates
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    half = max(1, args.threads // 2)  # as `mstactile train` runs the overlapped halves: the same cores in all
    overlapped_name = f"SAC (ours, overlapped, {half}+{half} thr.)"
    updates = {
        "SAC (ours)": (ours(SACAgent(OBS_DIM, ACTION_DIM, SACConfig(hidden=HIDDEN, overlap=False))), args.threads),
        "SAC (stable-baselines3)": (sb3(), args.threads),
        overlapped_name: (ours(SACAgent(OBS_DIM, ACTION_DIM, SACConfig(hidden=HIDDEN, overlap=True))), half),
        "MPO (ours, 20 samples)": (ours(MPOAgent(OBS_DIM, ACTION_DIM, MPOConfig(hidden=HIDDEN))), args.threads),
    }
    rows = dict.fromkeys(updates, 0.0)
    for _ in range(2):  # alternated, the better of the two kept: the VM's speed drifts within minutes
        for name, (update, threads) in updates.items():
            torch.set_num_threads(threads)
            rows[name] = max(rows[name], timed(update, count))
    torch.set_num_threads(args.threads)
    print(f"obs {OBS_DIM}, actions {ACTION_DIM}, batch {BATCH}, MLP {HIDDEN}, {args.threads} torch thread(s) "
          f"(the overlapped SAC: {half} for each half), {count} timed updates each")
    print(f"{'agent':<34} {'updates/s':>10} {'ms/update':>10}")
    for name, rate in rows.items():
        print(f"{name:<34} {rate:>10.1f} {1000 / rate:>10.1f}")
    ratio = rows["SAC (ours)"] / rows["SAC (stable-baselines3)"]
    overlapped = rows[overlapped_name] / rows["SAC (stable-baselines3)"]
    print(f"ours / SB3 (SAC updates/s): {ratio:.2f} one half after the other, {overlapped:.2f} overlapped")
    gflop, rate = update_gflop(updates["SAC (ours)"][0]), matmul_gflop_per_s()
    print(f"our SAC update: {gflop:.2f} GFLOP; this CPU's batched matmul at {args.threads} thread(s) "
          f"{rate:.0f} GFLOP/s, so the products alone take >= {1000 * gflop / rate:.1f} ms an update")
    out = Path(__file__).parent / "results" / "train_update.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(dict(updates_per_s=rows, ours_over_sb3=ratio, overlapped_over_sb3=overlapped,
                                   sac_update_gflop=gflop, matmul_gflop_per_s=rate, threads=args.threads,
                                   updates=count), indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
