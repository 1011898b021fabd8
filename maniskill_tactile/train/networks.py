"""Networks shared by SAC and MPO: an MLP, and an ensemble of Q-functions run as one batched pass."""

import math

import torch
import torch.nn.functional as F
from torch import nn


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam as one fused kernel per step (CPU and CUDA): the for-loop default costs per-tensor overhead."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def mlp(in_dim: int, hidden: list[int], out_dim: int, layer_norm: bool = False) -> nn.Sequential:
    """Linear layers with ReLU between them, linear output; with `layer_norm` a LayerNorm (no affine
    parameters, as in `CriticEnsemble`: the next layer can scale) before each ReLU."""
    layers, width = [], in_dim
    for size in hidden:
        layers.append(nn.Linear(width, size))
        if layer_norm:
            layers.append(nn.LayerNorm(size, elementwise_affine=False))
        layers.append(nn.ReLU())
        width = size
    layers.append(nn.Linear(width, out_dim))
    return nn.Sequential(*layers)


class CriticEnsemble(nn.Module):
    """`num_critics` independent MLPs Q(obs, action), evaluated together with one batched matmul per layer.

    SAC's twin critics then cost one pass instead of two. The first layer is split into an obs
    part and an action part (the same function as a Linear on their concatenation), so that MPO's
    many action samples per state reuse one obs product per state.
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int], num_critics: int,
                 layer_norm: bool = False):
        super().__init__()
        self.layer_norm = layer_norm
        sizes = [obs_dim + action_dim, *hidden, 1]

        def uniform(fan_in: int, *shape: int) -> nn.Parameter:  # nn.Linear's default init
            bound = 1 / math.sqrt(fan_in)
            return nn.Parameter(torch.empty(num_critics, *shape).uniform_(-bound, bound))

        self.obs_weight = uniform(sizes[0], obs_dim, sizes[1])
        self.action_weight = uniform(sizes[0], action_dim, sizes[1])
        self.weights = nn.ParameterList(uniform(a, a, b) for a, b in zip(sizes[1:-1], sizes[2:]))
        self.biases = nn.ParameterList(uniform(a, 1, b) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, obs: torch.Tensor, action: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        """obs (B, O), action (B, A) or (N, B, A) (N samples per state) -> Q (E, B) or (E, N, B).

        With `detach_params` no gradient reaches the critic's weights (the actor's loss only needs
        the gradient with respect to the action, so the weights' gradients would be wasted work).
        """
        def p(t: torch.Tensor) -> torch.Tensor:
            return t.detach() if detach_params else t

        sample_shape = action.shape[:-2]  # () or (N,)
        num_critics = self.obs_weight.shape[0]
        weights, biases = list(self.weights), list(self.biases)  # slicing a ParameterList builds a new module
        obs_part = torch.matmul(obs, p(self.obs_weight)) + p(biases[0])  # (E, B, H)
        action_part = torch.matmul(action.reshape(-1, action.shape[-1]), p(self.action_weight))
        hidden = obs_part.view(num_critics, *(1,) * len(sample_shape), *obs_part.shape[1:]) \
            + action_part.view(num_critics, *action.shape[:-1], -1)  # (E, [N,] B, H)
        hidden = self._activate(hidden.flatten(1, -2))  # (E, [N *] B, H)
        for weight, bias in zip(weights[:-1], biases[1:-1]):
            hidden = self._activate(torch.baddbmm(p(bias), hidden, p(weight)))
        q = torch.baddbmm(p(biases[-1]), hidden, p(weights[-1]))  # (E, [N *] B, 1)
        return q.view(num_critics, *action.shape[:-1])

    def _activate(self, hidden: torch.Tensor) -> torch.Tensor:
        """In place where it can be: every caller passes a fresh tensor that no backward needs."""
        if self.layer_norm:
            hidden = F.layer_norm(hidden, hidden.shape[-1:])
        return hidden.relu_()
