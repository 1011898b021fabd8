"""MPO: the E-step dual and weights, the decoupled KLs, the Lagrange multipliers, and one update."""

import numpy as np
import pytest
import torch

from maniskill_tactile.train.mpo import (MPOAgent, MPOConfig, decoupled_kl, out_of_bound_penalty, positive,
                                         temperature_dual)
from train_helpers import one_torch_thread, random_batch, saved_and_loaded  # noqa: F401

SMALL = MPOConfig(hidden=[32, 32], num_samples=8)


def gaussian_kl(mu1, s1, mu2, s2):
    """KL(N(mu1, s1^2) || N(mu2, s2^2)) per dimension, the textbook formula."""
    return np.log(s2 / s1) + (s1 ** 2 + (mu1 - mu2) ** 2) / (2 * s2 ** 2) - 0.5


def test_temperature_dual_and_weights_match_numpy():
    q = np.array([[1.0, -2.0, 0.5], [3.0, 0.0, 0.5], [-1.0, 4.0, 0.5], [2.0, 1.0, 0.5]])  # (N=4, B=3)
    eta, epsilon = 2.0, 0.1
    loss, weights = temperature_dual(torch.tensor(q), torch.tensor(eta, dtype=torch.float64), epsilon)
    expected_loss = eta * epsilon + eta * np.mean(np.log(np.mean(np.exp(q / eta), axis=0)))
    expected_weights = np.exp(q / eta) / np.exp(q / eta).sum(axis=0)
    assert loss.item() == pytest.approx(expected_loss, rel=1e-9)
    np.testing.assert_allclose(weights.numpy(), expected_weights, rtol=1e-9)
    np.testing.assert_allclose(weights[:, 2].numpy(), 0.25)  # equal values, equal weights


def test_temperature_gradient_points_to_the_dual_minimum():
    """d/d eta of the dual is epsilon - KL(weights || uniform): a too-peaked softmax raises eta."""
    q = torch.tensor([[10.0], [0.0], [0.0], [0.0]])
    for eta, sign in ((0.5, -1), (1000.0, 1)):  # cold: KL > epsilon, gradient < 0; hot: KL ~ 0 < epsilon
        temperature = torch.tensor(eta, requires_grad=True)
        loss, weights = temperature_dual(q, temperature, epsilon=0.1)
        loss.backward()
        kl_to_uniform = (weights * torch.log(weights * 4)).sum()
        assert temperature.grad.item() == pytest.approx(0.1 - kl_to_uniform.item(), abs=1e-6)
        assert np.sign(temperature.grad.item()) == sign


def test_decoupled_kls_match_the_gaussian_kl():
    rng = np.random.default_rng(0)
    mean, target_mean = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    std, target_std = rng.uniform(0.1, 2, (5, 3)), rng.uniform(0.1, 2, (5, 3))
    kl_mean, kl_std = decoupled_kl(*(torch.tensor(x) for x in (mean, std, target_mean, target_std)))
    np.testing.assert_allclose(kl_mean.numpy(), gaussian_kl(target_mean, target_std, mean, target_std).sum(-1), rtol=1e-9)
    np.testing.assert_allclose(kl_std.numpy(), gaussian_kl(target_mean, target_std, target_mean, std).sum(-1), rtol=1e-9)


def test_out_of_bound_penalty():
    actions = torch.tensor([[0.5, -0.9], [1.3, 0.0], [-2.0, 1.4]])
    np.testing.assert_allclose(out_of_bound_penalty(actions).numpy(), [0.0, -0.3, -np.hypot(1.0, 0.4)], rtol=1e-6)


def test_one_update_changes_the_networks_and_logs_finite_values():
    torch.manual_seed(0)
    agent = MPOAgent(4, 2, SMALL)
    before = [p.clone() for p in (*agent.policy.parameters(), *agent.critic.parameters())]
    logs = agent.update(random_batch())
    after = [*agent.policy.parameters(), *agent.critic.parameters()]
    assert all(not torch.equal(a, b) for a, b in zip(before, after))
    assert {"temperature", "kl_mean", "kl_std", "critic_loss", "policy_loss", "alpha_mean", "alpha_std"} <= logs.keys()
    assert all(np.isfinite(v) for v in logs.values())


def test_a_violated_kl_raises_its_multiplier_and_a_kept_one_lowers_it():
    torch.manual_seed(0)
    agent = MPOAgent(4, 2, SMALL)
    alpha_mean, alpha_std = (positive(agent.duals[k]).item() for k in ("alpha_mean", "alpha_std"))
    agent.update(random_batch())  # online == target: both KLs 0, inside their bounds
    assert positive(agent.duals["alpha_mean"]).item() < alpha_mean
    assert positive(agent.duals["alpha_std"]).item() < alpha_std

    with torch.no_grad():  # move the online policy far from the target: both KLs violated
        last = agent.policy.net[-1]
        last.bias += torch.tensor([3.0, 3.0, 2.0, 2.0])
    alpha_mean, alpha_std = (positive(agent.duals[k]).item() for k in ("alpha_mean", "alpha_std"))
    logs = agent.update(random_batch(seed=1))
    assert logs["kl_mean"] > SMALL.epsilon_mean and logs["kl_std"] > SMALL.epsilon_std
    assert positive(agent.duals["alpha_mean"]).item() > alpha_mean
    assert positive(agent.duals["alpha_std"]).item() > alpha_std


def test_targets_are_copied_every_period():
    torch.manual_seed(0)
    agent = MPOAgent(4, 2, MPOConfig(hidden=[16], num_samples=4, target_update_period=3))
    for step in range(1, 4):
        agent.update(random_batch(seed=step))
        same = all(torch.equal(a, b) for a, b in zip(agent.policy.parameters(), agent.target_policy.parameters()))
        assert same == (step == 3)
    assert all(torch.equal(a, b) for a, b in zip(agent.critic.parameters(), agent.target_critic.parameters()))


def test_actions_are_clipped_and_state_round_trips():
    torch.manual_seed(0)
    agent = MPOAgent(4, 2, SMALL)
    with torch.no_grad():
        agent.policy.net[-1].bias += torch.tensor([5.0, -5.0, 0.0, 0.0])
    obs = torch.randn(100, 4)
    action = agent.act(obs)
    assert action.shape == (100, 2) and action.abs().max() <= 1
    assert (agent.act(obs, deterministic=True) == torch.tensor([1.0, -1.0])).all()

    agent.update(random_batch())
    copy = MPOAgent(4, 2, SMALL)
    copy.load_state_dict(saved_and_loaded(agent.state_dict()))
    torch.manual_seed(1)
    logs = agent.update(random_batch(seed=2))
    torch.manual_seed(1)
    assert copy.update(random_batch(seed=2)) == logs and copy.num_updates == 2
