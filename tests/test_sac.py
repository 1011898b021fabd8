"""Our SAC (and its critic ensemble), and the SB3 reference subclass keeping two learning rates."""

import copy

import numpy as np
import pytest
import torch
from torch import distributions as D

from maniskill_tactile.train import sac
from maniskill_tactile.train.networks import CriticEnsemble, adam
from maniskill_tactile.train.sac import SACAgent, SACConfig, SquashedGaussianActor
from maniskill_tactile.train.sb3_sac import SB3SAC
from train_helpers import one_torch_thread, random_batch, saved_and_loaded  # noqa: F401

SMALL = SACConfig(hidden=[32, 32])


def test_critic_ensemble_is_independent_mlps_on_the_concatenation():
    torch.manual_seed(0)
    critic = CriticEnsemble(5, 2, [8, 8], num_critics=3)
    obs, action = torch.randn(4, 5), torch.randn(4, 2)
    q = critic(obs, action)
    for e in range(3):  # member e as a plain MLP on [obs, action]
        h = torch.cat([obs, action], -1) @ torch.cat([critic.obs_weight[e], critic.action_weight[e]]) + critic.biases[0][e]
        for weight, bias in zip(critic.weights, critic.biases[1:]):
            h = torch.relu(h) @ weight[e] + bias[e]
        torch.testing.assert_close(q[e], h[:, 0])
    samples = torch.randn(6, 4, 2)  # N samples per state
    torch.testing.assert_close(critic(obs, samples)[:, 2], critic(obs, samples[2]))


def test_detached_critic_passes_gradient_to_the_action_only():
    critic = CriticEnsemble(5, 2, [8], num_critics=2)
    action = torch.randn(4, 2, requires_grad=True)
    critic(torch.randn(4, 5), action, detach_params=True).sum().backward()
    assert action.grad.abs().sum() > 0 and all(p.grad is None for p in critic.parameters())


def test_squashed_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    actor = SquashedGaussianActor(4, 3, SMALL)
    obs = torch.randn(10, 4)
    action, log_prob = actor(obs)
    mean, log_std = actor.net(obs).chunk(2, -1)
    reference = D.TransformedDistribution(D.Normal(mean, log_std.clamp(-20, 2).exp()), [D.TanhTransform()])
    torch.testing.assert_close(log_prob, reference.log_prob(action).sum(-1), rtol=1e-4, atol=1e-4)
    assert action.abs().max() < 1


def test_one_update_moves_every_network_and_polyak_targets():
    torch.manual_seed(0)
    agent = SACAgent(4, 2, SMALL)
    actor_before = [p.clone() for p in agent.actor.parameters()]
    critic_before = [p.clone() for p in agent.critic.parameters()]
    target_before = [p.clone() for p in agent.target_critic.parameters()]
    alpha_before = agent.log_alpha.item()
    logs = agent.update(random_batch())
    assert all(not torch.equal(a, b) for a, b in zip(actor_before, agent.actor.parameters()))
    assert all(not torch.equal(a, b) for a, b in zip(critic_before, agent.critic.parameters()))
    assert agent.log_alpha.item() != alpha_before
    for old, new, target in zip(target_before, agent.critic.parameters(), agent.target_critic.parameters()):
        torch.testing.assert_close(target, (1 - SMALL.tau) * old + SMALL.tau * new)
    assert {"critic_loss", "actor_loss", "alpha", "q", "entropy", "bc_loss", "bc_share"} == logs.keys()
    assert all(np.isfinite(v) for v in logs.values())


def test_critic_learns_a_fixed_target():
    """Terminal transitions (discount 0): Q(s, a) must approach the reward."""
    torch.manual_seed(0)
    agent = SACAgent(4, 2, SMALL)
    batch = random_batch()._replace(discount=torch.zeros(64))
    first = agent.update(batch)["critic_loss"]
    for _ in range(300):
        last = agent.update(batch)["critic_loss"]
    assert last < 0.25 * first


def test_state_round_trips():
    torch.manual_seed(0)
    agent = SACAgent(4, 2, SMALL)
    agent.update(random_batch())
    copy = SACAgent(4, 2, SMALL)
    copy.load_state_dict(saved_and_loaded(agent.state_dict()))
    torch.manual_seed(1)
    logs = agent.update(random_batch(seed=1))
    torch.manual_seed(1)
    assert copy.update(random_batch(seed=1)) == logs
    obs = torch.randn(3, 4)
    assert torch.equal(agent.act(obs, deterministic=True), copy.act(obs, deterministic=True))


def demo_batch(size=64, seed=0):
    """A random batch whose second half are demo rows."""
    return random_batch(size=size, seed=seed)._replace(demo=torch.arange(size) >= size // 2)


def test_bc_loss_counts_only_demo_rows_the_critic_prefers():
    torch.manual_seed(0)
    agent = SACAgent(4, 2, SACConfig(hidden=[32, 32], bc_weight=1.0))
    batch = demo_batch(size=8)
    mean_action = torch.tanh(agent.actor.net(batch.obs).chunk(2, -1)[0])
    q_demo = torch.tensor([9., 9., 9., 9., 2., 0., 5., 1.])
    q_pi = torch.tensor([0., 0., 0., 0., 1., 1., 1., 1.])  # rows 4 and 6 pass the filter; 0-3 are no demos
    loss, share = agent._bc_loss(batch, lambda: q_demo, q_pi, mean_action)
    error = ((mean_action - batch.action) ** 2).sum(-1)
    torch.testing.assert_close(loss, (error[4] + error[6]) / 4)
    assert share.item() == 0.5
    agent.cfg.bc_q_filter = False
    loss, share = agent._bc_loss(batch, lambda: q_demo, q_pi, mean_action)
    torch.testing.assert_close(loss, error[4:].mean())
    assert share.item() == 1


@pytest.mark.parametrize("batch", [random_batch(), demo_batch()._replace(demo=torch.zeros(64, dtype=torch.bool))])
def test_bc_loss_is_zero_without_demo_rows(batch):
    agent = SACAgent(4, 2, SACConfig(hidden=[32, 32], bc_weight=1.0))
    assert agent.update(batch)["bc_loss"] == 0


def test_without_bc_weight_demo_rows_change_nothing():
    runs = []
    for batch in (random_batch(), demo_batch()):
        torch.manual_seed(0)
        agent = SACAgent(4, 2, SMALL)
        torch.manual_seed(1)
        runs.append((agent.update(batch), [p.clone() for p in agent.actor.parameters()]))
    (logs, actor), (demo_logs, demo_actor) = runs
    assert demo_logs["bc_loss"] == 0 and logs | {"bc_share": 0.0} == demo_logs | {"bc_share": 0.0}
    assert all(torch.equal(a, b) for a, b in zip(actor, demo_actor))


def test_bc_pulls_the_deterministic_action_to_the_demos():
    batch = demo_batch()
    batch = batch._replace(action=0.8 * torch.tanh(batch.obs[:, :2]))  # demos acting on what they observe
    errors = {}
    for bc_weight in (0.0, 10.0):
        torch.manual_seed(0)
        agent = SACAgent(4, 2, SACConfig(hidden=[32, 32], actor_lr=1e-3, bc_weight=bc_weight))
        for _ in range(300):
            agent.update(batch)
        demo = batch.demo
        errors[bc_weight] = ((agent.act(batch.obs[demo], deterministic=True) - batch.action[demo]) ** 2).mean().item()
    assert errors[10.0] < 0.5 * errors[0.0], errors


def test_bc_pretraining_fits_the_demo_actions_and_moves_only_the_actor():
    batch = demo_batch()
    batch = batch._replace(action=0.8 * torch.tanh(batch.obs[:, :2]), demo=torch.ones(len(batch.obs), dtype=torch.bool))
    torch.manual_seed(0)
    agent = SACAgent(4, 2, SACConfig(hidden=[32, 32], bc_pretrain_steps=300))
    critic_before = [p.clone() for p in (*agent.critic.parameters(), *agent.target_critic.parameters())]
    actor_before = [p.clone() for p in agent.actor.parameters()]
    before = ((agent.act(batch.obs, deterministic=True) - batch.action) ** 2).sum(-1).mean().item()
    logs = agent.pretrain(lambda: batch)
    after = ((agent.act(batch.obs, deterministic=True) - batch.action) ** 2).sum(-1).mean().item()
    assert logs["bc_pretrain_loss"] == pytest.approx(after, rel=0.2) and after < 0.1 * before, (before, after)
    assert all(torch.equal(a, b) for a, b in zip(critic_before, (*agent.critic.parameters(),
                                                                   *agent.target_critic.parameters())))
    assert all(not torch.equal(a, b) for a, b in zip(actor_before, agent.actor.parameters()))
    for optimizer in (agent.actor_optimizer, agent.critic_optimizer, agent.alpha_optimizer):
        assert optimizer.state_dict()["state"] == {}  # the online optimizers have taken no step
    agent.cfg.bc_pretrain_steps = 0
    assert agent.pretrain(lambda: batch) == {}


@pytest.mark.parametrize("steps, final_lr", [(50, 1e-5), (300, 1e-4), (7, 5e-4)])
def test_a_decaying_fit_steps_from_its_learning_rate_down_to_the_final_one(steps, final_lr, monkeypatch):
    batch = demo_batch()._replace(demo=torch.ones(64, dtype=torch.bool))
    rates = []

    def recording_adam(params, lr):
        optimizer = adam(params, lr)
        optimizer.register_step_pre_hook(lambda optimizer, args, kwargs: rates.append(optimizer.param_groups[0]["lr"]))
        return optimizer

    monkeypatch.setattr(sac, "adam", recording_adam)
    SACAgent(4, 2, SACConfig(hidden=[16], bc_pretrain_steps=steps, bc_pretrain_final_lr=final_lr)).pretrain(lambda: batch)
    assert len(rates) == steps and rates[0] == 1e-3
    assert all(later <= earlier for earlier, later in zip(rates, rates[1:]))
    assert final_lr < rates[-1] < final_lr + (1e-3 - final_lr) * 0.05  # the cosine's last step: near the final rate
    fits = []
    for final in (None, 1e-3):  # decaying to its own rate: the constant fit, bit for bit
        torch.manual_seed(0)
        agent = SACAgent(4, 2, SACConfig(hidden=[16], bc_pretrain_steps=steps, bc_pretrain_final_lr=final))
        agent.pretrain(lambda: batch)
        fits.append([p.detach().clone() for p in agent.actor.parameters()])
    assert all(torch.equal(a, b) for a, b in zip(*fits))


@pytest.mark.parametrize("spread", [0.05, 0.2, 0.6])
def test_the_spread_fit_gives_the_actor_the_demos_spread(spread):
    """Demo actions tanh(f(obs) + spread * noise), fresh rows each batch: with `bc_fit_spread` the
    actor's std (pre-tanh) ends near the demos' spread around its fit (the noise's and the fit's
    own error); without it the std stays where the untrained head put it. The mean is the same
    fit either way, bit for bit."""
    generator = torch.Generator()

    def demo_rows():
        obs = torch.randn((256, 4), generator=generator)
        action = torch.tanh(0.5 * obs[:, :2] + spread * torch.randn((256, 2), generator=generator))
        return random_batch(size=256)._replace(obs=obs, action=action, demo=torch.ones(256, dtype=torch.bool))

    stds, means = {}, {}
    for fit_spread in (True, False):
        generator.manual_seed(1)
        torch.manual_seed(0)
        agent = SACAgent(4, 2, SACConfig(hidden=[32, 32], bc_pretrain_steps=3000, bc_fit_spread=fit_spread))
        logs = agent.pretrain(demo_rows)
        assert ("bc_spread_loss" in logs) == ("target_entropy" in logs) == fit_spread
        generator.manual_seed(2)
        probe = demo_rows()
        mean, log_std = agent.actor.net(probe.obs).chunk(2, -1)
        assert (mean - 0.5 * probe.obs[:, :2]).abs().mean() < 0.15
        stds[fit_spread], means[fit_spread] = log_std.exp().median().item(), mean
        fit_entropy = -agent.actor(probe.obs)[1].mean().item()
        assert agent.target_entropy == (pytest.approx(fit_entropy, abs=0.2) if fit_spread else -2.0)
    assert torch.equal(means[True], means[False])
    around_the_fit = (torch.atanh(probe.action) - means[True]).pow(2).mean().sqrt().item()
    assert 0.9 * spread < around_the_fit < spread + 0.05
    assert stds[True] == pytest.approx(around_the_fit, rel=0.25), stds
    assert not stds[False] == pytest.approx(around_the_fit, rel=0.25), stds


def test_the_critic_warmup_learns_the_fit_policys_value_and_holds_the_actor():
    """Terminal transitions (discount 0) whose reward is the demo row's own: after the warm-up the
    critics give each demo action about its reward; the actor is what the fit left."""
    batch = demo_batch()
    batch = batch._replace(discount=torch.zeros(len(batch.obs)), demo=torch.ones(len(batch.obs), dtype=torch.bool),
                           reward=batch.obs[:, 0].clone())
    torch.manual_seed(0)
    agent = SACAgent(4, 2, SACConfig(hidden=[32, 32], bc_pretrain_steps=50, critic_warmup_steps=600))
    logs = agent.pretrain(lambda: batch)
    fitted = [p.clone() for p in agent.actor.parameters()]
    q = agent.critic(batch.obs, batch.action).detach()  # (critics, B)
    assert ((q - batch.reward) ** 2).mean() < 0.05 * batch.reward.var(), logs
    assert logs["critic_warmup_loss"] < 0.05 * batch.reward.var() * 2
    agent.cfg.bc_pretrain_steps = 0
    agent.pretrain(lambda: batch)  # warm-up steps alone never move the actor
    assert all(torch.equal(a, b) for a, b in zip(fitted, agent.actor.parameters()))
    assert not any(torch.equal(a, b) for a, b in zip(agent.critic.parameters(), agent.target_critic.parameters()))


def test_sb3_subclass_keeps_separate_learning_rates():
    model = SB3SAC("MlpPolicy", "Pendulum-v1", learning_rate=3e-4, actor_learning_rate=1e-4, critic_learning_rate=1e-3,
                   learning_starts=20, batch_size=16, policy_kwargs=dict(net_arch=[16]), seed=0, device="cpu")
    model.learn(60)
    assert model.num_timesteps == 60 and model._n_updates > 0
    assert [g["lr"] for g in model.actor.optimizer.param_groups] == [1e-4]
    assert [g["lr"] for g in model.critic.optimizer.param_groups] == [1e-3]
    assert [g["lr"] for g in model.ent_coef_optimizer.param_groups] == [pytest.approx(3e-4)]


@pytest.mark.parametrize("cfg", [SMALL, SACConfig(hidden=[32, 32], bc_weight=10.0)], ids=["sac", "bc_q_filter"])
def test_overlapped_halves_give_the_same_numbers_as_one_after_the_other(cfg, one_torch_thread):  # noqa: F811
    runs = []
    for overlap in (True, False):
        torch.manual_seed(0)
        agent = SACAgent(4, 2, SACConfig(**vars(cfg) | dict(overlap=overlap)))
        assert (agent._helper is not None) == overlap
        logs = [agent.update(demo_batch(seed=seed)) for seed in range(5)]
        runs.append((logs, agent.state_dict()))
    (logs, state), (sequential_logs, sequential_state) = runs
    assert logs == sequential_logs
    for name in ("actor", "critic", "target_critic"):
        assert all(torch.equal(a, b) for a, b in zip(state[name].values(), sequential_state[name].values()))


def test_actor_follows_the_critic_before_the_step():
    """Both halves start from the same parameters: the actor's gradient is the one through the
    critics as they were before the critic's step."""
    torch.manual_seed(0)
    agent = SACAgent(4, 2, SMALL)
    batch = random_batch()
    critic_before, actor_before = copy.deepcopy(agent.critic), copy.deepcopy(agent.actor)
    torch.manual_seed(1)
    agent.update(batch)
    torch.manual_seed(1)
    _, noise = torch.randn((2, len(batch.obs), 2)).unbind(0)
    action, log_prob, _ = actor_before.sample(batch.obs, noise=noise)
    q = critic_before(batch.obs, action, detach_params=True).min(0).values
    (SMALL.init_alpha * log_prob - q).mean().backward()
    for expected, got in zip(actor_before.parameters(), agent.actor.parameters()):
        torch.testing.assert_close(got.grad, expected.grad)
    stepped_critic_q = agent.critic(batch.obs, action.detach()).min(0).values
    assert not torch.allclose(stepped_critic_q, q)  # the step did move the critics
