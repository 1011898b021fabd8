"""Demo injection: scripted antipodal-grasp episodes, through the training envs themselves (same
observation pipeline, rewards and action box), into a replay buffer before learning starts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from maniskill_tactile.train.replay import ReplayBuffer


def normalize_actions(actions: np.ndarray, space: gym.spaces.Box) -> np.ndarray:
    """Env-unit actions -> the agents' [-1, 1] (clipped to the box, as the env clips them)."""
    return np.clip(2 * (actions - space.low) / (space.high - space.low) - 1, -1, 1).astype(np.float32)


def fill_demonstrations(envs: gym.vector.VectorEnv, buffer: ReplayBuffer, episodes: int, seed: int) -> dict:
    """Run the scripted grasp in every env of `envs` (training envs with same-step autoreset)
    until `episodes` episodes have ended; store their transitions in `buffer`. Returns the
    demos' count and success rate."""
    space = envs.single_action_space
    obs, _ = envs.reset(seed=seed)
    successes: list[bool] = []
    while len(successes) < episodes:
        actions = np.stack(envs.call("demo_action"))
        next_obs, reward, terminated, truncated, info = envs.step(actions)
        done = terminated | truncated
        final_obs = next_obs.copy()
        if done.any():
            final_obs[done] = np.stack(info["final_obs"][done])
            successes += [bool(info["final_info"]["success"][i]) for i in np.flatnonzero(done)]
        buffer.add(obs, normalize_actions(actions, space), reward, final_obs, terminated, truncated)
        obs = next_obs
    return dict(demo_episodes=len(successes), demo_success_rate=float(np.mean(successes)))
