"""The episode-exact λ of the average sensing requirement (methods.md §3), searched on the fast engine for many
episodes at once.

λ is the multiplier of the constraint mean_t SNR(t) ≥ Γ_min, so the smallest λ that meets it gives the most rate.
Per episode the search tries λ = 0 (the requirement may be free), or a given hint, then brackets by a factor,
then bisects the bracket geometrically until the average SNR lands in [Γ_min, (1 + slack) Γ_min] or the bracket
is within ``bracket_ratio``. Every round runs the engine once on the slots of all episodes still searching.
The average SNR jumps where a slot's solution switches (a UAV's beam turns on or off), so λ alone cannot always hit
the band; the bracket's two solutions are then blended in covariance, (1−θ) R_below + θ R_above per slot, with
the θ at which the average SNR, linear in the covariances, is just above Γ_min; the blend is feasible because
the covariances' feasible set is convex, and the rank-one recovery keeps every SINR and SNR of the blend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lscbench.model.scenario import Scenario
from lscbench.model.signal import max_sensing_snr, sensing_snr, sum_rate
from solvers.beams import beam_covariances, recover_beams
from solvers.engine import solve_slots


@dataclass
class EpisodeBeams:
    """Beams of E episodes: λ (E,), W (E, T, N, M+N) in watts, per-slot rate (E, T) bps/Hz and SNR (E, T), and
    each episode's regime: ``free`` (λ = 0 meets it), ``binding`` (searched), ``infeasible`` (no beam meets it),
    ``unreached`` (λ beyond the cap still misses it) or ``fixed`` (λ given, no search)."""

    lam: np.ndarray
    W: np.ndarray
    rate: np.ndarray
    snr: np.ndarray
    regime: np.ndarray

    @property
    def avg_snr(self) -> np.ndarray:
        return np.mean(self.snr, axis=-1)

    def select(self, rows) -> EpisodeBeams:
        return EpisodeBeams(self.lam[rows], self.W[rows], self.rate[rows], self.snr[rows], self.regime[rows])


def beamform(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, lam, snr_target: float | None = None,
             regime: str = "fixed") -> EpisodeBeams:
    """The engine on every slot of E episodes: Hc (E, T, N, M), hs (E, T, N), λ scalar or (E,)."""
    E, T = Hc.shape[:2]
    lam = np.broadcast_to(np.asarray(lam, dtype=float), (E,))
    result = solve_slots(Hc.reshape((E * T,) + Hc.shape[2:]), hs.reshape(E * T, -1), scenario,
                         lam=np.repeat(lam, T), snr_target=snr_target)
    return EpisodeBeams(lam.copy(), result.W.reshape((E, T) + result.W.shape[1:]), result.rate.reshape(E, T),
                        result.snr.reshape(E, T), np.full(E, regime, dtype=object))


def least_slack_lambdas(
    Hc: np.ndarray,
    hs: np.ndarray,
    scenario: Scenario,
    hint: np.ndarray | None = None,
    rel_slack: float = 0.01,
    bracket_ratio: float = 1.25,
    max_rounds: int = 24,
    lam_cap: float = 1e6,
) -> EpisodeBeams:
    """For each of E episodes (Hc (E, T, N, M), hs (E, T, N)), the beams at the least-slack λ.

    ``hint`` (E,) starts each search at a neighbouring problem's λ and brackets by 1.5 instead of 4.
    """
    s = scenario
    goal = s.snr_min_lin
    E = Hc.shape[0]
    factor = 4.0 if hint is None else 1.5
    lam = np.zeros(E) if hint is None else np.asarray(hint, dtype=float).copy()
    first = np.where(lam > 0, lam, 1.0)

    feasible = np.mean(max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin), axis=-1) >= goal
    out = beamform(Hc, hs, s, np.where(feasible, lam, 0.0))
    out.regime[:] = np.where(feasible, "binding", "infeasible")
    below = {}  # episode → (λ, its beams) with avg SNR < Γ_min
    above = {}  # episode → (λ, its beams) with avg SNR ≥ Γ_min
    searching = list(np.flatnonzero(feasible))
    current = {i: out.select([i]) for i in searching}
    for _ in range(max_rounds):
        next_lam = {}
        for i in searching:
            trial = current[i]
            if trial.avg_snr[0] >= goal:
                above[i] = trial
                if trial.lam[0] == 0.0:
                    trial.regime[:] = "free"
                    continue
                if goal * (1 + rel_slack) >= trial.avg_snr[0] or (i in below and _narrow(below[i], trial,
                                                                                      bracket_ratio)):
                    continue
            else:
                below[i] = trial
                if i in above and _narrow(trial, above[i], bracket_ratio):
                    continue
            if i in below and i in above:
                lo, hi = below[i].lam[0], above[i].lam[0]
                next_lam[i] = float(np.sqrt(lo * hi)) if lo > 0 else hi / factor
            elif i in above:
                down = above[i].lam[0] / factor
                next_lam[i] = down if down > 1e-3 * first[i] else 0.0
            else:
                up = below[i].lam[0] * factor if below[i].lam[0] > 0 else first[i]
                if up > lam_cap:
                    below[i].regime[:] = "unreached"
                    continue
                next_lam[i] = up
        if not next_lam:
            break
        rows = list(next_lam)
        trials = beamform(Hc[rows], hs[rows], s, [next_lam[i] for i in rows], regime="binding")
        searching = rows
        current = {i: trials.select([k]) for k, i in enumerate(rows)}

    for i in np.flatnonzero(feasible):
        if i in above and (above[i].regime[0] == "free" or above[i].avg_snr[0] <= goal * (1 + rel_slack)
                           or i not in below):
            chosen = above[i]
        elif i in above:
            chosen = blend(below[i], above[i], Hc[i], hs[i], s, goal * (1 + 0.25 * rel_slack))
        else:
            chosen = below[i]
        _store(out, i, chosen)
    return out


def _narrow(below: EpisodeBeams, above: EpisodeBeams, ratio: float) -> bool:
    return above.lam[0] <= ratio * below.lam[0]


def _store(out: EpisodeBeams, i: int, beams: EpisodeBeams) -> None:
    out.lam[i], out.W[i], out.rate[i], out.snr[i], out.regime[i] = (
        beams.lam[0], beams.W[0], beams.rate[0], beams.snr[0], beams.regime[0])


def blend(below: EpisodeBeams, above: EpisodeBeams, Hc: np.ndarray, hs: np.ndarray, scenario: Scenario,
          goal: float) -> EpisodeBeams:
    """The covariance blend of two one-episode solutions whose average SNR is ``goal``; it keeps λ of
    ``above``. Hc (T, N, M), hs (T, N)."""
    s = scenario
    lo, hi = below.avg_snr[0], above.avg_snr[0]
    theta = float(np.clip((goal - lo) / (hi - lo), 0.0, 1.0)) if hi > lo else 1.0
    R = (1.0 - theta) * beam_covariances(below.W[0], s.n_uavs) + theta * beam_covariances(above.W[0], s.n_uavs)
    W = np.array([recover_beams(R[t] / s.p_max_w, Hc[t], s.p_max_w)[0] for t in range(len(Hc))])
    rate = sum_rate(Hc, W, s.noise_uav_w)
    snr = sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin)
    return EpisodeBeams(above.lam.copy(), W[None], rate[None], snr[None], np.array(["binding"], dtype=object))
