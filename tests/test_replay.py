"""The replay buffer: n-step returns per stream, episode ends, lazy growth, exact save/load, demo mixing."""

import numpy as np
import pytest
import torch

from maniskill_tactile.train.replay import MIN_ROWS, DemoMixSampler, ReplayBuffer


def stored(buffer: ReplayBuffer) -> dict[str, np.ndarray]:
    return {k: v for k, v in buffer.state_dict().items() if k in ("obs", "action", "reward", "next_obs", "discount")}


def run_episode(buffer, rewards, terminated_at_end: bool, first_obs: float = 0.0):
    """One stream (num_envs=1): obs of step t is first_obs + t, so next_obs tells which step it is."""
    for t, r in enumerate(rewards):
        end = t == len(rewards) - 1
        buffer.add([[first_obs + t]], [[0.1 * t]], [r], [[first_obs + t + 1]],
                   [end and terminated_at_end], [end and not terminated_at_end])


def expected_n_step(rewards, n, gamma, terminated):
    """(obs, reward, next_obs, discount) of each step, computed straight from the definition."""
    rows, T = [], len(rewards)
    for t in range(T):
        m = min(n, T - t)
        ret = sum(gamma ** i * rewards[t + i] for i in range(m))
        ends_inside = t + m == T
        rows.append((t, ret, t + m, 0.0 if (ends_inside and terminated) else gamma ** m))
    return rows


@pytest.mark.parametrize("terminated", [True, False])
@pytest.mark.parametrize("n_step", [1, 3])
def test_n_step_returns_of_one_episode(terminated, n_step):
    rewards, gamma = [1.0, 2.0, 3.0, 4.0, 5.0], 0.5
    buffer = ReplayBuffer(obs_dim=1, action_dim=1, n_step=n_step, gamma=gamma)
    run_episode(buffer, rewards, terminated)
    data = stored(buffer)
    got = sorted(zip(data["obs"][:, 0], data["reward"], data["next_obs"][:, 0], data["discount"]))
    want = expected_n_step(rewards, n_step, gamma, terminated)
    assert len(buffer) == len(rewards)
    np.testing.assert_allclose(np.array(got), np.array(want, dtype=np.float64), rtol=1e-6)
    np.testing.assert_allclose(np.sort(data["action"][:, 0]), 0.1 * np.arange(5), rtol=1e-6)


def test_streams_and_episodes_never_mix():
    """Stream 0 has episodes of 2 steps, stream 1 one of 4: no return crosses an episode or a stream."""
    buffer = ReplayBuffer(obs_dim=1, action_dim=1, num_envs=2, n_step=3, gamma=1.0)
    for t in range(4):
        obs = [[100 + t % 2], [200 + t]]  # stream 0 restarts at 100 after its episode of 2 steps
        rewards = [10 ** (t % 2), 1000 * 10 ** t]
        buffer.add(obs, [[0], [0]], rewards, [[101 + t % 2], [201 + t]],
                   terminated=[t % 2 == 1, t == 3], truncated=[False, False])
    data = stored(buffer)
    by_obs = {float(o): (float(r), float(n), float(d)) for o, r, n, d in
              zip(data["obs"][:, 0], data["reward"], data["next_obs"][:, 0], data["discount"]) if o < 200}
    assert len(buffer) == 8
    assert sorted(data["obs"][:, 0].tolist()) == [100, 100, 101, 101, 200, 201, 202, 203]
    assert by_obs[100.0] == (11.0, 102.0, 0.0)  # 1 + 10, ends with its episode
    assert by_obs[101.0] == (10.0, 102.0, 0.0)
    stream1 = {float(o): (float(r), float(n), float(d)) for o, r, n, d in
               zip(data["obs"][:, 0], data["reward"], data["next_obs"][:, 0], data["discount"]) if o >= 200}
    assert stream1[200.0] == (111000.0, 203.0, 1.0)  # 3 steps, episode goes on: bootstrap, gamma^3 = 1
    assert stream1[201.0] == (1110000.0, 204.0, 0.0)


def test_inactive_streams_add_nothing():
    buffer = ReplayBuffer(obs_dim=1, action_dim=1, num_envs=2)
    buffer.add([[1], [2]], [[0], [0]], [1, 2], [[3], [4]], [False, False], [False, False], active=[False, True])
    assert len(buffer) == 1 and stored(buffer)["obs"][0, 0] == 2


def test_end_episodes_stores_waiting_steps_as_truncated():
    buffer = ReplayBuffer(obs_dim=1, action_dim=1, n_step=5, gamma=0.5)
    for t in range(3):
        buffer.add([[t]], [[0]], [1.0], [[t + 1]], [False], [False])
    assert len(buffer) == 0
    buffer.end_episodes()
    data = stored(buffer)
    np.testing.assert_allclose(data["reward"], [1.75, 1.5, 1.0])
    np.testing.assert_allclose(data["discount"], [0.125, 0.25, 0.5])
    assert (data["next_obs"] == 3).all()


def test_memory_grows_with_content_not_capacity():
    buffer = ReplayBuffer(obs_dim=400, action_dim=8, num_envs=4, capacity=2_000_000)
    for _ in range(10):
        buffer.add(np.ones((4, 400)), np.zeros((4, 8)), np.zeros(4), np.ones((4, 400)), np.zeros(4), np.zeros(4))
    assert len(buffer) == 40 and buffer.allocated_rows == MIN_ROWS
    for _ in range(300):
        buffer.add(np.ones((4, 400)), np.zeros((4, 8)), np.zeros(4), np.ones((4, 400)), np.zeros(4), np.zeros(4))
    assert len(buffer) == 1240 and buffer.allocated_rows == 2 * MIN_ROWS


def test_full_buffer_overwrites_the_oldest():
    buffer = ReplayBuffer(obs_dim=1, action_dim=1, capacity=8)
    for t in range(20):
        buffer.add([[t]], [[0]], [t], [[t + 1]], [False], [False])
    assert len(buffer) == 8 and buffer.allocated_rows == 8
    assert sorted(stored(buffer)["obs"][:, 0].tolist()) == list(range(12, 20))


def test_save_load_gives_the_same_samples_and_continues_the_same(tmp_path):
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(obs_dim=3, action_dim=2, num_envs=2, capacity=50, n_step=3, gamma=0.9)

    def add_random(b, r):
        b.add(r.normal(size=(2, 3)), r.uniform(-1, 1, (2, 2)), r.normal(size=2), r.normal(size=(2, 3)),
              r.random(2) < 0.1, r.random(2) < 0.1)

    for _ in range(40):  # wraps around: 80 steps into 50 rows
        add_random(buffer, rng)
    buffer.save(tmp_path / "replay.npz")
    loaded = ReplayBuffer(obs_dim=3, action_dim=2, num_envs=2, capacity=50, n_step=3, gamma=0.9)
    loaded.load(tmp_path / "replay.npz")
    a, b = buffer.sample(64, np.random.default_rng(1)), loaded.sample(64, np.random.default_rng(1))
    assert a.demo is None and b.demo is None  # a plain buffer has no demo rows
    for x, y in zip(a[:-1], b[:-1]):
        assert torch.equal(x, y)
    steps_a, steps_b = np.random.default_rng(2), np.random.default_rng(2)
    for _ in range(5):  # the waiting steps were saved too
        add_random(buffer, steps_a)
        add_random(loaded, steps_b)
    for name, values in buffer.state_dict().items():
        np.testing.assert_array_equal(values, loaded.state_dict()[name], err_msg=name)


def test_load_refuses_other_settings(tmp_path):
    ReplayBuffer(obs_dim=3, action_dim=2, n_step=3).save(tmp_path / "r.npz")
    with pytest.raises(ValueError, match="n_step"):
        ReplayBuffer(obs_dim=3, action_dim=2, n_step=1).load(tmp_path / "r.npz")


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="n_step=0"):
        ReplayBuffer(obs_dim=3, action_dim=2, n_step=0)
    with pytest.raises(ValueError, match="demo_share=1.5"):
        DemoMixSampler(ReplayBuffer(3, 2), None, demo_share=1.5)


def filled(marker: float, count: int = 10) -> ReplayBuffer:
    buffer = ReplayBuffer(obs_dim=1, action_dim=1)
    for _ in range(count):
        buffer.add([[marker]], [[0]], [0], [[marker]], [False], [False])
    return buffer


@pytest.mark.parametrize("share, demo_rows", [(0.5, 128), (0.25, 64), (0.0, 0), (1.0, 256)])
def test_demo_share_of_each_batch(share, demo_rows):
    sampler = DemoMixSampler(filled(1.0), filled(-1.0), demo_share=share)
    batch = sampler.sample(256, np.random.default_rng(0))
    assert batch.obs.shape == (256, 1) and batch.obs.dtype == torch.float32
    assert int((batch.obs == -1).sum()) == demo_rows
    assert torch.equal(batch.demo, batch.obs[:, 0] == -1)  # the mask marks exactly the demo rows


def test_demos_fill_the_batch_until_online_data_arrives():
    sampler = DemoMixSampler(ReplayBuffer(obs_dim=1, action_dim=1), filled(-1.0))
    batch = sampler.sample(32, np.random.default_rng(0))
    assert (batch.obs == -1).all() and batch.demo.all()
    sampler = DemoMixSampler(filled(1.0), ReplayBuffer(obs_dim=1, action_dim=1))
    batch = sampler.sample(32, np.random.default_rng(0))
    assert (batch.obs == 1).all() and not batch.demo.any()
