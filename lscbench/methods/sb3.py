"""Reference learners from Stable-Baselines3 (methods.md §9), the optional extra ``rl``.

``sb3-td3``, ``sb3-sac``, ``sb3-ppo`` and ``sb3-recurrentppo`` learn on the paper's formulation; each has a
``-shaped`` twin on the formulation options of the environment (span beams, per-slot sensing charge, time
feature). All train through ``BatchVecEnv`` on the profile's train episodes, in order, for the same number of
slots as the core's learners (simulated episodes × T), ``parallel_episodes`` at a time (one at the profile's
budget, where the vectorised env plays exactly as one Gymnasium env), record every training episode as the
harness scores it, and act at evaluation as causal methods: the deterministic action for the slot's
observation, decoded by the same ``Formulation``.

Hyperparameters follow RL Zoo's continuous-control settings where the budget allows (``SETTINGS``); SB3 seeds
its own generators from the training seed (its API has no generator argument).
"""

from __future__ import annotations

import copy
import importlib
import importlib.util
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lscbench.encoding import Formulation, decode_headings, state_scale
from lscbench.env import BatchEnv
from lscbench.episodes import make_episodes, straight_flight_channels
from lscbench.methods.base import CausalMethod, Decision, FitContext, Mission, SlotState
from lscbench.methods.model_based import EngineBeams, fit_lambda, fit_sensing_share, zf_share_beams
from lscbench.methods.registry import register
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.reward import RewardConfig
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.profiles import Profile

EXTRA = "rl"


@dataclass(frozen=True)
class Learner:
    """An SB3 algorithm and its settings."""

    module: str
    algorithm: str
    policy: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    action_noise: float | None = None
    """Std of TD3's Gaussian exploration noise, in units of the [−1, 1] action range."""


# RL Zoo's MuJoCo-style settings; learning_starts is cut from 10000 to 25 episodes (1000 slots at T = 40),
# since the quick budget is 12000 slots in all.
_OFF_POLICY = {"learning_rate": 1e-3, "buffer_size": 200_000, "batch_size": 256, "learning_starts": 1000,
               "gamma": 0.99, "policy_kwargs": {"net_arch": [256, 256]}}
SETTINGS: dict[str, Learner] = {
    "td3": Learner("stable_baselines3", "TD3", "MlpPolicy", dict(_OFF_POLICY), action_noise=0.1),
    "sac": Learner("stable_baselines3", "SAC", "MlpPolicy", dict(_OFF_POLICY, learning_rate=3e-4)),
    "ppo": Learner("stable_baselines3", "PPO", "MlpPolicy",
                   {"n_steps": 1024, "batch_size": 64, "n_epochs": 10, "learning_rate": 3e-4, "gae_lambda": 0.95,
                    "gamma": 0.99, "ent_coef": 0.0, "clip_range": 0.2}),
    "recurrentppo": Learner("sb3_contrib", "RecurrentPPO", "MlpLstmPolicy",
                            {"n_steps": 1024, "batch_size": 128, "n_epochs": 10, "learning_rate": 3e-4,
                             "gae_lambda": 0.95, "gamma": 0.99, "ent_coef": 0.0}),
}
SHAPED = Formulation(time_feature=True, action_space="span")  # with the per-slot sensing charge


def largest_divisor(n: int, most: int) -> int:
    """The largest k ≤ max(most, 1) that divides n."""
    return max(k for k in range(1, max(most, 1) + 1) if n % k == 0)


MAX_BATCHES = 1500
"""The most batches of episodes one training run of an SB3 learner plays (60 000 batch steps at T = 40). A larger
budget plays more episodes at once instead, so that the experience sweep's 300 000 episodes cost the learner's
updates rather than SB3's per-step overhead; the budgets of the committed runs (up to 30 000 for the hybrids, the
profile's for the others) are below it."""


def silent_logger():
    """An SB3 logger that writes nowhere: SB3's default makes an empty tempdir/SB3-<time> folder per learn()."""
    from stable_baselines3.common.logger import Logger

    return Logger(folder=None, output_formats=[])


def policy_optimisers(model) -> list:
    """The torch optimisers of an SB3 model's policy: PPO's one, TD3's and SAC's actor and critic."""
    import torch

    optimisers = [getattr(module, "optimizer", None) for module in model.policy.modules()]
    return [o for o in optimisers if isinstance(o, torch.optim.Optimizer)]


def step_tensors_together(model) -> None:
    """Switch every optimiser of an SB3 model's policy to torch's multi-tensor (``foreach``) implementation,
    keeping SB3's settings (PPO's Adam eps of 1e-5). On the CPU it does the per-tensor loop's arithmetic bit for
    bit (test_sb3), in fewer Python calls per step."""
    for optimiser in policy_optimisers(model):
        for group in optimiser.param_groups:
            group["foreach"] = True


def train_model(model, slot_steps: int, **learn_kwargs) -> None:
    """``model.learn`` for ``slot_steps`` with torch.distributions' argument checks off: they change no number and
    cost PPO about 3 % of its training time (bench env); the vectorised env refuses actions that are not finite,
    which is what a diverged policy would have tripped them on."""
    with unchecked_distributions():
        model.learn(total_timesteps=slot_steps, **learn_kwargs)


@contextmanager
def unchecked_distributions():
    import torch

    previous = torch.distributions.Distribution._validate_args  # the default that set_default_validate_args sets
    torch.distributions.Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        torch.distributions.Distribution.set_default_validate_args(previous)


def parallel_episodes(simulated_episodes: int, least: int) -> int:
    """Episodes an SB3 learner plays at once at a budget of ``simulated_episodes``: the largest divisor of the
    budget up to max(``least``, ⌈budget / MAX_BATCHES⌉), so that every batch is full."""
    return largest_divisor(simulated_episodes, max(least, -(-simulated_episodes // MAX_BATCHES)))


def rollout_slots(training_episodes: int, n_slots: int, most: int = 1024) -> int:
    """PPO's rollout length: whole episodes, as many as fit in ``most`` slots while dividing the budget, so that
    learning stops exactly at the budget (a rollout is always collected in full)."""
    return largest_divisor(training_episodes, most // n_slots) * n_slots


def extra_installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None and importlib.util.find_spec("stable_baselines3") is not None


class SB3Method(CausalMethod):
    """One SB3 learner on one formulation; subclasses set ``learner`` and ``shaped``."""

    learning = True
    family = "sb3"
    extra = EXTRA
    fit_seconds_per_episode = 0.4  # committed quick units: 0.04 (PPO) to 0.66 (SAC) s per training record
    learner: Learner
    shaped: bool = False

    def __init__(self) -> None:
        self.model = None
        self.formulation = SHAPED if self.shaped else Formulation()
        self.used: dict = {}

    @classmethod
    def configuration(cls) -> str:
        formulation = "span beams, per-slot sensing charge, time feature" if cls.shaped else "the paper's formulation"
        return f"{cls.learner.algorithm} ({cls.learner.policy}) on {formulation}"

    def check(self, scenario: Scenario) -> None:
        if not extra_installed(self.learner.module):
            raise ConfigError(f"{self.name}: needs the optional extra '{EXTRA}' (stable-baselines3, sb3-contrib); "
                              f"pip install 'lscbench[{EXTRA}]'")

    def training_records(self, training_episodes: int, simulated_episodes: int | None = None) -> int:
        return simulated_episodes or training_episodes

    def fit_work(self, profile: Profile, simulated_episodes: int | None = None) -> int:
        return self.training_records(profile.training_episodes, simulated_episodes)

    def training_used(self) -> dict:
        return self.used

    def make_env(self, scenario: Scenario, episodes, on_episode, num_envs: int = 1):
        """The training env: ``BatchVecEnv`` over ``episodes`` in order, ``num_envs`` at a time, reading actions,
        observing and paying as the formulation says, and reporting every finished episode's record (with the
        return the learner was paid) to ``on_episode``."""
        from lscbench.vec_env import BatchVecEnv  # Stable-Baselines3 loads here, with the extra

        reward = RewardConfig(sensing_attribution="slot" if self.shaped else "episode")
        return BatchVecEnv(scenario, episodes, num_envs, reward=reward, formulation=self.formulation,
                           safety=self.safety, on_episode=on_episode)

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        self.check(scenario)
        episodes = make_episodes(scenario, context.training_episodes, seed=context.training_seed, split="train")
        envs = parallel_episodes(self.training_records(context.training_episodes, context.simulated_episodes), 1)
        return self.learn(scenario, context, lambda on_episode: self.make_env(scenario, episodes, on_episode, envs),
                          rollout_envs=envs)

    def algorithm_kwargs(self, scenario: Scenario, simulated_episodes: int, rollout_envs: int,
                         action_dim: int) -> dict[str, Any]:
        """SB3's keyword arguments for this learner at a budget of ``simulated_episodes`` played ``rollout_envs`` at
        a time, with actions of ``action_dim``: the configured ones, PPO's rollout and mini-batch fitted to the
        budget, and TD3's exploration noise."""
        kwargs = copy.deepcopy(self.learner.kwargs)  # SB3 writes into policy_kwargs (SAC adds use_sde)
        if "n_steps" in kwargs:  # per env: a rollout is rollout_envs times as long
            kwargs["n_steps"] = rollout_slots(simulated_episodes // rollout_envs, scenario.n_slots,
                                              kwargs["n_steps"] // rollout_envs)
            # The largest mini-batch that divides the rollout (no truncated batch), up to the configured one or, for
            # a longer rollout than configured, to as many mini-batches per rollout as configured.
            rollout = kwargs["n_steps"] * rollout_envs
            most = max(kwargs["batch_size"], rollout * kwargs["batch_size"] // self.learner.kwargs["n_steps"])
            kwargs["batch_size"] = largest_divisor(rollout, most)
        if self.learner.action_noise is not None:
            from stable_baselines3.common.noise import NormalActionNoise

            kwargs["action_noise"] = NormalActionNoise(np.zeros(action_dim), np.full(action_dim,
                                                                                     self.learner.action_noise))
        return kwargs

    def build_model(self, scenario: Scenario, env, simulated_episodes: int, rollout_envs: int, seed: int,
                    device: str = "cpu"):
        """The SB3 model this learner trains on ``env``: ``algorithm_kwargs``' settings, a logger that writes
        nowhere, and optimisers that step all their tensors in one call."""
        algorithm = getattr(importlib.import_module(self.learner.module), self.learner.algorithm)
        kwargs = self.algorithm_kwargs(scenario, simulated_episodes, rollout_envs, env.action_space.shape[0])
        model = algorithm(self.learner.policy, env, seed=seed, device=device, verbose=0, **kwargs)
        model.set_logger(silent_logger())
        step_tensors_together(model)
        return model

    def learn(self, scenario: Scenario, context: FitContext, make_env: Callable[[Callable], Any],
              rollout_envs: int = 1) -> list[dict]:
        """Train ``self.model`` for the budget on the env ``make_env(on_episode)`` (which plays the train episodes in
        order, then again, ``rollout_envs`` at a time, and reports each finished one); the training records."""
        records: list[dict] = []

        def on_episode(record: dict) -> None:
            records.append(dict(record, episode=len(records)))
            context.on_training_episode(records[-1])

        env = make_env(on_episode)
        simulated = self.training_records(context.training_episodes, context.simulated_episodes)
        self.model = self.build_model(scenario, env, simulated, rollout_envs, context.training_seed, context.device)
        # A gradient step is a step of the critic's optimiser (TD3, SAC) or of the policy's (PPO: one per mini-batch).
        steps: list[int] = []
        hook = getattr(self.model, "critic", self.model.policy).optimizer.register_step_post_hook(
            lambda *args: steps.append(1))
        train_model(self.model, simulated * scenario.n_slots)
        hook.remove()
        self.used = {"train_episodes": min(simulated, context.training_episodes), "simulated_episodes": len(records),
                     "gradient_steps": len(steps)}
        return records

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> "SB3Policy":
        if self.model is None:
            raise RuntimeError(f"{self.name}: start_episode before fit")
        return SB3Policy(self.model, self.formulation, scenario, mission.uav_end,
                         recurrent=self.learner.algorithm == "RecurrentPPO")

    def save(self, directory) -> None:
        if self.model is None:
            raise RuntimeError(f"{self.name}: save before fit")
        directory.mkdir(parents=True, exist_ok=True)
        self.model.save(directory / "model.zip")


class SB3Policy:
    """The trained model's deterministic action for each slot's observation."""

    def __init__(self, model, formulation: Formulation, scenario: Scenario, uav_end: np.ndarray,
                 recurrent: bool) -> None:
        self.model, self.formulation, self.scenario = model, formulation, scenario
        self.uav_end, self.scale = uav_end, state_scale(scenario)
        self.recurrent, self.memory = recurrent, None

    def act(self, state: SlotState) -> np.ndarray:
        """The model's deterministic action for the slot's observation, (action_dim,)."""
        s, f = self.scenario, self.formulation
        obs = f.observe(state.Hc[None], state.hs[None], state.positions[None], state.t, self.uav_end[None], s,
                        self.scale)
        if self.recurrent:
            action, self.memory = self.model.predict(obs, state=self.memory, episode_start=np.array([state.t == 0]),
                                                     deterministic=True)
        else:
            action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=float)[0]

    def decide(self, state: SlotState) -> Decision:
        W, headings = self.formulation.decode(self.act(state)[None], state.Hc[None], state.hs[None], self.scenario)
        return Decision(W[0], headings[0])


HYBRID_FORMULATION = Formulation(observe_mission=True)
"""What a hybrid learner sees: the state, each UAV's offset to its destination and the time left, which headings
need to plan a mission's end."""
HYBRID_ENVS = 20
"""Train episodes a hybrid plays at once through ``BatchVecEnv`` (at most, below ``MAX_BATCHES`` batches; a divisor
of its budget)."""
HYBRID_SNR_MARGIN_DB = 0.5
"""The margin on Γ_min of a hybrid's λ and share fits, as ``apg-hybrid``'s (``AgentConfig.snr_margin_db``)."""


def hybrid_design(scenario: Scenario) -> Scenario:
    """``scenario`` with Γ_min raised by ``HYBRID_SNR_MARGIN_DB``: what a hybrid's share and λ fits aim at."""
    return scenario.replace(snr_min=scenario.snr_min + HYBRID_SNR_MARGIN_DB)


class SB3Hybrid(SB3Method):
    """A hybrid model-free learner (methods.md §9): an SB3 learner chooses the M headings and every slot's beams
    are optimised. In training the beams are closed-form, ``zf_share_beams`` (regularised zero-forcing with the
    sensing share fitted on the train split's straight flights), 0.005 ms per slot against the engine's 4 to 7; at
    evaluation they come from the engine at a λ fitted, as ``apg-hybrid``'s, on the learned flights of the fit
    episodes, polished by SDR/SCA. Both fits aim at Γ_min raised by ``HYBRID_SNR_MARGIN_DB``."""

    def __init__(self) -> None:
        super().__init__()
        self.formulation = HYBRID_FORMULATION
        self.share, self.lam, self.regimes = 0.0, 0.0, []

    @classmethod
    def configuration(cls) -> str:
        return (f"{cls.learner.algorithm} ({cls.learner.policy}) choosing the headings; beams from zero-forcing "
                "in training, from the engine at a fitted λ at evaluation")

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        from lscbench.vec_env import BatchVecEnv  # Stable-Baselines3 loads here, with the extra

        self.check(scenario)
        design = hybrid_design(scenario)
        episodes = make_episodes(scenario, context.training_episodes, seed=context.training_seed, split="train")
        self.share = fit_sensing_share(*straight_flight_channels(scenario, episodes), design)
        simulated = self.training_records(context.training_episodes, context.simulated_episodes)
        envs = parallel_episodes(simulated, HYBRID_ENVS)
        records = self.learn(scenario, context, lambda on_episode: BatchVecEnv(
            scenario, episodes, envs, formulation=self.formulation, safety=self.safety, on_episode=on_episode,
            beamformer=self.training_beams(scenario)), rollout_envs=envs)
        fit = make_episodes(scenario, context.fit_episodes, seed=context.training_seed, split="train")
        flown = self.fly(scenario, fit).positions
        self.lam, self.regimes = fit_lambda(uav_channels(flown[:, :-1], scenario),
                                            channel_vector(fit.target[:, :-1], scenario), design)
        return records

    def training_beams(self, scenario: Scenario) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        return lambda Hc, hs: zf_share_beams(Hc, hs, scenario, self.share)

    def fly(self, scenario: Scenario, episodes) -> BatchEnv:
        """``episodes`` played by the trained headings and the training beams; the finished env."""
        env = BatchEnv(scenario, episodes, formulation=self.formulation, safety=self.safety)
        obs, beams = env.reset(), self.training_beams(scenario)
        for _ in range(scenario.n_slots):
            action, _ = self.model.predict(obs, deterministic=True)
            Hc, hs, _ = env.current_state()
            obs, _, _, _ = env.step_decoded(beams(Hc, hs), decode_headings(np.asarray(action, dtype=float)))
        return env

    def fitted_parameters(self) -> dict:
        return {"sensing_share": self.share, "lambda": self.lam, "fit_episodes": len(self.regimes),
                "train_regimes": self.regimes}

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> "HybridSB3Policy":
        if self.model is None:
            raise RuntimeError(f"{self.name}: start_episode before fit")
        return HybridSB3Policy(SB3Policy(self.model, self.formulation, scenario, mission.uav_end, recurrent=False),
                               EngineBeams(hybrid_design(scenario), self.lam))


class HybridSB3Policy:
    """Headings from the trained model, beams from the engine at the fitted λ (SDR/SCA-polished)."""

    def __init__(self, headings: SB3Policy, beams: EngineBeams) -> None:
        self.headings, self.beams = headings, beams

    def decide(self, state: SlotState) -> Decision:
        action = self.headings.act(state)
        W, status = self.beams.beams(state)
        return Decision(W, decode_headings(action), solver_status=status)


def _register(key: str, shaped: bool) -> None:
    """The factory of the SB3 reference learners: ``sb3-<key>`` on the paper's formulation, or ``-shaped`` on the
    formulation options, with ``SETTINGS[key]`` (``compare --list`` shows both)."""
    name = f"sb3-{key}" + ("-shaped" if shaped else "")
    formulation = "span beams, per-slot sensing charge and a time feature" if shaped else "the paper's formulation"
    doc = f"Stable-Baselines3's {SETTINGS[key].algorithm} on {formulation} (methods.md §9)."
    register(type(f"SB3_{key}{'_shaped' if shaped else ''}", (SB3Method,),
                  {"name": name, "learner": SETTINGS[key], "shaped": shaped, "__doc__": doc, "__module__": __name__}))


for _key in SETTINGS:
    for _shaped in (False, True):
        _register(_key, _shaped)
for _key in ("td3", "ppo"):  # the hybrid learners of methods.md §9: model-free headings, optimised beams
    register(type(f"SB3Hybrid_{_key}", (SB3Hybrid,), {
        "name": f"{_key}-hybrid", "learner": SETTINGS[_key], "__module__": __name__,
        "__doc__": f"Stable-Baselines3's {SETTINGS[_key].algorithm} choosing the headings, beams optimised."}))
