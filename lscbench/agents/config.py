"""Typed configuration of the learning core; defaults are the paper's Table I (methods.md §4–§5).

A scheme is a configuration of the one core (``SCHEMES``), never a copy of it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from lscbench.encoding import Formulation
from lscbench.model.reward import RewardConfig
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.profiles import PROFILES

APG_REFERENCE_TRAIN_EPISODES = PROFILES["quick"].training_episodes
"""The distinct train episodes at which APG's ``gradient_steps`` hold as configured."""


@dataclass(frozen=True)
class AgentConfig:
    """Hyper-parameters of one learning scheme."""

    algorithm: str = "ddpg"
    """``ddpg`` (deterministic actor, Q critic, target networks), ``ac2`` (Gaussian actor, V critic, on-policy) or
    ``apg`` (the actor alone, by analytic gradients of the return through the differentiable model, §9)."""
    replay: str = "episode"
    """``episode`` (hierarchical replay of whole episodes) or ``transition`` (conventional replay, CER)."""
    augment: bool = True
    """Symmetric experience augmentation with Λ(ω) UAV permutations per sampled episode."""
    straight_rule: bool = True
    """Apply the straight-flight rule (the paper's constrained noise exploration); off for CNE."""
    safety: bool = False
    """Environment: fly through the safety layer (``lscbench.model.safety``, §9) in training and evaluation."""
    observe_mission: bool = False
    """Append each UAV's offset to its destination and (T − t)/T to the state."""
    time_feature: bool = False
    """Environment: append (T − t)/T to the state (§9; with γ = 1 a state's value depends on the slots left)."""
    action_space: str = "direct"
    """Environment: the beams as the entries of W (``direct``, eq. 19) or as ``span`` coefficients (§9)."""
    sensing_attribution: str = "episode"
    """Environment: the sensing shortfall of the episode average charged to every slot (``episode``, eq. 16), or
    each slot's own shortfall charged to it (``slot``, dense shaping, §9)."""
    hidden: int = 128
    """Width of the GRU and of the fully connected layer."""
    lr_actor: float = 1e-4
    """Adam learning rate α_a of the actor."""
    lr_critic: float = 2e-4
    """Adam learning rate α_c of the critic."""
    buffer_episodes: int = 2000
    """Replay capacity D in episodes (CER keeps D·T transitions)."""
    batch_episodes: int = 64
    """Mini-batch N_e in episodes (CER samples N_e·T transitions)."""
    chi_actor: float = 1e-4
    """Soft-update coefficient χ_a of the target actor."""
    chi_critic: float = 1e-4
    """Soft-update coefficient χ_c of the target critic."""
    critic_history: str = "policy"
    """DDPG: what the critic's GRU has seen before slot ℓ when it scores π′ or π at ℓ: the ``policy`` actions at
    every slot (the paper's reading), the ``stored`` actions that were played, or ``none`` (each slot scored
    from a zero hidden state, a feed-forward critic)."""
    reward_scale: float = 1.0
    """Multiplier on the rewards the critic and the AC2 advantage see (scoring is unscaled)."""
    gamma: float = 1.0
    """Discount of the bootstrapped target; 1 because the return is an undiscounted sum."""
    noise_var_init: float = 0.9
    """Initial exploration variance σ²_init (ε_init in Table I)."""
    noise_decay_rate: float = 0.999
    """κ: the exploration variance after k steps is σ²_init κ^k."""
    noise_decay: str = "episode"
    """What k counts: finished training ``episode``s (spec §8.2) or ``slot``s."""
    noise_relative: bool = False
    """DDPG: the beam entries' noise std is σ_k times the rms of the actor's beam outputs in that slot, so that
    exploration perturbs the beam direction by a set share whatever the output scale (headings keep σ_k)."""
    augment_decay_rate: float = 0.999
    """ζ in Λ(ω) = ⌊(M! − 1) ζ^ω⌋."""
    updates_per_episode: int = 1
    """Updates after every training episode (Algorithm 1)."""
    gradient_steps: int = 400
    """APG: Adam steps, each on ``batch_episodes`` train episodes drawn with replacement from the profile's, at
    the ``quick`` profile's number of train episodes (``for_train_episodes`` scales it to a smaller profile)."""
    beams: str = "actor"
    """APG: the beams come from the ``actor`` or, with learned headings only, from the per-slot ``engine``."""
    collision_sharpness: float = 3.0
    """APG: k of the smooth collision surrogate Σ softplus(k (1 − d²/D_min²))/k, used in training only."""
    snr_margin_db: float = 0.5
    """APG: the training return charges the sensing shortfall against Γ_min raised by this margin (dB)."""
    delta1: float = 20.0
    """Collision penalty δ1 of eq. 16."""
    delta2: float = 10.0
    """Sensing-shortfall penalty coefficient δ2 of eq. 16."""
    penalty_units: str = "linear"
    """Units of the sensing shortfall: ``linear`` (spec §8.3) or ``db``."""

    def __post_init__(self) -> None:
        choices = {
            "algorithm": ("ddpg", "ac2", "apg"),
            "beams": ("actor", "engine"),
            "replay": ("episode", "transition"),
            "noise_decay": ("episode", "slot"),
            "penalty_units": ("linear", "db"),
            "action_space": ("direct", "span"),
            "sensing_attribution": ("episode", "slot"),
            "critic_history": ("policy", "stored", "none"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name}: must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        positive_ints = ("hidden", "buffer_episodes", "batch_episodes", "updates_per_episode", "gradient_steps")
        for name in positive_ints:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name}: must be an integer >= 1, got {value!r}")
        unit_interval = ("chi_actor", "chi_critic", "gamma", "noise_decay_rate", "augment_decay_rate")
        for name in unit_interval:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name}: must be in [0, 1], got {getattr(self, name)!r}")
        if not 0.0 <= self.snr_margin_db <= 20.0:
            raise ConfigError(f"snr_margin_db: must be in [0, 20], got {self.snr_margin_db!r}")
        if self.beams == "engine" and self.algorithm != "apg":
            raise ConfigError(f"beams: must be actor unless algorithm is apg, got {self.beams!r}")
        for name in ("lr_actor", "lr_critic", "noise_var_init", "collision_sharpness", "reward_scale"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name}: must be a number in (0, inf), got {getattr(self, name)!r}")
        self.reward()

    def for_train_episodes(self, train_episodes: int) -> "AgentConfig":
        """The configuration trained on ``train_episodes`` distinct train episodes.

        APG's ``gradient_steps`` were chosen at ``quick``'s 300; a profile with fewer distinct episodes takes
        proportionally fewer steps (at least one), so that ``smoke`` checks the machinery in seconds instead of
        playing quick's 25 600 rollouts over 20 episodes. A larger profile keeps the steps: its budget of simulated
        episodes stays the learner's own hyperparameter (methods.md §9). DDPG and AC2 play each episode once.
        """
        if self.algorithm != "apg" or train_episodes >= APG_REFERENCE_TRAIN_EPISODES:
            return self
        steps = math.ceil(self.gradient_steps * train_episodes / APG_REFERENCE_TRAIN_EPISODES)
        return dataclasses.replace(self, gradient_steps=max(1, steps))

    def for_simulated_episodes(self, simulated_episodes: int) -> "AgentConfig":
        """The configuration that simulates ``simulated_episodes`` episodes in training (methods.md §9's budgets):
        APG takes ⌈simulated_episodes / batch_episodes⌉ gradient steps; DDPG and AC2 play that many episodes
        whatever their configuration, so theirs is unchanged."""
        if self.algorithm != "apg":
            return self
        return dataclasses.replace(self, gradient_steps=math.ceil(simulated_episodes / self.batch_episodes))

    def design(self, scenario: Scenario) -> Scenario:
        """``scenario`` with Γ_min raised by ``snr_margin_db``: the requirement APG's training return and
        ``apg-hybrid``'s λ fits aim at, so that meeting it on train leaves a margin on eval."""
        return scenario.replace(snr_min=scenario.snr_min + self.snr_margin_db)

    def reward(self) -> RewardConfig:
        """The reward settings of eq. 16 and the sensing attribution."""
        return RewardConfig(self.delta1, self.delta2, self.penalty_units, self.sensing_attribution)

    def formulation(self) -> Formulation:
        """What the learner observes and how its actions are read."""
        return Formulation(self.observe_mission, self.time_feature, self.action_space)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "AgentConfig":
        """Inverse of ``to_dict``; unknown keys are an error naming them."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown agent field; known: {', '.join(sorted(known))}")
        return cls(**data)


# The paper's schemes (methods.md §4–§5) as configurations of the one core.
SCHEMES: dict[str, AgentConfig] = {
    "deeplsc": AgentConfig(),
    "deeplsc-cne": AgentConfig(straight_rule=False),
    "deeplsc-cer": AgentConfig(replay="transition"),
    "deeplsc-w": AgentConfig(augment=False),
    "ac2": AgentConfig(algorithm="ac2", augment=False),
    "deeplsc-mission": AgentConfig(observe_mission=True),
    # Beyond the paper (methods.md §9): the DeepLSC actor trained through the differentiable model.
    "apg": AgentConfig(algorithm="apg", augment=False, lr_actor=1e-3),
    "apg-hybrid": AgentConfig(algorithm="apg", augment=False, lr_actor=1e-3, beams="engine", batch_episodes=16,
                              gradient_steps=150),
}
