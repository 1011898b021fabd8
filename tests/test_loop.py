"""The training loop on real gymnasium vector envs: counts, autoreset modes, info logging, demos, resume."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from maniskill_tactile.train.config import TrainRunOptions
from maniskill_tactile.train.loop import LoopConfig, checkpoint_buffer, seed_everything, train
from maniskill_tactile.train.replay import ReplayBuffer
from maniskill_tactile.train.sac import SACAgent, SACConfig
from train_helpers import one_torch_thread  # noqa: F401

SMALL = SACConfig(hidden=[16, 16])


class ReachEnv(gym.Env):
    """x moves by the action (bounds [-2, 3]); 5 steps an episode, then terminated with
    info success = x > 0 and a nested reward term; records the actions it was given."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-2.0, 3.0, (1,), np.float32)

    def __init__(self):
        self.actions = []

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, float(self.np_random.uniform(-1, 1))
        return np.array([self.x, 0.0], np.float32), {}

    def step(self, action):
        self.actions.append(float(action[0]))
        self.t, self.x = self.t + 1, self.x + 0.1 * float(action[0])
        end = self.t == 5
        info = dict(success=self.x > 0, terms=dict(distance=abs(self.x))) if end else {}
        return np.array([self.x, self.t], np.float32), -abs(self.x), end, False, info


def sync_env(num_envs=2, mode=AutoresetMode.SAME_STEP, env_id="Pendulum-v1"):
    make = (lambda: ReachEnv()) if env_id == "reach" else (lambda: gym.make(env_id))
    return gym.vector.SyncVectorEnv([make] * num_envs, autoreset_mode=mode)


def make_run(env, n_step=1, seed=0):
    seed_everything(seed)
    obs_dim, action_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    return SACAgent(obs_dim, action_dim, SMALL), ReplayBuffer(obs_dim, action_dim, env.num_envs, n_step=n_step)


RUN_OPTIONS = ("total_steps", "resume")


def quick(out, **kwargs) -> tuple[LoopConfig, TrainRunOptions]:
    """A short loop into `out`: the loop's options and the run's."""
    run = {k: kwargs.pop(k) for k in RUN_OPTIONS if k in kwargs}
    loop = LoopConfig(**dict(dict(learning_starts=100, batch_size=32, checkpoint_every=100, log_every=50), **kwargs))
    return loop, TrainRunOptions(out=out, **dict(dict(total_steps=200, progress=False), **run))


def scalars(run_dir) -> dict[str, list]:
    events = EventAccumulator(str(run_dir / "tb"))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def test_counts_checkpoints_and_tensorboard(tmp_path):
    env = sync_env(2, env_id="reach")
    agent, replay = make_run(env)
    seen = []
    result = train(env, agent, replay, *quick(tmp_path, updates_per_step=0.5),
                   on_checkpoint=lambda step, run_dir: seen.append(step))
    assert result["env_steps"] == 200 and result["updates"] == 50  # (200 - 100) steps at 0.5 updates a step
    assert result["episodes"] == 40 and len(replay) == 200
    assert seen == [100, 200] and checkpoint_buffer(tmp_path, "replay").exists()
    logged = scalars(tmp_path)
    assert len(logged["episode/return"]) == 40 and len(logged["episode/success"]) == 40
    assert "episode/terms/distance" in logged and "agent/critic_loss" in logged
    assert {"speed/env_steps_per_s", "speed/updates_per_s"} <= logged.keys()


def test_actions_are_mapped_to_the_env_bounds_and_stored_normalized(tmp_path):
    env = sync_env(1, env_id="reach")
    agent, replay = make_run(env)
    train(env, agent, replay, *quick(tmp_path, total_steps=100, learning_starts=100))
    actions = np.array(env.envs[0].actions)
    assert actions.min() >= -2 and actions.max() <= 3 and actions.min() < -1.5 and actions.max() > 2.5
    stored = replay.state_dict()["action"][:, 0]
    np.testing.assert_allclose(np.sort(stored), np.sort(-1 + 2 * (actions + 2) / 5), atol=1e-5)


@pytest.mark.parametrize("random_actions", [True, False])
def test_before_learning_starts_the_actions_are_random_or_the_agents_own(tmp_path, random_actions):
    """An actor that always gives 0.5 (pre-tanh, std ~0): with `random_actions` off every stored
    action is its tanh(0.5); on, they spread uniformly over [-1, 1]."""
    env = sync_env(1, env_id="reach")
    agent, replay = make_run(env)
    with torch.no_grad():
        last = agent.actor.net[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([0.5, -20.0]))
    train(env, agent, replay, *quick(tmp_path, total_steps=100, learning_starts=100, random_actions=random_actions))
    stored = replay.state_dict()["action"][:, 0]
    if random_actions:
        assert stored.min() < -0.8 and stored.max() > 0.8
    else:
        np.testing.assert_allclose(stored, np.tanh(0.5), atol=1e-5)


def test_next_step_autoreset_stores_no_reset_step(tmp_path):
    """Episodes of 5 steps: with next-step autoreset every 6th step is a reset and stores nothing."""
    env = sync_env(2, mode=AutoresetMode.NEXT_STEP, env_id="reach")
    agent, replay = make_run(env)
    result = train(env, agent, replay, *quick(tmp_path, total_steps=120, learning_starts=200))
    assert result["env_steps"] == 120 and result["episodes"] == 20 and len(replay) == 100


def test_demos_fill_a_separate_buffer_or_the_online_one(tmp_path):
    filled = []

    def fill_demo(buffer: ReplayBuffer):
        filled.append(buffer)
        for _ in range(10):
            buffer.add(np.zeros((2, 2)), np.ones((2, 1)), np.ones(2), np.zeros((2, 2)), np.zeros(2), np.zeros(2))

    env = sync_env(2, env_id="reach")
    agent, replay = make_run(env)
    train(env, agent, replay, *quick(tmp_path / "a", total_steps=100, learning_starts=100), fill_demo=fill_demo)
    assert filled[-1] is not replay and len(filled[-1]) == 20 and len(replay) == 100
    assert checkpoint_buffer(tmp_path / "a", "demo").exists()
    agent, replay = make_run(env)
    train(env, agent, replay, *quick(tmp_path / "b", total_steps=100, learning_starts=100, demo_share=0.0),
          fill_demo=fill_demo)
    assert filled[-1] is replay and len(replay) == 120


def test_resume_continues_to_the_budget(tmp_path):
    """N straight vs N/2 + resume + N/2: same step count and buffer size (n = 1: with n-step
    returns the sizes differ by the steps still waiting for their n-th). The parameters differ:
    the episodes in progress cannot be saved, so the resumed envs start new ones. Two resumes
    from the same checkpoint give the same parameters."""
    straight_env = sync_env(2)
    agent, replay = make_run(straight_env, n_step=1)
    straight = train(straight_env, agent, replay, *quick(tmp_path / "straight", total_steps=400, updates_per_step=0.5))

    def resumed_run(name):
        env = sync_env(2)
        first_agent, first_replay = make_run(env, n_step=1)
        train(env, first_agent, first_replay, *quick(tmp_path / name, total_steps=200, updates_per_step=0.5))
        agent, replay = make_run(env, n_step=1, seed=123)  # fresh weights: the checkpoint must bring them back
        result = train(env, agent, replay, *quick(tmp_path / name, total_steps=400, updates_per_step=0.5, resume=True))
        return result, agent, replay

    result, resumed_agent, resumed_replay = resumed_run("resumed")
    assert result["env_steps"] == straight["env_steps"] == 400
    assert result["updates"] == straight["updates"] == 150
    assert len(resumed_replay) == len(replay)
    again_result, again_agent, _ = resumed_run("again")
    assert again_result == result
    for a, b in zip(resumed_agent.actor.parameters(), again_agent.actor.parameters()):
        assert torch.equal(a, b)
    assert any(not torch.equal(a, b) for a, b in zip(resumed_agent.actor.parameters(), agent.actor.parameters()))
    steps = [s for s, _ in scalars(tmp_path / "resumed")["speed/env_steps_per_s"]]
    assert steps == sorted(steps) and steps[-1] == 400


def test_async_env_overlaps_and_gives_the_sync_run(tmp_path):
    def run(env, name):
        agent, replay = make_run(env)
        train(env, agent, replay, *quick(tmp_path / name, total_steps=160, learning_starts=80))
        env.close()
        return agent

    sync = run(sync_env(2), "sync")
    overlapped = run(gym.vector.AsyncVectorEnv([lambda: gym.make("Pendulum-v1")] * 2,
                                               autoreset_mode=AutoresetMode.SAME_STEP), "async")
    for a, b in zip(sync.actor.parameters(), overlapped.actor.parameters()):
        assert torch.equal(a, b)


def test_bad_input_raises(tmp_path):
    env = sync_env(2, env_id="reach")
    agent, replay = make_run(env)
    with pytest.raises(ValueError, match="does not match"):
        train(env, agent, ReplayBuffer(3, 1, 2), *quick(tmp_path))
    with pytest.raises(ValueError, match="no checkpoint"):
        train(env, agent, replay, *quick(tmp_path, resume=True))
