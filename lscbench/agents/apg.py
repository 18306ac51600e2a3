"""Analytic policy gradients (methods.md §9): the DeepLSC actor trained by Adam on the episode return of eq. 16,
differentiated through the model (``rollout``).

Training charges a smooth collision surrogate in place of eq. 16's −δ1 (a step function has no gradient); the
harness scores the true record. With ``beams = "engine"`` (``apg-hybrid``) the beams of every slot come from a
given beamformer and only the headings learn: since the beamformer maximises its objective over W, the gradient
of that maximum with respect to the positions is the gradient at fixed W (the envelope theorem), which is what
holding the returned W constant gives.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from lscbench.agents.config import AgentConfig
from lscbench.agents.rollout import Beamformer, Rollout, rollout
from lscbench.episodes import Episodes
from lscbench.model.record import episode_records
from lscbench.model.reward import RewardConfig, sensing_shortfall
from lscbench.model.scenario import Scenario


def training_return(r: Rollout, scenario: Scenario, reward: RewardConfig) -> torch.Tensor:
    """Σ_t [R(t) − δ1 c̃(t)] − T δ2 · shortfall per episode (B,), c̃ the collision surrogate and the shortfall
    measured against ``scenario``'s Γ_min (APG trains against ``AgentConfig.design``'s raised one)."""
    s = scenario
    shortfall = sensing_shortfall(r.snr, s, reward.penalty_units)
    return torch.sum(r.rate - reward.delta1 * r.collision_surrogate, dim=-1) - s.n_slots * reward.delta2 * shortfall


def batch_record(scenario: Scenario, r: Rollout, episodes: Episodes) -> dict[str, Any]:
    """One training record for a gradient step: the system-model §7 records of the batch's episodes, scored by
    the harness's function, averaged (numbers), all-of (booleans) and summed (collisions), plus shares met."""
    positions, W = r.positions.detach().cpu().numpy(), r.W.detach().cpu().numpy()
    records, _ = episode_records(scenario, positions, W, episodes.target, episodes.uav_end)
    out: dict[str, Any] = {}
    for key, value in records[0].items():
        values = [rec[key] for rec in records]
        if isinstance(value, bool):
            out[key] = bool(all(values))
        elif key == "n_collisions":
            out[key] = int(sum(values))
        else:
            out[key] = float(np.mean(values))
    out["feasible_share"] = float(np.mean([rec["feasible"] for rec in records]))
    out["sensing_ok_share"] = float(np.mean([rec["sensing_ok"] for rec in records]))
    return out


def train_apg(actor: torch.nn.Module, optimiser: torch.optim.Optimizer, rng: np.random.Generator,
              config: AgentConfig, scenario: Scenario, episodes: Episodes, beamformer: Beamformer | None,
              on_record: Callable[[dict[str, Any]], None], checkpoint_every: int = 0,
              on_checkpoint: Callable[[int], None] = lambda steps: None) -> list[dict[str, Any]]:
    """Run ``config.gradient_steps`` steps of ``optimiser`` on ``actor``, each on ``config.batch_episodes``
    episodes drawn from ``episodes`` with ``rng``; returns one record per step: ``gradient_step`` counts the steps
    from 0 and ``episode`` the simulated episodes, (step + 1) · batch − 1 after this one, as a DDPG record's
    ``episode`` is the training episode it played.
    ``on_checkpoint(finished steps)`` is called after every ``checkpoint_every`` steps (never when 0)."""
    c, s = config, scenario
    reward, design = c.reward(), c.design(scenario)
    records = []
    for step in range(c.gradient_steps):
        rows = np.sort(rng.integers(0, len(episodes), size=c.batch_episodes))
        batch = episodes.select(rows)
        played = rollout(actor, s, batch, c.straight_rule, c.formulation(), beamformer, c.collision_sharpness, c.safety)
        returns = training_return(played, design, reward)
        optimiser.zero_grad()
        (-torch.mean(returns) / s.n_slots).backward()
        optimiser.step()
        record = batch_record(s, played, batch)
        record.update(gradient_step=step, episode=(step + 1) * c.batch_episodes - 1,
                      episode_return=float(torch.mean(returns.detach())), batch_episodes=c.batch_episodes)
        records.append(record)
        on_record(record)
        if checkpoint_every and (step + 1) % checkpoint_every == 0:
            on_checkpoint(step + 1)
    return records
