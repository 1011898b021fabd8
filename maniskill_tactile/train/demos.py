"""Demo injection: scripted antipodal-grasp episodes, through the training envs themselves (same
observation pipeline, rewards and action box), into a replay buffer before learning starts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from maniskill_tactile.train.replay import ReplayBuffer


def normalize_actions(actions: np.ndarray, space: gym.spaces.Box) -> np.ndarray:
    """Env-unit actions -> the agents' [-1, 1] (clipped to the box, as the env clips them)."""
    return np.clip(2 * (actions - space.low) / (space.high - space.low) - 1, -1, 1).astype(np.float32)


ARM_JOINTS = 7  # the action's arm joint targets; its last entry, the gripper width, gets no noise
NOISE_CORRELATION = 0.9  # per step (20 Hz): the noise drifts the arm over ~10 steps instead of jittering it


def fill_demonstrations(envs: gym.vector.VectorEnv, buffer: ReplayBuffer, episodes: int, seed: int,
                        action_noise: float = 0.0) -> dict:
    """Run the scripted grasp in every env of `envs` (training envs with same-step autoreset)
    until `episodes` episodes have ended; store their transitions in `buffer`. Returns the
    demos' count and success rate.

    With `action_noise` > 0 the envs execute the scripted arm joint targets plus a noise that is
    correlated in time (AR(1), std `action_noise` in the agents' [-1, 1] units), and the buffer
    stores the scripted action (DART, Laskey et al. 2017). The demos then show states off the
    plan, labelled with the way back to it. The scripted targets are absolute and planned once
    an episode, so the labels are those of the noise-free demo."""
    space = envs.single_action_space
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=seed)
    noise = np.zeros((envs.num_envs, ARM_JOINTS))
    low, high = space.low[:ARM_JOINTS], space.high[:ARM_JOINTS]
    innovation = action_noise * np.sqrt(1 - NOISE_CORRELATION ** 2)  # keeps the noise's std at action_noise
    successes: list[bool] = []
    while len(successes) < episodes:
        actions = np.stack(envs.call("demo_action"))
        executed = actions.copy()
        if action_noise > 0:
            noise = NOISE_CORRELATION * noise + innovation * rng.standard_normal(noise.shape)
            executed[:, :ARM_JOINTS] = np.clip(actions[:, :ARM_JOINTS] + noise * (high - low) / 2, low, high)
        next_obs, reward, terminated, truncated, info = envs.step(executed)
        done = terminated | truncated
        final_obs = next_obs.copy()
        if done.any():
            final_obs[done] = np.stack(info["final_obs"][done])
            successes += [bool(info["final_info"]["success"][i]) for i in np.flatnonzero(done)]
            noise[done] = 0.0  # each episode starts on its plan
        buffer.add(obs, normalize_actions(actions, space), reward, final_obs, terminated, truncated)
        obs = next_obs
    return dict(demo_episodes=len(successes), demo_success_rate=float(np.mean(successes)))
