"""The U + 1 networks of Algorithm 1: a soft Q network per UAV and the shared policy pi0.

**One model per U.** A model holds exactly U soft Q networks Q_u(s, .) (34 outputs each), one per
task (UAV) of its scenario, and one shared pi0(. | s) (34 logits). The observation does not
depend on U (the other UAVs are padded to ``max_uavs - 1``), so every network has the same input
whatever U is, but the *number* of task networks is U: a task is "UAV u of this fleet", which has
no meaning in a fleet of another size, and one model with 8 heads trained at U = 4 would carry 4
heads that never saw a transition. So the U sweep of model.md section 9 uses one trained model
per U (``models/mural-default`` for U = 4, ``models/mural-u5`` ... ``mural-u8``), each trained
exactly as the paper trains its U + 1 networks for the scenario at hand; loading refuses a model
whose U differs from the scenario's. (A model runs at any M and AP count; the M and AP sweeps
have one trained at each point too, ``models.py``.)

The U task networks are one ``QEnsemble``: stacked weights (U, in, out) applied with one batched
matrix product per layer. It computes the same function as U separate MLPs (the parameters of
different u never mix, and Adam's update is element-wise, so one Adam over the stack is U
independent Adams), but costs one kernel per layer instead of U.
"""
from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from ..actions import NUM_ACTIONS


class EnsembleLinear(nn.Module):
    """``k`` independent linear layers applied at once: (k, B, in) -> (k, B, out)."""

    def __init__(self, k: int, n_in: int, n_out: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(k, n_in, n_out))
        self.bias = nn.Parameter(torch.empty(k, 1, n_out))
        bound = 1.0 / math.sqrt(n_in)  # nn.Linear's default initialisation, per member
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class QEnsemble(nn.Module):
    """Q_u(s, a) for u = 0..U-1: input (U, B, obs) -> (U, B, 34). With ``prior_at`` (the model
    prior, prior.py) the 34 observation entries from that column on are added to the output:
    Q_u = G_u + network (no parameters of its own, so the state_dict is the same)."""

    def __init__(self, num_uavs: int, obs_size: int, hidden: int, layers: int,
                 prior_at: int | None = None):
        super().__init__()
        self.prior_at = prior_at
        sizes = [obs_size] + [hidden] * layers
        blocks: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            blocks += [EnsembleLinear(num_uavs, a, b), nn.ReLU()]
        blocks.append(EnsembleLinear(num_uavs, sizes[-1], NUM_ACTIONS))
        self.net = nn.Sequential(*blocks)
        self.num_uavs = num_uavs

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        q = _forward(self.net, obs, torch.baddbmm)
        if self.prior_at is None:
            return q
        return q + obs[..., self.prior_at:self.prior_at + NUM_ACTIONS]


class SharedPolicy(nn.Module):
    """pi0(a | s), shared by all UAVs: input (..., obs) -> log-probabilities (..., 34)."""

    def __init__(self, obs_size: int, hidden: int, layers: int):
        super().__init__()
        sizes = [obs_size] + [hidden] * layers
        blocks: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            blocks += [nn.Linear(a, b), nn.ReLU()]
        blocks.append(nn.Linear(sizes[-1], NUM_ACTIONS))
        self.net = nn.Sequential(*blocks)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.log_softmax(_forward(self.net, obs, _linear), dim=-1)


def _linear(bias: torch.Tensor, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    return F.linear(x, weight, bias)


def _forward(net: nn.Sequential, x: torch.Tensor, affine) -> torch.Tensor:
    """``net(x)`` for an alternation of affine layers and ReLUs, with the same kernels in the
    same order (so the same floats, and the same autograd graph) but without a module call per
    layer: at the policy's batch of one slot the calls, not the arithmetic, were most of the time
    (about 260 -> 180 us per forward of U = 4 Q networks and pi0, issue 17)."""
    layers = list(net)
    for i in range(0, len(layers), 2):
        layer = layers[i]
        x = affine(layer.bias, x, layer.weight)
        if i + 1 < len(layers):
            x = torch.relu(x)
    return x
