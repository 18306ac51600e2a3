"""Model-based methods (methods.md §2–§3): ``zf-direct``, ``sca-direct`` (causal) and ``sca`` (oracle).

They wrap the optimisers of ``solvers/``. The causal references fly the direct flights of ``solvers.direct_flights``
(computed from the mission alone), and fit on the train split's direct flights, as they fly.
"""

from __future__ import annotations

import math

import numpy as np

from lscbench.episodes import Episodes, make_episodes, straight_flight_channels
from lscbench.methods.base import CausalMethod, Decision, FitContext, Mission, OracleMethod, Plan, SlotState
from lscbench.methods.registry import register
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import collision_violations, sensing_met, speed_met
from lscbench.model.mobility import straight_flight_path
from lscbench.model.scenario import Scenario
from lscbench.profiles import Profile
from lscbench.model.signal import sensing_snr, sum_rate
from solvers.beams import rzf_beams
from solvers.direct_flights import direct_flight_paths, direct_flights
from solvers.engine import solve_slots
from solvers.episode_ascent import AscentSettings
from solvers.lambda_fit import EpisodeBeams, beamform, least_slack_lambdas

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


def share_intervals(a: np.ndarray, b: np.ndarray, goal: float) -> tuple[np.ndarray, np.ndarray]:
    """Per episode, the interval [low, high] ⊆ [0, 1] of shares ρ with (1−ρ)·a + ρ·b ≥ ``goal`` in every slot;
    a, b (E, T) are the SNRs at ρ = 0 and 1. Empty intervals have low > high. → (E,), (E,)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        low = np.where(b > a, (goal - a) / (b - a), np.where(a >= goal, 0.0, np.inf))
        high = np.where(b < a, (a - goal) / (a - b), np.where(b >= goal, 1.0, -np.inf))
    return np.maximum(low.max(axis=-1), 0.0), np.minimum(high.min(axis=-1), 1.0)


def smallest_covering_share(low: np.ndarray, high: np.ndarray, coverage: float = FIT_COVERAGE) -> float:
    """The smallest ρ inside the intervals of at least ``coverage`` of the episodes, else the smallest ρ inside
    as many as any ρ is; coverage only rises at an interval's low end, so those (and 0) are the candidates."""
    candidates = np.unique(np.concatenate([[0.0], low[low <= high]]))
    covered = np.array([np.mean((low <= r) & (r <= high)) for r in candidates])
    enough = covered >= coverage * (1 - 1e-12)
    return float(candidates[np.argmax(enough)] if enough.any() else candidates[np.argmax(covered)])


def null_space_sensing_beam(Hc: np.ndarray, hs: np.ndarray, power: float) -> np.ndarray:
    """W_s with ``power`` on conj(h_s) projected onto the null space of the UAVs' channels (methods.md §2), so
    that h_m^T W_s = 0 for every UAV: (..., N, M), (..., N) → (..., N, N). With M ≥ N, or where the projection
    vanishes (h_s in the UAVs' span), it is the matched beam."""
    G = np.swapaxes(Hc, -1, -2)  # (..., M, N): rows h_m^T
    Q, _ = np.linalg.qr(np.conj(np.swapaxes(G, -1, -2)))  # orthonormal basis of span{conj(h_m)}
    matched = np.conj(hs)[..., None]
    projected = matched - Q @ (np.conj(np.swapaxes(Q, -1, -2)) @ matched)
    norm = np.linalg.norm(projected, axis=(-2, -1), keepdims=True)
    usable = (Hc.shape[-1] < Hc.shape[-2]) & (norm > 1e-9 * np.linalg.norm(matched, axis=(-2, -1), keepdims=True))
    direction = np.where(usable, projected / np.where(norm > 0, norm, 1.0),
                         matched / np.linalg.norm(matched, axis=(-2, -1), keepdims=True))
    Ws = np.zeros(hs.shape + (hs.shape[-1],), dtype=complex)
    Ws[..., :, 0] = np.sqrt(power) * direction[..., 0]
    return Ws


def zf_share_beams(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, share: float) -> np.ndarray:
    """[√(1−ρ) W_c, √ρ W_s]: RZF communication beams and the null-space sensing beam, each normalised to P_max
    (so the RZF regulariser uses the full budget and SNR is linear in ρ). (..., N, M), (..., N) → (..., N, M+N)."""
    s = scenario
    Wc = rzf_beams(Hc, s.noise_uav_w, s.p_max_w)
    Ws = null_space_sensing_beam(Hc, hs, s.p_max_w)
    return np.concatenate([np.sqrt(1.0 - share) * Wc, np.sqrt(share) * Ws], axis=-1)


def fit_sensing_share(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario) -> float:
    """The smallest share ρ of P_max on ``zf_share_beams``' sensing beam that meets the requirement on the flights
    of 95 % of the given episodes, Hc (E, T, N, M) and hs (E, T, N)."""
    s = scenario
    # SNR is linear in ρ: SNR(ρ) = (1−ρ)·a + ρ·b, per slot. The null-space beam of methods.md §2 can sense
    # less than the communication beams leak (b < a: the target lies nearly in the UAVs' span), so SNR may
    # fall with ρ and "the smallest share that meets it" is no threshold: each episode meets the requirement
    # on an interval of ρ, and the fit counts coverage on those intervals.
    snr = lambda share: sensing_snr(hs, zf_share_beams(Hc, hs, s, share), s.noise_gbs_w, s.sensing_gain_lin)  # noqa: E731
    a, b = snr(0.0), snr(1.0)
    if s.sensing_constraint == "average":
        a, b = a.mean(axis=-1, keepdims=True), b.mean(axis=-1, keepdims=True)
    return smallest_covering_share(*share_intervals(a, b, s.snr_min_lin))


def direct_flight_channels(scenario: Scenario, episodes: Episodes) -> tuple[np.ndarray, np.ndarray]:
    """Channels of the direct flights (methods.md §2): H_c (n, T, N, M) and h_s (n, T, N) for slots 0 … T−1."""
    s = scenario
    positions, _ = direct_flight_paths(episodes.uav_start, episodes.uav_end, s)
    return uav_channels(positions[:, :-1], s), channel_vector(episodes.target[:, :-1], s)


class DirectFlight:
    """A causal reference's policy for one episode: the mission's direct flights, with beams from ``beams``
    (a callable of the slot's state). The record gains ``direct_flights_found``: False where no collision-free
    path was found and the flights fly the candidate with the fewest UAV–UAV violations."""

    def __init__(self, scenario: Scenario, mission: Mission, beams) -> None:
        self.flights = direct_flights(mission.uav_start, mission.uav_end, scenario)
        self.beams = beams

    def decide(self, state: SlotState) -> Decision:
        W, status = self.beams(state)
        return Decision(W, None, solver_status=status, next_positions=self.flights.positions[state.t + 1])

    def record_fields(self) -> dict:
        return {"direct_flights_found": self.flights.found}


@register
class ZFDirect(CausalMethod):
    """Direct flights, RZF beams, and a matched sensing beam with a fixed power share ρ fitted on train."""

    name = "zf-direct"
    family = "model-based"
    fit_seconds_per_episode = 0.06
    eval_seconds_per_episode = 3.5
    chooses_headings = False

    def __init__(self) -> None:
        self.share = 0.0

    def fit_work(self, profile: Profile, simulated_episodes: int | None = None) -> int:
        return profile.training_episodes  # the share is fitted on every training episode's direct flights

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        episodes = make_episodes(scenario, context.training_episodes, seed=context.training_seed, split="train")
        self.share = fit_sensing_share(*direct_flight_channels(scenario, episodes), scenario)
        return []

    def fitted_parameters(self) -> dict:
        return {"sensing_share": self.share}

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> DirectFlight:
        return DirectFlight(scenario, mission, lambda state: (
            zf_share_beams(state.Hc, state.hs, scenario, self.share), None))


def per_slot_target(scenario: Scenario) -> float | None:
    """Γ_min as a per-slot SNR target under ``sensing_constraint = per_slot``; None under ``average``."""
    return scenario.snr_min_lin if scenario.sensing_constraint == "per_slot" else None


def fit_episode_beams(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, hint: np.ndarray | None = None
                      ) -> EpisodeBeams:
    """Engine beams of E episodes (Hc (E, T, N, M), hs (E, T, N)) that meet each one's sensing requirement with
    the least slack: the λ search under ``average`` (started near ``hint`` (E,), a neighbouring problem's λ, when
    given), per-slot SNR targets at λ = 0 under ``per_slot`` (regime ``per_slot``)."""
    target = per_slot_target(scenario)
    if target is not None:
        return beamform(Hc, hs, scenario, 0.0, snr_target=target, regime="per_slot")
    return least_slack_lambdas(Hc, hs, scenario, hint=hint)


def fit_lambda(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario) -> tuple[float, list[str]]:
    """The smallest λ that meets the average requirement in 95 % of the given train episodes' flights, with each
    episode's regime; (0, []) under a per-slot requirement, which needs no λ. Hc (E, T, N, M), hs (E, T, N)."""
    if per_slot_target(scenario) is not None:
        return 0.0, []
    beams = fit_episode_beams(Hc, hs, scenario)
    met = np.isin(beams.regime, ("free", "binding"))
    return smallest_covering(np.where(met, beams.lam, np.inf)), [str(r) for r in beams.regime]


def fit_train_lambda(scenario: Scenario, context: FitContext, channels=straight_flight_channels
                     ) -> tuple[float, list[str]]:
    """``fit_lambda`` on the flights that ``channels`` (straight by default) gives ``fit_episodes`` train
    episodes."""
    if per_slot_target(scenario) is not None:
        return 0.0, []
    episodes = make_episodes(scenario, context.fit_episodes, seed=context.training_seed, split="train")
    return fit_lambda(*channels(scenario, episodes), scenario)


class EngineBeams:
    """Each slot's beams from the engine at one λ (or the per-slot target), polished by SDR/SCA."""

    def __init__(self, scenario: Scenario, lam: float) -> None:
        self.scenario, self.lam = scenario, lam

    def beams(self, state: SlotState) -> tuple[np.ndarray, str]:
        """The slot's polished W (N, M+N) and the polish's solver status."""
        s = self.scenario
        from solvers.sca import polish  # cvxpy loads where a method needs it

        Hc, hs = state.Hc[None], state.hs[None]
        fast = solve_slots(Hc, hs, s, lam=self.lam, snr_target=per_slot_target(s))
        polished = polish(Hc, hs, fast.W, s)
        return polished.W[0], polished.status[0]


@register
class SCADirect(CausalMethod):
    """Direct flights and per-slot beams at one λ, fitted on the train split's direct flights as the smallest λ
    that meets the average requirement in 95 % of train episodes; each slot's beams come from the engine,
    polished by SDR/SCA."""

    name = "sca-direct"
    family = "model-based"
    chooses_headings = False
    fit_seconds_per_episode = 2.2
    eval_seconds_per_episode = 12.6

    def __init__(self) -> None:
        self.lam = 0.0
        self.regimes: list[str] = []

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        self.lam, self.regimes = fit_train_lambda(scenario, context, direct_flight_channels)
        return []

    def fitted_parameters(self) -> dict:
        return {"lambda": self.lam, "fit_episodes": len(self.regimes), "train_regimes": self.regimes}

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> DirectFlight:
        return DirectFlight(scenario, mission, EngineBeams(scenario, self.lam).beams)


@register
class SCAOracle(OracleMethod):
    """The oracle: knows the target's path. From straight flights (or, where those collide, a collision-free
    start) and from the episode ascent's answers (``solvers.episode_ascent``: headings by exact gradients through
    the model, from several starts), whichever scores best, it alternates per-slot beams at the episode-exact λ
    (the engine) and a CasADi trajectory step (under those beams and under RZF beams), keeping a step only when
    the episode objective improves; the final beams are polished by SDR/SCA.

    The NLP rounds still add to the ascent's answer (1.5 % and 3.1 % on two measured episodes, polish included):
    the NLP's speed constraint is ≤ v, so it may slow a UAV down near the GBS, which the ascent's constant-speed
    headings cannot."""

    name = "sca"
    family = "model-based"
    nlp = True
    episodes_per_unit = 1
    eval_seconds_per_episode = 30.0
    max_rounds = 8
    rel_improvement = 1e-3
    ascent = AscentSettings()

    def plan(self, scenario: Scenario, episode: Episodes, rng: np.random.Generator) -> Plan:
        from solvers.sca import polish  # cvxpy and casadi load where a method needs them
        from solvers.trajectory import trajectory_nlp

        s = scenario
        target = episode.target[0]
        hs = channel_vector(target[:-1], s)
        nlp = trajectory_nlp(s)
        straight = straight_flight_path(episode.uav_start[0], episode.uav_end[0], s.n_slots, s.uav_speed)
        starts = [straight]
        if not self._collision_free(straight, target, s):
            starts.extend(nlp.collision_free_starts(target, straight, rng))
        best = None
        for positions in starts:
            beams = self._beams(positions, hs, s)
            candidate = (self._score(positions, beams.W[0], target, hs, s), positions, beams)
            best = candidate if best is None or candidate[0] > best[0] else best
            if candidate[0][0]:  # the first collision-free start is where the rounds begin
                break
        score, positions, beams = self._ascend(s, episode, target, hs, best, rng)
        for _ in range(self.max_rounds):
            # Beams optimised for the current positions hold the UAVs near them (with fixed beams the rate falls as
            # a UAV leaves its beam), so the NLP also moves under the RZF beams of the same positions, which pull
            # differently; each move is scored with the old beams and with beams refitted on it.
            rzf = zf_share_beams(uav_channels(positions[:-1], s), hs, s, 0.0)
            moves = [nlp.solve(W, target, positions).positions for W in (beams.W[0], rzf)]
            # IPOPT's status is advisory: a move counts when its positions pass the harness's own checks.
            moves = [p for p in moves if np.all(np.isfinite(p)) and speed_met(p, s.uav_speed)]
            if not moves:
                break
            # Both moves' beams are refitted in one λ search (its episodes are searched independently), so the
            # engine runs on both at once instead of one after the other.
            refits = self._beams(np.stack(moves), hs, s, hint=np.full(len(moves), beams.lam[0]))
            candidates = []
            for k, moved in enumerate(moves):
                # The SNR does not depend on the UAVs, so the old beams still meet the requirement on the new path.
                candidates.append((self._score(moved, beams.W[0], target, hs, s), moved, beams))
                refit = refits.select([k])
                candidates.append((self._score(moved, refit.W[0], target, hs, s), moved, refit))
            best_score, best_positions, best_beams = max(candidates, key=lambda c: c[0])
            if best_score <= score:
                break
            improved_rate = best_score[:2] == score[:2]
            gain = (best_score[2] - score[2]) / max(abs(score[2]), 1e-12)
            score, positions, beams = best_score, best_positions, best_beams
            if improved_rate and gain < self.rel_improvement:
                break
        Hc = uav_channels(positions[:-1], s)
        polished = polish(Hc, hs, beams.W[0], s)
        return Plan(positions, polished.W, solver_status=polished.status)

    def _ascend(self, scenario: Scenario, episode: Episodes, target: np.ndarray, hs: np.ndarray, best, rng):
        """The better of ``best`` (score, positions, beams) and the episode ascent's answers from its heading
        starts, each answer's beams refitted with the least slack; the ascent prices sensing at ``best``'s λ."""
        from solvers.episode_ascent import ascend, heading_starts

        s = scenario
        score, positions, beams = best
        start, end = episode.uav_start[0], episode.uav_end[0]
        starts = heading_starts(start, end, s.gbs_xy, s.n_slots, self.ascent, rng)
        found = [p for p in ascend(s, start, end, target, hs, float(beams.lam[0]), starts, self.ascent)[0]
                 if p is not None]
        if not found:
            return best
        refits = self._beams(np.stack(found), hs, s, hint=np.full(len(found), beams.lam[0]))
        for i, path in enumerate(found):
            candidate = (self._score(path, refits.W[i], target, hs, s), path, refits.select([i]))
            if candidate[0] > score:
                score, positions, beams = candidate
        return score, positions, beams

    @staticmethod
    def _beams(positions: np.ndarray, hs: np.ndarray, scenario: Scenario, hint=None) -> EpisodeBeams:
        """The least-slack beams of one path (T+1, M, 2) or of several (E, T+1, M, 2), under the target's
        channels hs (T, N)."""
        paths = positions if positions.ndim == 4 else positions[None]
        Hc = uav_channels(paths[:, :-1], scenario)
        return fit_episode_beams(Hc, np.broadcast_to(hs, (len(paths),) + hs.shape), scenario, hint=hint)

    @staticmethod
    def _collision_free(positions: np.ndarray, target: np.ndarray, scenario: Scenario) -> bool:
        s = scenario
        return not np.any(collision_violations(positions, s.uav_altitude, target, s.d_min))

    @classmethod
    def _score(
        cls, positions: np.ndarray, W: np.ndarray, target: np.ndarray, hs: np.ndarray, scenario: Scenario
    ) -> tuple[bool, bool, float]:
        """The episode objective, ordered: (collision-free, sensing requirement met, sum-rate)."""
        s = scenario
        snr = sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin)
        met = bool(sensing_met(snr, s.snr_min_lin, s.sensing_constraint))
        rate = float(np.sum(sum_rate(uav_channels(positions[:-1], s), W, s.noise_uav_w)))
        return cls._collision_free(positions, target, s), met, rate
