"""A differentiable rollout (methods.md §9): a batch of whole episodes played by a policy network in torch,
through the model's own functions, the straight-flight rule and the state encoding that ``BatchEnv`` uses.

Gradients flow from every slot's rate and SNR back through the beams, the headings and the positions (and so
through the channels and the states the policy saw); a heading the straight-flight rule overrides carries none.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from lscbench.encoding import Formulation, state_scale
from lscbench.episodes import Episodes
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import collision_surrogate
from lscbench.model.mobility import must_fly_straight, next_positions
from lscbench.model.safety import safe_headings
from lscbench.model.scenario import Scenario
from lscbench.model.signal import sensing_snr, sum_rate

# Beams chosen outside the policy: H_c (B, T, N, M) and h_s (B, T, N), detached, → W (B, T, N, M+N).
Beamformer = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class Rollout:
    """A played batch of B episodes, float64 torch tensors unless stated.

    positions u(0 … T) (B, T+1, M, 2) m; W (B, T, N, M+N) complex; rate (B, T) bps/Hz; snr (B, T) linear;
    states S(0 … T−1) float32 (B, T, state_dim); straight (B, T, M) bool, where the rule overrode the policy;
    collision_surrogate (B, T), the smooth stand-in for the collisions of each slot's move.
    """

    positions: torch.Tensor
    W: torch.Tensor
    rate: torch.Tensor
    snr: torch.Tensor
    states: torch.Tensor
    straight: torch.Tensor
    collision_surrogate: torch.Tensor


def episode_tensors(episodes: Episodes, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """uav_start (B, M, 2), uav_end (B, M, 2) and target (B, T+1, 3) of ``episodes`` as float64 tensors."""
    return tuple(torch.as_tensor(a, dtype=torch.float64, device=device)
                 for a in (episodes.uav_start, episodes.uav_end, episodes.target))


def rollout(
    actor: torch.nn.Module,
    scenario: Scenario,
    episodes: Episodes,
    straight_rule: bool = True,
    formulation: Formulation = Formulation(),
    beamformer: Beamformer | None = None,
    sharpness: float = 10.0,
    safety: bool = False,
) -> Rollout:
    """Play ``episodes`` with ``actor`` (float32 sequence net: (B, 1, state_dim), h → (B, 1, action_dim), h).

    With a ``beamformer`` the actor's beam outputs are unused: once the positions are known, it chooses every
    slot's W from the detached channels, and the rates differentiate through the channels alone. With
    ``safety`` the safety layer moves the UAVs as ``BatchEnv(safety=True)`` does; a heading it replaces is a
    constant, as one the rule overrides is.
    """
    s = scenario
    device = next(actor.parameters()).device
    u0, u_end, target = episode_tensors(episodes, device)
    scale = state_scale(s)
    hs = channel_vector(target, s)
    u, hidden, plan = u0, None, None
    positions, Hcs, Ws, states, straights = [u0], [], [], [], []
    for t in range(s.n_slots):
        Hc = uav_channels(u, s)
        x = formulation.observe(Hc, hs[:, t], u, t, u_end, s, scale)
        y, hidden = actor(x[:, None], hidden)
        W, headings = formulation.decode(y[:, 0].double(), Hc, hs[:, t], s)
        if straight_rule:
            straight = must_fly_straight(u.detach(), u_end, t, s.n_slots, s.uav_speed)
        else:
            straight = torch.zeros(u.shape[:-1], dtype=torch.bool, device=device)
        if safety:
            move = safe_headings(*(a.detach().cpu().numpy() for a in (u, u_end, headings, straight)), t, s, plan)
            plan = move.plan
            replaced = torch.as_tensor(move.changed, device=device)
            headings = torch.where(replaced, torch.as_tensor(move.headings, dtype=headings.dtype, device=device),
                                   headings)
            straight = torch.as_tensor(move.straight, device=device)
        u = next_positions(u, u_end, headings, straight, s.uav_speed)
        positions.append(u)
        Hcs.append(Hc)
        Ws.append(W)
        states.append(x)
        straights.append(straight)
    positions_t = torch.stack(positions, dim=1)
    Hc_t = torch.stack(Hcs, dim=1)
    W_t = beamformer(Hc_t.detach(), hs[:, :-1]) if beamformer is not None else torch.stack(Ws, dim=1)
    return Rollout(
        positions=positions_t,
        W=W_t,
        rate=sum_rate(Hc_t, W_t, s.noise_uav_w),
        snr=sensing_snr(hs[:, :-1], W_t, s.noise_gbs_w, s.sensing_gain_lin),
        states=torch.stack(states, dim=1),
        straight=torch.stack(straights, dim=1),
        collision_surrogate=collision_surrogate(positions_t[:, 1:], s.uav_altitude, target[:, 1:], s.d_min, sharpness),
    )
