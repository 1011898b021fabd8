"""The CPU path: one unbatched numpy gymnasium env per process, vectorized over processes."""

import gc
import os

import gymnasium as gym
import torch

from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

ENV_ID = "TactileGrasp-v1"


def make_cpu_env(**kwargs) -> gym.Env:
    """`TactileGrasp-v1` on physx_cpu as a plain gymnasium env (numpy, unbatched): what SB3 takes."""
    import maniskill_tactile.envs  # noqa: F401  (registers the task in the worker process too)

    # One env per process, so intra-op threads only take cores from the other processes
    # (measured: ~15% more steps/s with one torch thread on 2 cores).
    torch.set_num_threads(1)
    # Likewise Mesa's software Vulkan: it rasterizes on a thread per core unless LP_NUM_THREADS
    # says otherwise (read when the renderer starts). At the wrist camera's size the threads
    # mostly wait on each other: one process on 2 cores used 17% more CPU for the same frames/s
    # with them, and took that from the collector's writing process. 0 renders in the caller.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    env = gym.make(ENV_ID, num_envs=1, sim_backend="physx_cpu", **kwargs)
    # ManiSkill runs a full gc.collect() on every reconfiguring reset (one per episode here, to
    # load its object): ~0.15 s over the ~10^6 objects that torch, SAPIEN and the renderer keep
    # for the process's life. Frozen, they are no longer traversed.
    gc.freeze()
    return CPUGymWrapper(env)


def make_cpu_vec_env(num_envs: int, **kwargs) -> gym.vector.AsyncVectorEnv:
    """`num_envs` CPU envs in separate processes (PhysX CPU runs one env per process)."""
    if num_envs < 1:
        raise ValueError(f"num_envs={num_envs!r} is not allowed; it must be >= 1")
    return gym.vector.AsyncVectorEnv([lambda: make_cpu_env(**kwargs) for _ in range(num_envs)],
                                     context="forkserver")
