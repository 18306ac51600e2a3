"""The updates of the learning core: DDPG over replayed sequences (paper eqs. 22–23) and on-policy AC2.

Tensors have batch axes first; a batch holds B sequences of L slots (replay.py). Losses are summed over slots
and averaged over sequences.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from lscbench.agents.networks import Actor, Critic, ValueNet, applied_action, soft_update


class TensorBatch(NamedTuple):
    """A ``SequenceBatch`` as tensors on the learner's device (same fields and shapes)."""

    states: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    last: torch.Tensor
    straight: torch.Tensor
    straight_heading: torch.Tensor


class DDPGSettings(NamedTuple):
    """The ``AgentConfig`` fields a DDPG update reads."""

    gamma: float
    chi_actor: float
    chi_critic: float
    critic_history: str
    """``policy``, ``stored`` or ``none`` (``AgentConfig.critic_history``)."""
    reward_scale: float


class DDPGNets(NamedTuple):
    actor: Actor
    critic: Critic
    target_actor: Actor
    target_critic: Critic
    actor_optimiser: torch.optim.Optimizer
    critic_optimiser: torch.optim.Optimizer


def policy_q(critic: Critic, states: torch.Tensor, actions: torch.Tensor, stored: torch.Tensor,
             history: str) -> torch.Tensor:
    """Q(S_ℓ, actions_ℓ) at every slot ℓ of (B, L) sequences, the critic's memory of the slots before ℓ being
    ``history``'s: the same ``actions`` (``policy``), the ``stored`` ones (``stored``), or none (``none``)."""
    if history == "policy":
        return critic.value(states, actions)
    return critic.value_each_slot(states, actions, stored if history == "stored" else None)


def td_targets(nets: DDPGNets, batch: TensorBatch, n_beam: int, settings: DDPGSettings,
               episodic: bool) -> torch.Tensor:
    """z_ℓ = c·r_ℓ + γ Q′(S_{ℓ+1}, π′(S_{ℓ+1})), and z = c·r on an episode's last slot (c the reward scale):
    (B, L).

    ``episodic``: the sequences are whole episodes, and the target networks run over the same episode so that
    their output at slot ℓ+1 has seen the episode from its start (the actor's hidden state at acting time
    does the same). Otherwise each S_{ℓ+1} is a length-1 sequence from a zero hidden state (CER).
    """
    with torch.no_grad():
        length = batch.actions.shape[1]
        span = slice(0, length) if episodic else slice(1, 2)
        states = batch.states[:, span]
        y = nets.target_actor(states)[0]
        actions = applied_action(y, batch.straight[:, span], batch.straight_heading[:, span], n_beam)
        # CER's sequences are one slot long, so their (empty) history before S_{t+1} reads none of batch.actions.
        q_next = policy_q(nets.target_critic, states, actions, batch.actions, settings.critic_history)
        if episodic:
            q_next = torch.cat([q_next[:, 1:], torch.zeros_like(q_next[:, :1])], dim=1)
        return settings.reward_scale * batch.rewards + settings.gamma * (~batch.last) * q_next


def actor_update(actor: Actor, critic: Critic, optimiser: torch.optim.Optimizer, batch: TensorBatch, n_beam: int,
                 history: str) -> torch.Tensor:
    """One Adam step of the actor on eq. 23, −mean Σ_ℓ Q(S_ℓ, π(S_ℓ)), through ``critic`` (left unchanged)."""
    length = batch.actions.shape[1]
    states = batch.states[:, :length]
    critic.requires_grad_(False)  # the actor's gradient flows through the critic without updating it
    try:
        y = actor(states)[0]
        actions = applied_action(y, batch.straight[:, :length], batch.straight_heading[:, :length], n_beam)
        loss = -policy_q(critic, states, actions, batch.actions, history).sum(dim=1).mean()
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
    finally:
        critic.requires_grad_(True)
    return loss


def critic_update(nets: DDPGNets, batch: TensorBatch, n_beam: int, settings: DDPGSettings,
                  episodic: bool) -> torch.Tensor:
    """One Adam step of the critic on eq. 22, towards the targets of the target networks; returns its loss."""
    length = batch.actions.shape[1]
    states = batch.states[:, :length]
    z = td_targets(nets, batch, n_beam, settings, episodic)
    if settings.critic_history == "none":
        q = nets.critic.value_each_slot(states, batch.actions)
    else:  # the stored history and the stored action: one pass over the played sequence
        q = nets.critic.value(states, batch.actions)
    critic_loss = (z - q).square().sum(dim=1).mean()
    nets.critic_optimiser.zero_grad(set_to_none=True)
    critic_loss.backward()
    nets.critic_optimiser.step()
    return critic_loss


def ddpg_update(nets: DDPGNets, batch: TensorBatch, n_beam: int, settings: DDPGSettings,
                episodic: bool) -> dict[str, float]:
    """One update: critic on eq. 22, actor on eq. 23 through the updated critic, then soft target updates."""
    critic_loss = critic_update(nets, batch, n_beam, settings, episodic)
    actor_loss = actor_update(nets.actor, nets.critic, nets.actor_optimiser, batch, n_beam, settings.critic_history)
    soft_update(nets.target_actor, nets.actor, settings.chi_actor)
    soft_update(nets.target_critic, nets.critic, settings.chi_critic)
    return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}


class AC2Nets(NamedTuple):
    actor: Actor
    log_std: torch.nn.Parameter
    value: ValueNet
    actor_optimiser: torch.optim.Optimizer
    critic_optimiser: torch.optim.Optimizer


def returns_to_go(rewards: torch.Tensor) -> torch.Tensor:
    """G_ℓ = Σ_{τ ≥ ℓ} r_τ (undiscounted): (B, L) → (B, L)."""
    return rewards.flip(1).cumsum(1).flip(1)


def ac2_update(nets: AC2Nets, states: torch.Tensor, samples: torch.Tensor, rewards: torch.Tensor,
               straight: torch.Tensor, n_beam: int, reward_scale: float = 1.0) -> dict[str, float]:
    """One on-policy update on the episodes just played: advantage G_ℓ − V(S_ℓ), G of the scaled rewards.

    states (B, T, state_dim); samples: the Gaussian draws y (B, T, action_dim) before post-processing;
    rewards (B, T); straight (B, T, M). Overridden headings did not act, so they add nothing to log π.
    """
    mean = nets.actor(states)[0]
    log_prob = torch.distributions.Normal(mean, nets.log_std.exp()).log_prob(samples)
    beams = torch.ones_like(straight[..., :1]).expand(*straight.shape[:-1], n_beam)
    log_prob = (log_prob * torch.cat([beams, ~straight], dim=-1)).sum(dim=-1)
    value = nets.value.value(states)
    target = returns_to_go(reward_scale * rewards)
    actor_loss = -(log_prob * (target - value).detach()).sum(dim=1).mean()
    critic_loss = (target - value).square().sum(dim=1).mean()
    for optimiser in (nets.actor_optimiser, nets.critic_optimiser):
        optimiser.zero_grad(set_to_none=True)
    (actor_loss + critic_loss).backward()
    nets.actor_optimiser.step()
    nets.critic_optimiser.step()
    return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}
