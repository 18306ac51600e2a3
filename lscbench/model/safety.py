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


def _candidate_losses(u, u_end, headings, straight, m: int, cand_heading, cand_straight, left: int,
                      scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """For the b × C joint moves in which UAV m takes candidate c and the others their ``headings``/``straight``:
    → now (b, C), the pairs closer than D_min at the next slot (``separations_lost``'s first count), and
    intrusion (b, C) m, D_min − d summed over UAV m's pairs closer than D_min in every slot of the straight
    completion (the other pairs add the same to every candidate, so they are left out).

    The others' moves and straight completions do not depend on UAV m's candidate, so they are flown once, and
    only UAV m's C completions are: the same per-UAV arithmetic as flying all M UAVs for every candidate (M times
    the work), pair by pair.
    """
    s = scenario
    limit = s.d_min**2
    rest = [k for k in range(u.shape[-2]) if k != m]
    nxt, _ = move_uavs(u[:, rest], u_end[:, rest], headings[:, rest], straight[:, rest], s.uav_speed)
    others = straight_flight_path(nxt, u_end[:, rest], left, s.uav_speed)  # (b, K+1, M−1, 2)
    apart = uav_pair_violations(others, s.d_min)  # (b, K+1): the pairs without UAV m
    # UAV m's candidates stand in the axis of the UAVs: (b, C, 2) next positions, (b, K+1, C, 2) completions.
    mine, _ = move_uavs(u[:, None, m], u_end[:, None, m], cand_heading, cand_straight, s.uav_speed)
    mine = straight_flight_path(mine, np.broadcast_to(u_end[:, None, m], mine.shape), left, s.uav_speed)
    gap = mine[..., None, :] - others[:, :, None]  # (b, K+1, C, M−1, 2)
    squared = np.sum(gap[:, 0] ** 2, axis=-1)  # (b, C, M−1) at the next slot
    now = apart[:, :1] + np.sum(squared < limit, axis=-1)
    intrusion = s.d_min - np.sqrt(np.minimum(np.sum(gap**2, axis=-1), limit))  # (b, K+1, C, M−1), 0 where apart
    return now, np.sum(intrusion, axis=(1, 3))


def _choose_one_by_one(u, u_end, proposal, forced, left: int, scenario: Scenario):
    """Step 2 and 3 of the module docstring for b episodes: → headings, straight, changed (b, M), safe (b,)."""
    s = scenario
    b, m_count = proposal.shape
    offsets = 2 * np.pi * np.arange(SPACED_HEADINGS) / SPACED_HEADINGS
    home = straight_heading(u, u_end)  # (b, M)
    headings, straight = proposal.copy(), np.ones_like(forced)  # the UAVs not yet decided fly straight
    changed = np.zeros(forced.shape, dtype=bool)
    for m in range(m_count):
        if forced[:, m].all():  # the rule flies this UAV straight in every episode: one move, nothing to choose
            continue
        # Candidates (b, C): the spaced headings (the proposal first), then the straight move.
        cand_heading = np.concatenate([proposal[:, m : m + 1] + offsets, home[:, m : m + 1]], axis=-1)
        cand_straight = np.zeros(cand_heading.shape, dtype=bool)
        cand_straight[:, -1] = True
        now, intrusion = _candidate_losses(u, u_end, headings, straight, m, cand_heading, cand_straight, left, s)
        change = np.abs(wrap_angle(cand_heading - proposal[:, m : m + 1]))
        change = np.where(cand_straight, np.where(forced[:, m : m + 1], 0.0, change), change)
        allowed = ~forced[:, m : m + 1] | cand_straight  # a UAV the rule flies straight has one move
        # Lexicographic: fewest pairs lost at the next slot, then the least intrusion, then the least turn.
        now = np.where(allowed, now, np.iinfo(now.dtype).max)
        best = np.lexsort((change, intrusion, now), axis=-1)[:, 0]
        pick = np.arange(b)
        headings[:, m] = cand_heading[pick, best]
        straight[:, m] = cand_straight[pick, best]
        changed[:, m] = (best != 0) & ~forced[:, m]  # candidate 0 is the proposal itself
    nxt, _ = move_uavs(u, u_end, headings, straight, s.uav_speed)
    return np.where(straight, home, headings), straight, changed, separations_lost(nxt, u_end, left, s)[1] == 0
