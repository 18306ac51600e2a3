"""Model-based methods (methods.md §2–§3): ``straight-zf``, ``sca-straight`` (causal) and ``sca`` (oracle).

They wrap the optimisers of ``solvers/``. Fits on the train split use straight flights, as the methods fly.
"""

from __future__ import annotations

import math

import numpy as np

from lscbench.channel import channel_vector, uav_channels
from lscbench.constraints import collision_violations, sensing_met, speed_met
from lscbench.episodes import Episodes, make_episodes, straight_flight_channels
from lscbench.methods.base import CausalMethod, Decision, FitContext, Mission, OracleMethod, Plan, SlotState
from lscbench.methods.registry import register
from lscbench.mobility import straight_flight_path
from lscbench.scenario import Scenario
from lscbench.signal import sensing_snr, sum_rate
from solvers.beams import matched_sensing_beam, rzf_beams
from solvers.sca import beamform_episode, least_slack_lambda, solve_slot
from solvers.trajectory import trajectory_nlp

# Share of train episodes in which a fitted parameter must meet the sensing requirement (methods.md §2–§3).
FIT_COVERAGE = 0.95


def smallest_covering(thresholds: np.ndarray, coverage: float = FIT_COVERAGE) -> float:
    """The smallest value v such that v ≥ the threshold of at least ``coverage`` of the episodes.

    ``thresholds`` holds, per train episode, the least parameter value meeting its requirement (inf when none
    does). When no value reaches ``coverage``, this is the smallest value that meets as many episodes as any
    value can; with no reachable episode at all, it is 0.
    """
    ordered = np.sort(np.asarray(thresholds, dtype=float))
    needed = max(math.ceil(coverage * len(ordered)), 1)
    finite = ordered[np.isfinite(ordered)]
    if len(finite) >= needed:
        return float(ordered[needed - 1])
    return float(finite[-1]) if len(finite) else 0.0


def zf_share_beams(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, share: float) -> np.ndarray:
    """[√(1−ρ) W_c, √ρ W_s]: RZF communication beams and the matched sensing beam, each normalised to P_max
    (so the RZF regulariser uses the full budget and SNR is linear in ρ). (..., N, M), (..., N) → (..., N, M+N)."""
    s = scenario
    Wc = rzf_beams(Hc, s.noise_uav_w, s.p_max_w)
    Ws = matched_sensing_beam(hs, s.p_max_w)
    return np.concatenate([np.sqrt(1.0 - share) * Wc, np.sqrt(share) * Ws], axis=-1)


@register
class StraightZF(CausalMethod):
    """Straight flights, RZF beams, and a matched sensing beam with a fixed power share ρ fitted on train."""

    name = "straight-zf"

    def __init__(self) -> None:
        self.share = 0.0

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        s = scenario
        episodes = make_episodes(s, context.training_episodes, seed=context.seed, split="train")
        Hc, hs = straight_flight_channels(s, episodes)
        # SNR is linear in ρ: SNR(ρ) = (1−ρ)·a + ρ·b, per slot.
        snr = lambda share: sensing_snr(hs, zf_share_beams(Hc, hs, s, share), s.noise_gbs_w, s.sensing_gain_lin)  # noqa: E731
        a, b = snr(0.0), snr(1.0)
        goal = s.snr_min_lin
        if s.sensing_constraint == "average":
            a, b = a.mean(axis=-1, keepdims=True), b.mean(axis=-1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(a >= goal, 0.0, np.where(b > a, (goal - a) / (b - a), np.inf))
        need = np.where(need <= 1.0, need, np.inf).max(axis=-1)
        self.share = smallest_covering(need)
        return []

    def fitted_parameters(self) -> dict:
        return {"sensing_share": self.share}

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator):
        return _ZFPolicy(scenario, self.share)


class _ZFPolicy:
    def __init__(self, scenario: Scenario, share: float) -> None:
        self.scenario, self.share = scenario, share

    def decide(self, state: SlotState) -> Decision:
        return Decision(zf_share_beams(state.Hc, state.hs, self.scenario, self.share), None)


def per_slot_target(scenario: Scenario) -> float | None:
    """Γ_min as a per-slot SNR target under ``sensing_constraint = per_slot``; None under ``average``."""
    return scenario.snr_min_lin if scenario.sensing_constraint == "per_slot" else None


def fit_episode_beams(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, hint: float | None = None):
    """Beams of one episode that meet its sensing requirement with the least slack: the λ search under
    ``average`` (started near ``hint``, a neighbouring problem's λ, when given), per-slot SNR targets at λ = 0
    under ``per_slot``. Returns (beams, regime)."""
    target = per_slot_target(scenario)
    if target is not None:
        beams = beamform_episode(Hc, hs, scenario, 0.0, snr_target=target)
        return beams, "per_slot"
    if hint:
        fit = least_slack_lambda(Hc, hs, scenario, start=hint, factor=1.5)
    else:
        fit = least_slack_lambda(Hc, hs, scenario)
    return fit.beams, fit.regime


@register
class SCAStraight(CausalMethod):
    """Straight flights and per-slot SCA with one λ, fitted on train as the smallest λ that meets the
    average requirement in 95 % of train episodes."""

    name = "sca-straight"

    def __init__(self) -> None:
        self.lam = 0.0
        self.regimes: list[str] = []

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        s = scenario
        if per_slot_target(s) is not None:
            return []
        episodes = make_episodes(s, context.fit_episodes, seed=context.seed, split="train")
        Hc, hs = straight_flight_channels(s, episodes)
        thresholds = []
        for i in range(len(episodes)):
            beams, regime = fit_episode_beams(Hc[i], hs[i], s)
            self.regimes.append(regime)
            thresholds.append(beams.lam if regime in ("free", "binding") else np.inf)
        self.lam = smallest_covering(np.array(thresholds))
        return []

    def fitted_parameters(self) -> dict:
        return {"lambda": self.lam, "train_regimes": self.regimes}

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator):
        return _SCAPolicy(scenario, self.lam)


class _SCAPolicy:
    def __init__(self, scenario: Scenario, lam: float) -> None:
        self.scenario, self.lam = scenario, lam

    def decide(self, state: SlotState) -> Decision:
        s = self.scenario
        result = solve_slot(state.Hc, state.hs, s, lam=self.lam, snr_target=per_slot_target(s))
        return Decision(result.W, None)


@register
class SCAOracle(OracleMethod):
    """The oracle: knows the target's path, and alternates per-slot SCA (with the episode-exact λ) and a
    CasADi trajectory step, from straight flights, keeping a step only when the episode objective improves."""

    name = "sca"
    max_rounds = 4
    rel_improvement = 1e-3

    def plan(self, scenario: Scenario, episode: Episodes, rng: np.random.Generator) -> Plan:
        s = scenario
        target = episode.target[0]
        hs = channel_vector(target[:-1], s)
        positions = straight_flight_path(episode.uav_start[0], episode.uav_end[0], s.n_slots, s.uav_speed)
        beams, _ = fit_episode_beams(uav_channels(positions[:-1], s), hs, s)
        score = self._score(positions, beams.W, target, hs, s)
        nlp = trajectory_nlp(s)
        for _ in range(self.max_rounds):
            moved = nlp.solve(beams.W, target, positions)
            # IPOPT's status is advisory: a step counts when its positions pass the harness's own checks.
            if not (np.all(np.isfinite(moved.positions)) and speed_met(moved.positions, s.uav_speed)):
                break
            # The SNR does not depend on the UAVs, so the old beams still meet the requirement on the new path.
            candidates = [(self._score(moved.positions, beams.W, target, hs, s), moved.positions, beams)]
            Hc = uav_channels(moved.positions[:-1], s)
            refit, _ = fit_episode_beams(Hc, hs, s, hint=beams.lam)
            candidates.append((self._score(moved.positions, refit.W, target, hs, s), moved.positions, refit))
            best_score, best_positions, best_beams = max(candidates, key=lambda c: c[0])
            if best_score <= score:
                break
            improved_rate = best_score[:2] == score[:2]
            gain = (best_score[2] - score[2]) / max(abs(score[2]), 1e-12)
            score, positions, beams = best_score, best_positions, best_beams
            if improved_rate and gain < self.rel_improvement:
                break
        return Plan(positions, beams.W)

    @staticmethod
    def _score(
        positions: np.ndarray, W: np.ndarray, target: np.ndarray, hs: np.ndarray, scenario: Scenario
    ) -> tuple[bool, bool, float]:
        """The episode objective, ordered: (collision-free, sensing requirement met, sum-rate)."""
        s = scenario
        collision_free = not np.any(collision_violations(positions, s.uav_altitude, target, s.d_min))
        snr = sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin)
        met = bool(sensing_met(snr, s.snr_min_lin, s.sensing_constraint))
        return collision_free, met, float(np.sum(sum_rate(uav_channels(positions[:-1], s), W, s.noise_uav_w)))
