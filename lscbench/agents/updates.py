"""The updates of the learning core: DDPG over replayed sequences (paper eqs. 22–23) and on-policy AC2.

Tensors have batch axes first; a batch holds B sequences of L slots (replay.py). Losses are summed over slots
and averaged over sequences.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from lscbench.agents.networks import Actor, Critic, applied_action, soft_update


class TensorBatch(NamedTuple):
    """A ``SequenceBatch`` as tensors on the learner's device (same fields and shapes)."""

    states: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    last: torch.Tensor
    fixed: torch.Tensor
    fixed_heading: torch.Tensor


class DDPGNets(NamedTuple):
    actor: Actor
    critic: Critic
    target_actor: Actor
    target_critic: Critic
    actor_optimiser: torch.optim.Optimizer
    critic_optimiser: torch.optim.Optimizer


def td_targets(nets: DDPGNets, batch: TensorBatch, n_beam: int, gamma: float, episodic: bool) -> torch.Tensor:
    """z_ℓ = r_ℓ + γ Q′(S_{ℓ+1}, π′(S_{ℓ+1})) and z = r on an episode's last slot: (B, L).

    ``episodic``: the sequences are whole episodes, and the target networks run over the same episode so that
    their output at slot ℓ+1 has seen the episode from its start (the actor's hidden state at acting time
    does the same). Otherwise each S_{ℓ+1} is a length-1 sequence from a zero hidden state (CER).
    """
    with torch.no_grad():
        length = batch.actions.shape[1]
        span = slice(0, length) if episodic else slice(1, 2)
        states = batch.states[:, span]
        y = nets.target_actor(states)[0]
        actions = applied_action(y, batch.fixed[:, span], batch.fixed_heading[:, span], n_beam)
        q_next = nets.target_critic.value(states, actions)
        if episodic:
            q_next = torch.cat([q_next[:, 1:], torch.zeros_like(q_next[:, :1])], dim=1)
        return batch.rewards + gamma * (~batch.last) * q_next


def ddpg_update(nets: DDPGNets, batch: TensorBatch, n_beam: int, gamma: float, chi_actor: float,
                chi_critic: float, episodic: bool) -> dict[str, float]:
    """One update: critic on eq. 22, actor on eq. 23 through the updated critic, then soft target updates."""
    length = batch.actions.shape[1]
    states = batch.states[:, :length]
    z = td_targets(nets, batch, n_beam, gamma, episodic)
    q = nets.critic.value(states, batch.actions)
    critic_loss = (z - q).square().sum(dim=1).mean()
    nets.critic_optimiser.zero_grad(set_to_none=True)
    critic_loss.backward()
    nets.critic_optimiser.step()

    nets.critic.requires_grad_(False)  # the actor's gradient flows through the critic without updating it
    try:
        y = nets.actor(states)[0]
        actions = applied_action(y, batch.fixed[:, :length], batch.fixed_heading[:, :length], n_beam)
        actor_loss = -nets.critic.value(states, actions).sum(dim=1).mean()
        nets.actor_optimiser.zero_grad(set_to_none=True)
        actor_loss.backward()
        nets.actor_optimiser.step()
    finally:
        nets.critic.requires_grad_(True)

    soft_update(nets.target_actor, nets.actor, chi_actor)
    soft_update(nets.target_critic, nets.critic, chi_critic)
    return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}


class AC2Nets(NamedTuple):
    actor: Actor
    log_std: torch.nn.Parameter
    value: Critic
    actor_optimiser: torch.optim.Optimizer
    critic_optimiser: torch.optim.Optimizer


def returns_to_go(rewards: torch.Tensor) -> torch.Tensor:
    """G_ℓ = Σ_{τ ≥ ℓ} r_τ (undiscounted): (B, L) → (B, L)."""
    return rewards.flip(1).cumsum(1).flip(1)


def ac2_update(nets: AC2Nets, states: torch.Tensor, samples: torch.Tensor, rewards: torch.Tensor,
               fixed: torch.Tensor, n_beam: int) -> dict[str, float]:
    """One on-policy update on the episodes just played: advantage G_ℓ − V(S_ℓ).

    states (B, T, state_dim); samples: the Gaussian draws y (B, T, action_dim) before post-processing;
    rewards (B, T); fixed (B, T, M). Overridden headings did not act, so they add nothing to log π.
    """
    mean = nets.actor(states)[0]
    log_prob = torch.distributions.Normal(mean, nets.log_std.exp()).log_prob(samples)
    acted = torch.cat([torch.ones_like(fixed[..., :1]).expand(*fixed.shape[:-1], n_beam), ~fixed], dim=-1)
    log_prob = (log_prob * acted).sum(dim=-1)
    value = nets.value.value(states)
    target = returns_to_go(rewards)
    actor_loss = -(log_prob * (target - value).detach()).sum(dim=1).mean()
    critic_loss = (target - value).square().sum(dim=1).mean()
    for optimiser in (nets.actor_optimiser, nets.critic_optimiser):
        optimiser.zero_grad(set_to_none=True)
    (actor_loss + critic_loss).backward()
    nets.actor_optimiser.step()
    nets.critic_optimiser.step()
    return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}
