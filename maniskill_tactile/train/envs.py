"""The envs a training run steps: TactileGrasp-v1 seen through the policy input, in worker
processes on CPU (one env each, PhysX CPU runs one env per process).

Each worker builds the env, loads the frozen encoder (image mode) and applies `PolicyObservation`,
so the encoder runs beside the simulation in the worker and only the flat policy input crosses
to the learner. The vector env resets an ended env in the same step (final observation in the
info), which keeps demonstrations and online steps free of reset transitions.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from maniskill_tactile.config import EnvConfig
from maniskill_tactile.train.observation import PolicyObservation

ENV_ID = "TactileGrasp-v1"
# The joint-position box the policy acts in: the range of the scripted grasps' joint targets over
# train10 and three primitives (24 episodes, measured 2026-12-16: joint 1 -0.11..0.11, 2 -0.32..0.94,
# 3 -0.09..0.10, 4 -2.31..-1.44, 5 -0.09..0.08, 6 1.87..2.81, 7 -0.69..2.29 rad), padded by 0.3 rad.
# Over the Panda's full joint range, most of a policy's random actions would point the hand away
# from the table. Gripper: its full width range, metres.
POLICY_ACTION_LOW = np.array([-0.41, -0.62, -0.39, -2.61, -0.39, 1.57, -0.99, 0.0], np.float32)
POLICY_ACTION_HIGH = np.array([0.41, 1.24, 0.40, -1.14, 0.38, 3.11, 2.59, 0.08], np.float32)
REWARD_MODE = "dense"  # the paper's terms unscaled (grasp reward up to 1000); the run scales them


class TrainingEnv(gym.Wrapper):
    """One CPU env as a plain gymnasium env of the policy input: numpy, unbatched, actions in the
    policy's joint box, rewards scaled; `demo_action()` gives the scripted grasp's action for
    the current step (demonstrations through the very same env and pipeline)."""

    def __init__(self, env: gym.Env, encoder, reward_scale: float, demo_noise: float):
        from maniskill_tactile.policies import ScriptedPolicy

        wrapped = PolicyObservation(env, encoder)
        super().__init__(wrapped)
        self.observation_space = wrapped.single_observation_space
        self.action_space = gym.spaces.Box(POLICY_ACTION_LOW, POLICY_ACTION_HIGH, dtype=np.float32)
        self.reward_scale = reward_scale
        self.scripted = ScriptedPolicy(env.unwrapped, demo_noise)
        self._episodes = 0

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._demo_ready = False
        return obs[0].cpu().numpy(), _unbatch(info)

    def step(self, action):
        import torch

        clipped = np.clip(action, POLICY_ACTION_LOW, POLICY_ACTION_HIGH)
        obs, reward, terminated, truncated, info = self.env.step(torch.as_tensor(clipped[None], dtype=torch.float32))
        return (obs[0].cpu().numpy(), float(reward[0]) * self.reward_scale, bool(terminated[0]),
                bool(truncated[0]), _unbatch(info))

    def demo_action(self) -> np.ndarray:
        """The scripted antipodal grasp's action for the current step, in env units."""
        if not self._demo_ready:  # planned once per episode, from the object's pose at its start
            self.scripted.reset(seed=self._episodes)
            self._episodes, self._demo_ready = self._episodes + 1, True
        return self.scripted.act(None)[0].cpu().numpy()


def _unbatch(info: dict) -> dict:
    """The info of env 0 as python/numpy scalars (what a gymnasium vector env aggregates)."""
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _unbatch(value)
        elif hasattr(value, "shape") and len(value.shape) >= 1:
            out[key] = value[0].item() if value[0].numel() == 1 else value[0].cpu().numpy()
        else:
            out[key] = value
    return out


def _worker(config: EnvConfig, encoder_path: str | None, reward_scale: float, demo_noise: float) -> gym.Env:
    from maniskill_tactile.cpu_env import configure_env_process, freeze_process_objects

    configure_env_process()
    import maniskill_tactile.envs  # noqa: F401  (registers the task in this process)

    obs_mode = "rgb" if encoder_path else "state_dict"
    env = gym.make(ENV_ID, num_envs=1, sim_backend="physx_cpu", config=config, obs_mode=obs_mode,
                   reward_mode=REWARD_MODE)
    encoder = None
    if encoder_path:
        from maniskill_tactile.encoders import load_encoder

        encoder = load_encoder(encoder_path)
    freeze_process_objects()
    return TrainingEnv(env, encoder, reward_scale, demo_noise)


def make_training_envs(config: EnvConfig, num_envs: int, encoder_path: str | None, reward_scale: float,
                       demo_noise: float = 0.0) -> gym.vector.VectorEnv:
    """`num_envs` training envs, each in its own process (same-step autoreset)."""
    if num_envs < 1:
        raise ValueError(f"num_envs={num_envs!r} is not allowed; it must be >= 1")
    factory = lambda: _worker(config, encoder_path, reward_scale, demo_noise)  # noqa: E731
    return gym.vector.AsyncVectorEnv([factory] * num_envs, context="forkserver",
                                     autoreset_mode=AutoresetMode.SAME_STEP)
