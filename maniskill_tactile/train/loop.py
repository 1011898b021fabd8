"""The off-policy training loop: any gymnasium vector env with a flat Box observation and Box action.

Per vector step: the agent picks actions for every env (uniformly random ones before
`learning_starts`, unless `random_actions` is off), the envs are sent them, the gradient updates run, and then the step's
results are collected and stored. With an AsyncVectorEnv the env processes simulate while this
process learns (step_async ... step_wait); a sync vector env just runs the two in sequence, in
the same order, so both give the same run.

A run lives in its run options' `out` (`run_dir` below): `checkpoint.pt` (agent, counters, RNG
states, and the names of its buffers, `replay_<step>.npz` and `demo_<step>.npz`) and `tb/`
(TensorBoard). `resume` continues it to `total_steps`;
the episodes in progress at the checkpoint cannot continue (an env's state is not saved), so
their waiting steps are stored as truncated and the envs start new episodes, reseeded from the
step count.
"""

import random
import time
from collections import deque
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch.utils.tensorboard import SummaryWriter

from maniskill_tactile.atomic import torch_save
from maniskill_tactile.devices import resolve_device
from maniskill_tactile.paths import load_torch_file
from maniskill_tactile.progress import progress
from maniskill_tactile.train.agent import Agent
from maniskill_tactile.train.config import CHECKPOINT_FILE, LoopConfig, TrainRunOptions
from maniskill_tactile.train.replay import DemoMixSampler, ReplayBuffer


def seed_everything(seed: int) -> None:
    """Seed torch, numpy's global RNG and python's random (build agents after this, for seeded weights)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def train(env: gym.vector.VectorEnv, agent: Agent, replay: ReplayBuffer, cfg: LoopConfig, run: TrainRunOptions,
          fill_demo: Callable[[ReplayBuffer], None] | None = None,
          on_checkpoint: Callable[[int, Path], None] | None = None,
          on_fit: Callable[[Path], None] | None = None) -> dict[str, float]:
    """Train `agent` on `env` until `run.total_steps` env steps, into `run.out` (resumed from its
    checkpoint with `run.resume`); returns the run's final counters.

    `fill_demo(buffer)` writes demonstrations into `buffer` before learning (on a fresh start
    only: a resume loads them): a demo buffer kept apart when `cfg.demo_share` > 0, else the
    online `replay`. `on_checkpoint(env_steps, run_dir)` runs after each checkpoint is written;
    `on_fit(run_dir)` once the agent's learning from the demos alone is done (the behaviour-cloning
    fit that the online phase starts from, so the two can be compared).
    """
    cfg.check()
    run.check()
    check_spaces(env, replay)
    device = resolve_device(cfg.device)  # "auto" named
    run_dir = Path(run.out)
    run_dir.mkdir(parents=True, exist_ok=True)
    num_envs = env.num_envs
    low, high = env.single_action_space.low, env.single_action_space.high
    same_step = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP) == AutoresetMode.SAME_STEP
    demo = replay.empty_like() if fill_demo is not None and cfg.demo_share > 0 else None
    sampler = DemoMixSampler(replay, demo, cfg.demo_share)

    counters = dict(env_steps=0, updates=0, episodes=0, update_credit=0.0)
    rng = np.random.default_rng(cfg.seed)  # random actions and batch indices
    pretrain_logs: dict[str, float] = {}
    if run.resume:
        counters, rng = load_checkpoint(run_dir, agent, replay, demo)
        replay.end_episodes()  # the episodes in progress at the checkpoint cannot continue
    else:
        seed_everything(cfg.seed)
        if fill_demo is not None:
            demo_buffer = demo if demo is not None else replay
            fill_demo(demo_buffer)
            demo_buffer.end_episodes()  # a demo cut short is stored as truncated, never joined to online steps
        pretrain = getattr(agent, "pretrain", None)  # an agent's learning from the demos alone (SAC's BC steps)
        if demo is not None and pretrain is not None:
            # The online buffer is still empty, so every row the sampler draws is a demo's.
            pretrain_logs = pretrain(lambda: sampler.sample(cfg.batch_size, rng, device))
            if pretrain_logs and on_fit is not None:  # logs: the fit took steps
                on_fit(run_dir)
    writer = SummaryWriter(run_dir / "tb", purge_step=counters["env_steps"] + 1 if run.resume else None)
    for name, value in pretrain_logs.items():
        writer.add_scalar(f"agent/{name}", value, 0)

    obs, _ = env.reset(seed=cfg.seed + counters["env_steps"])
    obs = obs.astype(np.float32)
    resetting = np.zeros(num_envs, bool)  # next-step autoreset: the env's next step is its reset
    episode_return, episode_length = np.zeros(num_envs), np.zeros(num_envs, np.int64)
    recent_success = deque(maxlen=100)
    next_log = next_multiple(counters["env_steps"], cfg.log_every)
    next_checkpoint = next_multiple(counters["env_steps"], cfg.checkpoint_every)
    rate_clock, rate_steps, rate_updates = time.perf_counter(), counters["env_steps"], counters["updates"]
    bar = progress(total=run.total_steps, initial=counters["env_steps"], disable=not run.progress, unit="step")
    losses: dict[str, float] = {}

    while counters["env_steps"] < run.total_steps:
        if cfg.random_actions and counters["env_steps"] < cfg.learning_starts:
            action = rng.uniform(-1, 1, (num_envs, len(low))).astype(np.float32)
        else:
            action = agent.act(torch.from_numpy(obs).to(device)).cpu().numpy()
        env_action = low + (action + 1) * 0.5 * (high - low)

        step_async = getattr(env, "step_async", None)
        if step_async is not None:
            step_async(env_action)
        if counters["env_steps"] >= cfg.learning_starts and len(sampler):
            counters["update_credit"] += cfg.updates_per_step * num_envs
            while counters["update_credit"] >= 1:
                losses = agent.update(sampler.sample(cfg.batch_size, rng, device))
                counters["updates"] += 1
                counters["update_credit"] -= 1
        next_obs, reward, terminated, truncated, info = env.step_wait() if step_async is not None else env.step(env_action)
        next_obs = next_obs.astype(np.float32)

        done = terminated | truncated
        final_obs, final_info = episode_ends(next_obs, info, done) if same_step else (next_obs, info)
        replay.add(obs, action, reward, final_obs, terminated, truncated, active=~resetting)
        episode_return[~resetting] += reward[~resetting]
        episode_length[~resetting] += 1
        for i in np.flatnonzero(done & ~resetting):
            scalars = episode_scalars(final_info, i)
            counters["episodes"] += 1
            writer.add_scalar("episode/return", episode_return[i], counters["env_steps"])
            writer.add_scalar("episode/length", episode_length[i], counters["env_steps"])
            for name, value in scalars.items():
                writer.add_scalar(f"episode/{name}", value, counters["env_steps"])
            if "success" in scalars:
                recent_success.append(scalars["success"])
        episode_return[done], episode_length[done] = 0, 0
        resetting = done if not same_step else resetting
        obs = next_obs
        counters["env_steps"] += num_envs
        bar.update(num_envs)

        if counters["env_steps"] >= next_log:
            next_log = next_multiple(counters["env_steps"], cfg.log_every)
            elapsed = time.perf_counter() - rate_clock
            rates = {"speed/env_steps_per_s": (counters["env_steps"] - rate_steps) / elapsed,
                     "speed/updates_per_s": (counters["updates"] - rate_updates) / elapsed}
            rate_clock, rate_steps, rate_updates = time.perf_counter(), counters["env_steps"], counters["updates"]
            for name, value in (rates | {f"agent/{k}": v for k, v in losses.items()}).items():
                writer.add_scalar(name, value, counters["env_steps"])
            postfix = {"steps/s": f"{rates['speed/env_steps_per_s']:.0f}",
                       "updates/s": f"{rates['speed/updates_per_s']:.0f}"}
            if recent_success:
                postfix["success"] = f"{np.mean(recent_success):.2f}"
            bar.set_postfix(postfix)
        if counters["env_steps"] >= next_checkpoint or counters["env_steps"] >= run.total_steps:
            next_checkpoint = next_multiple(counters["env_steps"], cfg.checkpoint_every)
            writer.flush()
            save_checkpoint(run_dir, agent, replay, demo, counters, rng)
            if on_checkpoint is not None:
                on_checkpoint(counters["env_steps"], run_dir)
    bar.close()
    writer.close()
    return dict(counters)


def check_spaces(env: gym.vector.VectorEnv, replay: ReplayBuffer) -> None:
    obs_space, action_space = env.single_observation_space, env.single_action_space
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"observation space {obs_space} is not allowed; the loop needs a flat Box")
    if not isinstance(action_space, gym.spaces.Box) or not np.isfinite([action_space.low, action_space.high]).all():
        raise ValueError(f"action space {action_space} is not allowed; the loop needs a bounded Box")
    mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        raise ValueError(f"autoreset_mode={mode} is not allowed; use NEXT_STEP or SAME_STEP")
    expected = (obs_space.shape[0], action_space.shape[0], env.num_envs)
    if (replay.obs_dim, replay.action_dim, replay.num_envs) != expected:
        raise ValueError(f"replay buffer (obs_dim, action_dim, num_envs) = "
                         f"{(replay.obs_dim, replay.action_dim, replay.num_envs)} does not match the env's {expected}")


def next_multiple(steps: int, every: int) -> int:
    return (steps // every + 1) * every


def episode_ends(next_obs: np.ndarray, info: dict, done: np.ndarray) -> tuple[np.ndarray, dict]:
    """Same-step autoreset: next_obs holds the new episodes' first observations where `done`; the
    final ones and the final infos are in `info`. -> (what each step led to, the infos of the ends)."""
    if not done.any():
        return next_obs, info
    final_obs = next_obs.copy()
    final_obs[done] = np.stack(info["final_obs"][done])
    return final_obs, info["final_info"]


def episode_scalars(info: dict, i: int) -> dict[str, float]:
    """The numeric scalars env i reported in a vector env's info (nested dicts as 'outer/inner')."""
    scalars = {}
    for key, value in info.items():
        if key.startswith("_") or key in ("final_obs", "final_info", "episode"):
            continue
        mask = info.get("_" + key)
        if mask is not None and not mask[i]:
            continue
        if isinstance(value, dict):
            scalars |= {f"{key}/{k}": v for k, v in episode_scalars(value, i).items()}
        elif isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "biuf":
            scalars[key] = float(value[i])
    return scalars


def save_checkpoint(run_dir: Path, agent: Agent, replay: ReplayBuffer, demo: ReplayBuffer | None,
                    counters: dict, rng: np.random.Generator) -> None:
    """The buffers under names of this checkpoint's step, then checkpoint.pt, which names them,
    last: a kill at any point leaves checkpoint.pt naming buffers of its own step, so counters,
    agent and buffers always agree on resume. The previous checkpoint's buffers go once the new
    one is in place."""
    step = counters["env_steps"]
    names = dict(replay=f"replay_{step:010d}.npz", demo=f"demo_{step:010d}.npz" if demo is not None else None)
    replay.save(run_dir / names["replay"])
    if demo is not None:
        demo.save(run_dir / names["demo"])
    state = dict(agent=agent.state_dict(), counters=counters, numpy_rng=rng.bit_generator.state,
                 torch_rng=torch.get_rng_state(), python_rng=random.getstate(), numpy_global_rng=np.random.get_state(),
                 cuda_rng=torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None, **names)
    torch_save(state, run_dir / CHECKPOINT_FILE)
    for stale in {*run_dir.glob("replay*.npz"), *run_dir.glob("demo*.npz")} - {run_dir / n for n in names.values() if n}:
        stale.unlink(missing_ok=True)


def checkpoint_buffer(run_dir: Path, which: str) -> Path:
    """The file of the last checkpoint's `which` ("replay" or "demo") buffer."""
    state = load_torch_file(run_dir / CHECKPOINT_FILE, "the training checkpoint", weights_only=False)
    return run_dir / state[which]


def load_checkpoint(run_dir: Path, agent: Agent, replay: ReplayBuffer,
                    demo: ReplayBuffer | None) -> tuple[dict, np.random.Generator]:
    path = run_dir / CHECKPOINT_FILE
    if not path.exists():
        raise ValueError(f"resume: no checkpoint at {path}")
    state = load_torch_file(path, "the training checkpoint", weights_only=False)
    if (state["demo"] is not None) != (demo is not None):
        raise ValueError(f"resume: the run in {run_dir} was {'with' if state['demo'] else 'without'} a demo buffer, "
                         f"this one is {'with' if demo is not None else 'without'}")
    agent.load_state_dict(state["agent"])
    replay.load(run_dir / state["replay"])
    if demo is not None:
        demo.load(run_dir / state["demo"])
    rng = np.random.default_rng()
    rng.bit_generator.state = state["numpy_rng"]
    torch.set_rng_state(state["torch_rng"])
    random.setstate(state["python_rng"])
    np.random.set_state(state["numpy_global_rng"])
    if state["cuda_rng"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda_rng"])
    return state["counters"], rng
