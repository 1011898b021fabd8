"""SAC (Haarnoja et al. 2018, auto entropy temperature), lean: one readable file.

Why our own: stable-baselines3's SAC update costs several times one such MLP's forward +
backward + Adam step at the paper's sizes on a small CPU (issue 15). Here the twin
critics run as one batched pass (`CriticEnsemble`), the actor's loss reads the critics through
detached weights (no gradient for them is computed), the target networks are updated with one
fused lerp, and the logged scalars leave the device in one transfer. The critic's and the actor's
gradients are both taken from the parameters before the step (as in the original SAC, whose
updates are simultaneous; SB3 and CleanRL step the critic first), so on a CPU the two halves run
on two threads at once (`overlap`), which pays on a 2-core machine (bench/train.py).
`sb3_sac.SB3SAC` is the stable-baselines3 reference with the same separate learning rates.

Optionally (`bc_weight` > 0) the actor also imitates the demonstrations, by default only where
the critic rates the demo's action above its own (behaviour cloning with a Q-filter, Nair et al.
2018, "Overcoming Exploration in Reinforcement Learning with Demonstrations"), and SAC's actor
term is divided by the batch's mean |Q| (TD3+BC). Why: the grasp reward comes only at an
episode's last step, so plain SAC's actor has no gradient toward the object until its critic has
learned the value of a grasp from the demos alone (bench/results/2026-12-16-learning.md).
"""

import copy
import math
import os
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from maniskill_tactile.train.agent import Batch
from maniskill_tactile.train.config import SACConfig
from maniskill_tactile.train.networks import CriticEnsemble, adam, mlp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3's bounds
# A demo action at the bound (a fully open gripper) has an infinite pre-tanh value; the spread fit
# reads it as this one instead (atanh 0.999 = 3.8).
SATURATED_ACTION = 0.999


def overlaps_halves(cfg: "SACConfig", device: str | torch.device) -> bool:
    """Whether the critic's and the actor's halves of an update run at once: on a CPU only (a GPU
    runs one kernel stream; it gains nothing from a second host thread)."""
    return cfg.overlap and torch.device(device).type == "cpu"


def half_the_cores() -> int:
    """Torch threads for each of two overlapped halves: together they fill the cores."""
    return max(1, len(os.sched_getaffinity(0)) // 2)


def squared_error(mean_action: torch.Tensor, demo_action: torch.Tensor) -> torch.Tensor:
    """(B, A), (B, A) -> (B,): the behaviour-cloning error of each row, summed over action dims."""
    return ((mean_action - demo_action) ** 2).sum(-1)


def spread_loss(mean: torch.Tensor, log_std: torch.Tensor, demo_action: torch.Tensor) -> torch.Tensor:
    """(B, A) pre-tanh mean and log std, (B, A) demo actions in (-1, 1) -> (B,): the negative log
    likelihood, up to a constant, of the demo actions' pre-tanh values under N(mean, std), summed
    over action dims. Only the std learns from it: the mean is held (the squared error fits it)."""
    log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    pre_tanh = torch.atanh(demo_action.clamp(-SATURATED_ACTION, SATURATED_ACTION))
    return (0.5 * ((pre_tanh - mean.detach()) / log_std.exp()) ** 2 + log_std).sum(-1)


class SquashedGaussianActor(nn.Module):
    """tanh(Gaussian) over normalized actions; mean and log std from one MLP."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig):
        super().__init__()
        self.net = mlp(obs_dim, cfg.hidden, 2 * action_dim, cfg.layer_norm)

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (action in (-1, 1), its log density)."""
        action, log_prob, _ = self.sample(obs, deterministic)
        return action, log_prob

    def spread_head(self, features: torch.Tensor) -> torch.Tensor:
        """The log std from the last hidden layer's features: the output layer's log-std rows alone,
        so a loss on it moves neither the mean nor the layers below."""
        output = self.net[-1]
        action_dim = output.out_features // 2
        return F.linear(features, output.weight[action_dim:], output.bias[action_dim:])

    def mean_action(self, obs: torch.Tensor) -> torch.Tensor:
        """-> the deterministic action tanh(mean), without the log density `sample` also computes."""
        return torch.tanh(self.net(obs).chunk(2, dim=-1)[0])

    def sample(self, obs: torch.Tensor, deterministic: bool = False,
               noise: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """-> (action in (-1, 1), its log density, the deterministic action tanh(mean)); `noise`:
        the standard normal draw (default: a fresh one)."""
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        if noise is None:
            noise = torch.zeros_like(mean) if deterministic else torch.randn_like(mean)
        pre_tanh = mean + log_std.exp() * noise
        log_prob = (-0.5 * noise ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log |d tanh(u) / du| = 2 (log 2 - u - softplus(-2u)), numerically stable
        log_prob = log_prob - (2 * (math.log(2) - pre_tanh - F.softplus(-2 * pre_tanh))).sum(-1)
        return torch.tanh(pre_tanh), log_prob, torch.tanh(mean)


class SACAgent:
    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig | None = None, device: str | torch.device = "cpu"):
        self.cfg, self.device = cfg or SACConfig(), torch.device(device)
        cfg = self.cfg
        self.actor = SquashedGaussianActor(obs_dim, action_dim, cfg).to(self.device)
        self.critic = CriticEnsemble(obs_dim, action_dim, cfg.hidden, cfg.num_critics, cfg.layer_norm).to(self.device)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(cfg.init_alpha), device=self.device))
        self.target_entropy = -float(action_dim) if cfg.target_entropy is None else cfg.target_entropy
        self.actor_optimizer = adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_optimizer = adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.alpha_optimizer = adam([self.log_alpha], lr=cfg.alpha_lr)
        self.action_dim, self.num_updates = action_dim, 0
        self._helper = ThreadPoolExecutor(1, "sac-critic") if overlaps_halves(cfg, self.device) else None

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        return self.actor(obs.to(self.device), deterministic)[0]

    def update(self, batch: Batch) -> dict[str, float]:
        alpha = self.log_alpha.exp().detach()
        # Both halves' noise is drawn here, in a fixed order: threads must not race for the generator.
        next_noise, noise = torch.randn((2, len(batch.obs), self.action_dim), device=self.device).unbind(0)
        if self._helper is not None:
            critic_half = self._helper.submit(self._critic_gradients, batch, alpha, next_noise)
        else:
            critic_half = Future()
            critic_half.set_result(self._critic_gradients(batch, alpha, next_noise))
        actor_loss, log_prob, bc_loss, bc_share = self._actor_gradients(batch, alpha, noise, critic_half)
        critic_loss, q = critic_half.result()
        self.critic_optimizer.step()
        self.actor_optimizer.step()

        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.alpha_optimizer.zero_grad()
        alpha_loss.backward()
        self.alpha_optimizer.step()

        self._update_targets()
        self.num_updates += 1
        logs = torch.stack([critic_loss, actor_loss, alpha, q.mean(), -log_prob.mean(), bc_loss, bc_share]).detach().tolist()
        return dict(zip(("critic_loss", "actor_loss", "alpha", "q", "entropy", "bc_loss", "bc_share"), logs))

    def pretrain(self, demo_batches: Callable[[], Batch]) -> dict[str, float]:
        """`cfg.bc_pretrain_steps` actor steps on the BC loss of `demo_batches()` (every row a demo's),
        the Q-filter off: no critic has learned yet (with `cfg.bc_fit_spread`, the spread's loss
        too); then `cfg.critic_warmup_steps` critic updates on
        them with the actor held. -> the last steps' losses (nothing when no steps)."""
        optimizer = adam(self.actor.parameters(), lr=self.cfg.bc_pretrain_lr)
        final_lr = self.cfg.bc_pretrain_final_lr
        schedule = (torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, self.cfg.bc_pretrain_steps, final_lr)
                    if final_lr is not None and self.cfg.bc_pretrain_steps else None)
        logs = {}
        for _ in range(self.cfg.bc_pretrain_steps):
            batch = demo_batches()
            features = self.actor.net[:-1](batch.obs)
            mean = self.actor.net[-1](features).chunk(2, dim=-1)[0]
            loss = bc_loss = squared_error(torch.tanh(mean), batch.action).mean()
            if self.cfg.bc_fit_spread:
                fit_spread = spread_loss(mean, self.actor.spread_head(features.detach()), batch.action).mean()
                loss = loss + fit_spread
                logs["bc_spread_loss"] = fit_spread.detach()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            if schedule is not None:
                schedule.step()
            logs["bc_pretrain_loss"] = bc_loss.detach()
        if self.cfg.bc_fit_spread and self.cfg.bc_pretrain_steps and self.cfg.target_entropy is None:
            # -action_dim would have the temperature widen a fit far beyond the demos' spread
            with torch.no_grad():
                self.target_entropy = -self.actor(demo_batches().obs)[1].mean().item()
            logs["target_entropy"] = torch.tensor(self.target_entropy)
        alpha = self.log_alpha.exp().detach()
        for _ in range(self.cfg.critic_warmup_steps):
            batch = demo_batches()
            logs["critic_warmup_loss"], _ = self._critic_gradients(
                batch, alpha, torch.randn((len(batch.obs), self.action_dim), device=self.device))
            self.critic_optimizer.step()
            self._update_targets()
        return {name: value.item() for name, value in logs.items()}

    @torch.no_grad()
    def _update_targets(self) -> None:
        target, online = list(self.target_critic.parameters()), list(self.critic.parameters())
        torch._foreach_lerp_(target, online, self.cfg.tau)

    def _critic_gradients(self, batch: Batch, alpha: torch.Tensor,
                          next_noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The critics' TD loss and its gradients (into the critics' .grad); -> (loss, Q (E, B))."""
        with torch.no_grad():
            next_action, next_log_prob, _ = self.actor.sample(batch.next_obs, noise=next_noise)
            next_q = self.target_critic(batch.next_obs, next_action).min(0).values
            critic_target = batch.reward + batch.discount * (next_q - alpha * next_log_prob)
        q = self.critic(batch.obs, batch.action)  # (E, B)
        critic_loss = 0.5 * ((q - critic_target) ** 2).mean(1).sum()  # SB3's scale: sum over critics of MSE / 2
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        return critic_loss.detach(), q.detach()

    def _actor_gradients(self, batch: Batch, alpha: torch.Tensor, noise: torch.Tensor,
                         critic_half: Future) -> tuple[torch.Tensor, ...]:
        """The actor's loss and its gradients (into the actor's .grad), through the critics' weights
        before this update's step; -> (SAC's actor loss, log densities, BC loss, BC share)."""
        action, log_prob, mean_action = self.actor.sample(batch.obs, noise=noise)
        q_pi = self.critic(batch.obs, action, detach_params=True).min(0).values
        actor_loss = (alpha * log_prob - q_pi).mean()
        bc_loss, bc_share = self._bc_loss(batch, lambda: critic_half.result()[1].min(0).values, q_pi.detach(),
                                          mean_action)
        # With cloning, SAC's term is divided by the batch's mean |Q| (TD3+BC's normalization,
        # Fujimoto & Gu 2021), so bc_weight weighs the two whatever the reward scale.
        q_scale = q_pi.detach().abs().mean().clamp(min=1e-6) if self.cfg.bc_weight > 0 else 1.0
        self.actor_optimizer.zero_grad()
        (actor_loss / q_scale + self.cfg.bc_weight * bc_loss).backward()
        return actor_loss.detach(), log_prob, bc_loss, bc_share

    def _bc_loss(self, batch: Batch, q_demo: Callable[[], torch.Tensor], q_pi: torch.Tensor,
                 mean_action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (squared error of the actor's deterministic action to the demo's, summed over action
        dims and averaged over the demo rows, with the Q-filter counting only rows whose demo action
        the critic values above the actor's (its values before this update's step; `q_demo()` waits
        for them); the share of demo rows counted)."""
        if self.cfg.bc_weight == 0 or batch.demo is None or not batch.demo.any():
            zero = torch.zeros((), device=self.device)
            return zero, zero
        counted = batch.demo & (q_demo() > q_pi) if self.cfg.bc_q_filter else batch.demo
        error = squared_error(mean_action, batch.action)
        rows = batch.demo.sum()
        return (error * counted).sum() / rows, counted.sum() / rows

    def state_dict(self) -> dict:
        modules = ("actor", "critic", "target_critic", "actor_optimizer", "critic_optimizer", "alpha_optimizer")
        return {name: getattr(self, name).state_dict() for name in modules} | dict(
            log_alpha=self.log_alpha.detach().clone(), num_updates=self.num_updates,
            target_entropy=self.target_entropy)

    def load_state_dict(self, state: dict) -> None:
        for name, value in state.items():
            if name in ("num_updates", "target_entropy"):
                setattr(self, name, value)
            elif name == "log_alpha":
                with torch.no_grad():
                    self.log_alpha.copy_(value)
            else:
                getattr(self, name).load_state_dict(value)

