"""The safety layer (methods.md §9): headings that keep D_min between the UAVs, chosen before they move.

A joint position of the UAVs at slot t is *safe* when flying every UAV straight home from it, the move of the
straight-flight rule, keeps every pair of UAVs at least D_min apart in every slot up to T. From a safe state a
collision-free completion of every mission exists, and flying straight keeps the state safe (the next state's
straight completion is the tail of this one). So a layer that moves only to safe states keeps every pair apart
to the end, the UAVs that the rule has taken over and that can no longer turn included, where a check of the
next slot alone lets two such UAVs meet.

Each slot, given the proposed headings, the layer

1. keeps the proposal where it leads to a safe state;
2. otherwise chooses the UAVs' moves one after the other, in index order: UAV m takes, among its proposal, 16
   headings evenly spaced from it and its straight move, the one nearest its proposal such that the UAVs already
   decided, UAV m, and the UAVs after it flying straight lead to a safe state. From a safe state the straight
   move is always such a choice, so the layer always finds one, and it changes only UAVs that must change (the
   least total change is a search over 18^M joint moves; the greedy is its one-UAV-at-a-time approximation);
3. where no choice is safe (straight flights from the start that cross: the state was never safe), takes the one
   with the fewest pairs closer than D_min at the next slot, then the least intrusion (D_min − d, metres, summed
   over the pairs closer than D_min in every slot of the straight completion), then the nearest, and says that
   the state is not safe. The intrusion, unlike a count of lost separations, falls with every turn that opens a
   gap, so the UAVs are steered back to a safe state while they can still turn; on the 16 eval episodes of
   `default` replayed through the layer along the learners' flights, the count left 13 of 224 episodes colliding
   and the intrusion 2.

The completions fly straight home at once, so the layer cannot make a UAV wait: where a UAV's destination lies
on the path of another that the rule already flies straight, every completion parks the first at home before the
second passes, and no choice of one move separates them (a family of completions that loiter before flying home
would).

It reads only the UAVs' current positions and destinations, which every causal method sees; the target's future
is unknown, so it keeps the UAVs apart from each other only, as methods.md §9 asks. Missions stay reachable: a
UAV that the rule leaves free is at most T − t − 2 slots from home, and one move adds at most one slot.
Positions in metres, headings in radians, batch axes first; numpy only (the torch rollout calls it on detached
values: a heading the layer replaces carries no gradient, as one the rule overrides carries none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lscbench.model.constraints import uav_pair_violations
from lscbench.model.mobility import move_uavs, straight_flight_path, straight_heading, wrap_angle
from lscbench.model.scenario import Scenario

SPACED_HEADINGS = 16
"""Headings a UAV may take instead of its proposal: evenly spaced from it, the proposal itself the first."""


@dataclass(frozen=True)
class SafeMove:
    """The layer's answer for B episodes of M UAVs."""

    headings: np.ndarray
    """(B, M) rad: the headings to fly (the proposal where it is kept)."""
    straight: np.ndarray
    """(B, M) bool: the UAVs that fly straight home, the rule's and the layer's."""
    changed: np.ndarray
    """(B, M) bool: the UAVs whose proposed move the layer replaced."""
    safe: np.ndarray
    """(B,) bool: whether the next state is safe (False only where no candidate was)."""


def separations_lost(u_next: np.ndarray, u_end: np.ndarray, moves_left: int, scenario: Scenario
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Pairs closer than D_min at u(t+1), and summed over u(t+1) … u(T) when every UAV flies straight home
    from u(t+1) for the ``moves_left`` = T − t − 1 moves after it: u_next (..., M, 2), u_end broadcastable →
    int (...), int (...)."""
    s = scenario
    path = straight_flight_path(u_next, np.broadcast_to(u_end, u_next.shape), moves_left, s.uav_speed)
    lost = uav_pair_violations(path, s.d_min)  # (..., moves_left + 1)
    return lost[..., 0], np.sum(lost, axis=-1)


def safe_headings(u: np.ndarray, u_end: np.ndarray, proposal: np.ndarray, rule_straight: np.ndarray, t: int,
                  scenario: Scenario) -> SafeMove:
    """The layer's moves at slot t: u, u_end (B, M, 2) m; proposal (B, M) rad; rule_straight (B, M) bool, the
    UAVs that the straight-flight rule (or the method) already flies straight, which the layer leaves so."""
    s = scenario
    left = s.n_slots - t - 1
    proposal = np.asarray(proposal, dtype=float)
    headings, straight = proposal.copy(), np.asarray(rule_straight, dtype=bool).copy()
    nxt, _ = move_uavs(u, u_end, headings, straight, s.uav_speed)
    _, lost = separations_lost(nxt, u_end, left, s)
    safe = lost == 0
    rows = np.flatnonzero(~safe)
    changed = np.zeros(proposal.shape, dtype=bool)
    if len(rows):
        h, st, ch, ok = _choose_one_by_one(u[rows], u_end[rows], proposal[rows], straight[rows], left, s)
        headings[rows], straight[rows], changed[rows], safe[rows] = h, st, ch, ok
    return SafeMove(headings, straight, changed, safe)


def _candidate_completions(u, u_end, proposal, left: int, scenario: Scenario):
    """Every UAV's candidate moves and their straight completions: u, u_end (b, M, 2) m, proposal (b, M) rad →
    headings (b, M, C) rad, straight (b, M, C) bool and positions (b, M, K+1, C, 2) m at slots t+1 … T, for the
    C = 17 candidates: the spaced headings (the proposal first), then the straight move (the last).

    A UAV's candidates do not depend on the other UAVs' choices, so all are flown in one batch: per slot two
    straight flights of the whole batch, where flying the others again for every UAV took 2M + 2 of them.
    Elementwise arithmetic, so each completion is the one flying that UAV alone gives, to the bit.
    """
    s = scenario
    offsets = 2 * np.pi * np.arange(SPACED_HEADINGS) / SPACED_HEADINGS
    home = straight_heading(u, u_end)  # (b, M)
    headings = np.concatenate([proposal[..., None] + offsets, home[..., None]], axis=-1)
    straight = np.zeros(headings.shape, dtype=bool)
    straight[..., -1] = True
    nxt, _ = move_uavs(u[:, :, None], u_end[:, :, None], headings, straight, s.uav_speed)  # (b, M, C, 2)
    completions = straight_flight_path(nxt, np.broadcast_to(u_end[:, :, None], nxt.shape), left, s.uav_speed)
    return headings, straight, completions


def _candidate_losses(mine, others, d_min: float) -> tuple[np.ndarray, np.ndarray]:
    """One UAV's C candidate completions mine (b, K+1, C, 2) against the others' chosen ones (b, K+1, M−1, 2),
    positions at slots t+1 … T: → now (b, C), the pairs closer than D_min at the next slot, all pairs counted,
    and intrusion (b, C) m, D_min − d summed over this UAV's pairs closer than D_min in every slot (the other
    pairs add the same to every candidate, so they are left out)."""
    limit = d_min**2
    apart = uav_pair_violations(others[:, 0], d_min)  # (b,): the pairs without this UAV, at the next slot
    squared = np.sum((mine[..., None, :] - others[:, :, None]) ** 2, axis=-1)  # (b, K+1, C, M−1)
    now = apart[:, None] + np.sum(squared[:, 0] < limit, axis=-1)
    intrusion = d_min - np.sqrt(np.minimum(squared, limit))  # 0 where apart
    return now, np.sum(intrusion, axis=(1, 3))


def _choose_one_by_one(u, u_end, proposal, forced, left: int, scenario: Scenario):
    """Step 2 and 3 of the module docstring for b episodes: → headings, straight, changed (b, M), safe (b,)."""
    s = scenario
    b, m_count = proposal.shape
    cand_heading, cand_straight, completions = _candidate_completions(u, u_end, proposal, left, s)
    completions = np.moveaxis(completions, 1, -2)  # (b, K+1, C, M, 2)
    home = cand_heading[..., -1]
    headings, straight = proposal.copy(), np.ones_like(forced)  # the UAVs not yet decided fly straight
    chosen = completions[:, :, -1].copy()  # (b, K+1, M, 2): every UAV's straight completion
    changed = np.zeros(forced.shape, dtype=bool)
    pick = np.arange(b)
    for m in range(m_count):
        if forced[:, m].all():  # the rule flies this UAV straight in every episode: one move, nothing to choose
            continue
        rest = [k for k in range(m_count) if k != m]
        now, intrusion = _candidate_losses(completions[..., m, :], chosen[:, :, rest], s.d_min)
        change = np.abs(wrap_angle(cand_heading[:, m] - proposal[:, m : m + 1]))
        change = np.where(cand_straight[:, m], np.where(forced[:, m : m + 1], 0.0, change), change)
        allowed = ~forced[:, m : m + 1] | cand_straight[:, m]  # a UAV the rule flies straight has one move
        # Lexicographic: fewest pairs lost at the next slot, then the least intrusion, then the least turn.
        now = np.where(allowed, now, np.iinfo(now.dtype).max)
        best = np.lexsort((change, intrusion, now), axis=-1)[:, 0]
        headings[:, m] = cand_heading[pick, m, best]
        straight[:, m] = cand_straight[pick, m, best]
        chosen[:, :, m] = completions[pick, :, best, m]
        changed[:, m] = (best != 0) & ~forced[:, m]  # candidate 0 is the proposal itself
    safe = np.sum(uav_pair_violations(chosen, s.d_min), axis=-1) == 0
    return np.where(straight, home, headings), straight, changed, safe
