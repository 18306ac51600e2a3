"""The networks of the learning core (methods.md §4): GRU(hidden) → FC(hidden, ReLU) → head.

Inputs are (B, L, features) sequences over an episode's slots; the GRU's hidden state is carried within an
episode and starts at zero. Parameters are initialised from an explicit ``torch.Generator``.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SequenceNet(nn.Module):
    """GRU(hidden) → Linear(hidden) + ReLU → Linear(n_out): (B, L, n_in) → (B, L, n_out)."""

    def __init__(self, n_in: int, n_out: int, hidden: int) -> None:
        super().__init__()
        self.gru = nn.GRU(n_in, hidden)  # time-major: its input projection is then one plain matmul
        self.fc = nn.Linear(hidden, hidden)
        self.head = nn.Linear(hidden, n_out)

    def forward(self, x: torch.Tensor, h: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, L, n_in), h (1, B, hidden) or None for zero → outputs (B, L, n_out), final h (1, B, hidden)."""
        features, h = self.gru(x.transpose(0, 1).contiguous(), h)
        return self.head(torch.relu(self.fc(features))).transpose(0, 1), h


class Actor(SequenceNet):
    """The deterministic actor (or the Gaussian actor's mean): tanh outputs y ∈ (−1, 1)^action_dim."""

    def forward(self, x: torch.Tensor, h: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        out, h = super().forward(x, h)
        return torch.tanh(out), h


class Critic(SequenceNet):
    """Q(S, A) over (B, L, state_dim) and (B, L, action_dim) → (B, L)."""

    def __init__(self, state_dim: int, action_dim: int, hidden: int) -> None:
        super().__init__(state_dim + action_dim, 1, hidden)

    def value(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q at every slot, the GRU having seen (S, A) of the slots before in the same sequence."""
        return self.forward(torch.cat([states, actions], dim=-1))[0].squeeze(-1)

    def value_each_slot(self, states: torch.Tensor, actions: torch.Tensor,
                        history: torch.Tensor | None = None) -> torch.Tensor:
        """Q(S_ℓ, actions_ℓ) at every slot ℓ, the GRU having seen (S, ``history``) of the slots before ℓ, or
        nothing (a zero hidden state) when ``history`` is None: (B, L, ·) → (B, L)."""
        b, length = states.shape[:2]
        x = torch.cat([states, actions], dim=-1).transpose(0, 1).reshape(length * b, 1, -1)  # (L·B, 1, F)
        h = None
        if history is not None:
            seen, _ = self.gru(torch.cat([states, history], dim=-1).transpose(0, 1).contiguous())  # (L, B, H)
            h = torch.cat([torch.zeros_like(seen[:1]), seen[:-1]]).reshape(1, length * b, -1)
        return self.forward(x, h)[0].reshape(length, b).transpose(0, 1)


class ValueNet(SequenceNet):
    """The state value V(S) of AC2 over (B, L, state_dim) → (B, L)."""

    def __init__(self, state_dim: int, hidden: int) -> None:
        super().__init__(state_dim, 1, hidden)

    def value(self, states: torch.Tensor) -> torch.Tensor:
        return self.forward(states)[0].squeeze(-1)


def initialise(module: nn.Module, generator: torch.Generator) -> None:
    """Draw every parameter as PyTorch's defaults do, U(−1/√fan, 1/√fan), but from ``generator``.

    fan is the hidden size for GRU weights and the input width for Linear layers.
    """
    for layer in module.modules():
        if isinstance(layer, nn.GRU):
            bound, params = 1.0 / math.sqrt(layer.hidden_size), list(layer.parameters())
        elif isinstance(layer, nn.Linear):
            bound, params = 1.0 / math.sqrt(layer.in_features), [layer.weight, layer.bias]
        else:
            continue
        with torch.no_grad():
            for p in params:
                p.uniform_(-bound, bound, generator=generator)


def soft_update(target: nn.Module, source: nn.Module, chi: float) -> None:
    """θ′ ← χ θ + (1 − χ) θ′ for every parameter."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.lerp_(s, chi)


def applied_action(y: torch.Tensor, straight: torch.Tensor, straight_heading: torch.Tensor,
                   n_beam: int) -> torch.Tensor:
    """The post-processed actor output, in the stored-action layout (methods.md §4).

    y (..., action_dim): the beam part is scaled to unit Frobenius norm (W/√P_max for direct actions,
    differentiable); headings of UAVs the straight-flight rule overrode (``straight`` (..., M) bool) become the
    applied ones ``straight_heading`` (..., M, wrap(a)/π), carrying no gradient. Free headings y_u ∈ (−1, 1)
    already equal wrap(π y_u)/π.
    """
    beams = y[..., :n_beam]
    beams = beams / torch.linalg.vector_norm(beams, dim=-1, keepdim=True).clamp_min(1e-12)
    headings = torch.where(straight, straight_heading, y[..., n_beam:])
    return torch.cat([beams, headings], dim=-1)
