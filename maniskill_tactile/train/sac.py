"""SAC (Haarnoja et al. 2018, auto entropy temperature), lean: one readable file.

Why our own: stable-baselines3's SAC update costs ~35 ms at the paper's sizes on this 2-core
CPU while one such MLP's forward + backward + Adam step takes ~4 ms (issue 15). Here the twin
critics run as one batched pass (`CriticEnsemble`), the actor's loss reads the critics through
detached weights (no gradient for them is computed), the target networks are updated with one
fused lerp, and the logged scalars leave the device in one transfer.
`sb3_sac.SB3SAC` is the stable-baselines3 reference with the same separate learning rates.
"""

import copy
import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from maniskill_tactile.train.agent import Batch
from maniskill_tactile.train.networks import CriticEnsemble, adam, mlp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3's bounds


@dataclass
class SACConfig:
    hidden: list[int] = field(default_factory=lambda: [256, 256, 512])
    """hidden layer sizes of the actor and of each critic"""
    layer_norm: bool = False
    """LayerNorm before each hidden ReLU, in actor and critics"""
    num_critics: int = 2
    """critics in the ensemble; the target is their minimum"""
    actor_lr: float = 1e-4
    """actor learning rate (Adam)"""
    critic_lr: float = 1e-3
    """critic learning rate (Adam)"""
    alpha_lr: float = 1e-3
    """entropy temperature learning rate (Adam)"""
    init_alpha: float = 1.0
    """initial entropy temperature"""
    target_entropy: float | None = None
    """entropy the temperature aims at; None: -action_dim"""
    tau: float = 0.005
    """polyak rate of the target critics"""
    n_step: int = 1
    """n of the n-step returns (the replay buffer assembles them)"""
    gamma: float = 0.99
    """discount (the replay buffer applies it)"""


class SquashedGaussianActor(nn.Module):
    """tanh(Gaussian) over normalized actions; mean and log std from one MLP."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig):
        super().__init__()
        self.net = mlp(obs_dim, cfg.hidden, 2 * action_dim, cfg.layer_norm)

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (action in (-1, 1), its log density)."""
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        noise = torch.zeros_like(mean) if deterministic else torch.randn_like(mean)
        pre_tanh = mean + log_std.exp() * noise
        log_prob = (-0.5 * noise ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log |d tanh(u) / du| = 2 (log 2 - u - softplus(-2u)), numerically stable
        log_prob = log_prob - (2 * (math.log(2) - pre_tanh - F.softplus(-2 * pre_tanh))).sum(-1)
        return torch.tanh(pre_tanh), log_prob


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
        self.num_updates = 0

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        return self.actor(obs.to(self.device), deterministic)[0]

    def update(self, batch: Batch) -> dict[str, float]:
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            next_action, next_log_prob = self.actor(batch.next_obs)
            next_q = self.target_critic(batch.next_obs, next_action).min(0).values
            critic_target = batch.reward + batch.discount * (next_q - alpha * next_log_prob)
        q = self.critic(batch.obs, batch.action)  # (E, B)
        critic_loss = 0.5 * ((q - critic_target) ** 2).mean(1).sum()  # SB3's scale: sum over critics of MSE / 2
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()

        action, log_prob = self.actor(batch.obs)
        q_pi = self.critic(batch.obs, action, detach_params=True).min(0).values
        actor_loss = (alpha * log_prob - q_pi).mean()
        self.actor_optimizer.zero_grad()
        actor_loss.backward()
        self.actor_optimizer.step()

        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.alpha_optimizer.zero_grad()
        alpha_loss.backward()
        self.alpha_optimizer.step()

        with torch.no_grad():
            target, online = list(self.target_critic.parameters()), list(self.critic.parameters())
            torch._foreach_lerp_(target, online, self.cfg.tau)
        self.num_updates += 1
        logs = torch.stack([critic_loss, actor_loss, alpha, q.mean(), -log_prob.mean()]).detach().tolist()
        return dict(zip(("critic_loss", "actor_loss", "alpha", "q", "entropy"), logs))

    def state_dict(self) -> dict:
        modules = ("actor", "critic", "target_critic", "actor_optimizer", "critic_optimizer", "alpha_optimizer")
        return {name: getattr(self, name).state_dict() for name in modules} | dict(
            log_alpha=self.log_alpha.detach().clone(), num_updates=self.num_updates)

    def load_state_dict(self, state: dict) -> None:
        for name, value in state.items():
            if name == "num_updates":
                self.num_updates = value
            elif name == "log_alpha":
                with torch.no_grad():
                    self.log_alpha.copy_(value)
            else:
                getattr(self, name).load_state_dict(value)

