"""The reward of paper eq. 16 with the attribution of methods.md §4 and the units of methods.md §8.3.

The functions run on numpy arrays or torch tensors (``lscbench.model.arrays``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lscbench.model.arrays import namespace
from lscbench.model.scenario import ConfigError, Scenario


@dataclass(frozen=True)
class RewardConfig:
    """Penalty coefficients of eq. 16 (Table I) and the units of the sensing penalty."""

    delta1: float = 20.0
    """Collision penalty δ1, replacing R(t) for the move that collides."""
    delta2: float = 10.0
    """Sensing penalty coefficient δ2, times the shortfall of the episode-average SNR."""
    penalty_units: str = "linear"
    """``linear`` (spec §8.3) or ``db``: the units of Γ_min − average SNR."""
    sensing_attribution: str = "episode"
    """``episode``: every slot pays δ2 · the shortfall of the episode-average SNR (eq. 16); ``slot``: slot t pays
    δ2 · its own shortfall max(0, Γ_min − SNR(t)), a dense shaping beyond the paper (methods.md §9)."""

    def __post_init__(self) -> None:
        for name in ("delta1", "delta2"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise ConfigError(f"{name}: must be a number in [0, inf), got {value!r}")
        if self.penalty_units not in ("linear", "db"):
            raise ConfigError(f"penalty_units: must be one of linear, db, got {self.penalty_units!r}")
        if self.sensing_attribution not in ("episode", "slot"):
            raise ConfigError(f"sensing_attribution: must be one of episode, slot, got {self.sensing_attribution!r}")


def sensing_shortfall(snr, scenario: Scenario, units: str, per_slot: bool = False):
    """max(0, Γ_min − average SNR) over per-slot SNRs (..., T) linear → (...), in linear or dB units; with
    ``per_slot``, each slot's own max(0, Γ_min − SNR(t)) → (..., T)."""
    xp = namespace(snr)
    avg = snr if per_slot else xp.mean(snr, axis=-1)
    if units == "linear":
        return xp.clip(scenario.snr_min_lin - avg, min=0.0)
    with np.errstate(divide="ignore"):
        avg_db = 10.0 * xp.log10(avg)
    return xp.clip(scenario.snr_min - avg_db, min=0.0)


def immediate_rewards(rate, collided, config: RewardConfig):
    """R(t), or −δ1 where slot t's move collides: (...) → (...)."""
    xp = namespace(rate, collided)
    return xp.where(collided, xp.full_like(rate, -config.delta1), rate)


def episode_rewards(rate, collided, snr, scenario: Scenario, config: RewardConfig):
    """Per-slot rewards r_0 … r_{T−1} of eq. 16 (..., T), known once the episode ends.

    rate: (..., T) bps/Hz; collided: bool (..., T), the move of slot t; snr: (..., T) linear.
    Every slot loses δ2 · shortfall when the average requirement is unmet, or with ``sensing_attribution`` =
    ``slot`` δ2 · its own shortfall.
    """
    if config.sensing_attribution == "slot":
        penalty = config.delta2 * sensing_shortfall(snr, scenario, config.penalty_units, per_slot=True)
    else:
        penalty = config.delta2 * sensing_shortfall(snr, scenario, config.penalty_units)[..., None]
    return immediate_rewards(rate, collided, config) - penalty


def step_sensing_penalty(snr, done: bool, scenario: Scenario, config: RewardConfig):
    """The sensing charge of a step, given the SNRs of slots 0 … t (..., t+1) linear → (...): with ``episode``
    attribution, T·δ2·shortfall on the last step and 0 before (so a return sums to eq. 16's); with ``slot``,
    δ2 · slot t's own shortfall."""
    xp = namespace(snr)
    if config.sensing_attribution == "slot":
        return config.delta2 * sensing_shortfall(snr[..., -1:], scenario, config.penalty_units, per_slot=True)[..., 0]
    if not done:
        return xp.zeros_like(snr[..., -1])
    return scenario.n_slots * config.delta2 * sensing_shortfall(snr, scenario, config.penalty_units)
