"""The safety layer (methods.md §9): headings that keep D_min between the UAVs, chosen before they move.

The layer carries a *plan*: a joint completion of every mission from the current slot to T, its moves and the
positions they lead to, under the straight-flight rule. A plan is *safe* when every pair of UAVs stays at least
D_min apart along it; then a collision-free completion exists. Each slot, given the proposed headings, the layer

1. keeps the proposal where flying straight home after it keeps every pair apart, and that straight flight
   becomes the plan;
2. otherwise chooses the UAVs' moves one after the other, in index order: UAV m takes, among its proposal, 16
   headings evenly spaced from it and its straight move, each followed by the straight flight home, its next
   move in the plan, followed by the rest of the plan, and its proposal followed by the plan's later moves (flown
   from where the proposal leads), the one nearest its proposal such that the UAVs already decided, UAV m, and
   the UAVs after it following the plan keep every pair apart. The last keeps a proposal a little off the plan
   where its straight completion would not keep apart: proposals 0.02 rad off the plan's moves on the 16 `quick`
   eval episodes lost 52 of their 2434 free moves, 186 without it. Following the plan is always
   such a choice, so from a safe plan the layer always finds a move, and the plan it leaves (the chosen
   completions) is safe again: every pair stays apart to the end, the UAVs that the rule has taken over and
   that can no longer turn included, where a check of the next slot alone lets two such UAVs meet;
3. where the plan itself is not safe (none was found, below), keeps the proposal if the plan searched from where
   it leads is safe (so the search from the next state may succeed where the one from this state failed), and
   otherwise makes the same choice by the fewest pairs closer than D_min at the next slot, then the least
   intrusion (D_min − d, metres, summed over the pairs closer than D_min in every slot of the completions), then
   the nearest, and says that the next state is not safe. The intrusion, unlike a count of lost separations,
   falls with every turn that opens a gap, so the UAVs are steered apart while they can still turn. On the base
   scenario the search finds a safe plan from the start of every train, val and eval episode of seeds 0 and 1,
   so this step never runs there.

The plan at an episode's start, and wherever the layer holds none that is safe, is the straight flight home if
that keeps every pair apart, else the result of a search (``search_plan``): each UAV chooses among its straight
flight, *detours* (straight for i slots, then one heading for j slots, then straight home) and *holds* (straight
for i slots, then two opposite headings in turn for 2j slots, which waits near one point, then straight home),
by coordinate descent on the intrusion against the others' choices. On the base scenario the straight flights
from the start lose D_min in most episodes (12 of the 16 `quick` eval episodes). Steered from there by the
intrusion of straight completions alone, one slot at a time (the layer before it had plans), a UAV whose
destination lies on another's path sometimes reached it before the other had passed: 4 of 128 flights with
random headings over those 16 episodes collided, and none does from the searched plans (``test_safety``). The
search found a safe plan for every start tried: 86 of 128 val episodes of `default` (seed 2) need one, and
25 to 55 of 64 eval episodes at M = 3, 5 and T = 50.

It reads only the UAVs' current positions and destinations, which every causal method sees, and its own plan,
made from earlier positions; the target's future is unknown, so it keeps the UAVs apart from each other only, as
methods.md §9 asks. Missions stay reachable: the rule applies along every plan, a UAV that the rule leaves free
is at most T − t − 2 slots from home, and one move adds at most one slot. Positions in metres, headings in
radians, batch axes first; numpy only (the torch rollout calls it on detached values: a heading the layer
replaces carries no gradient, as one the rule overrides carries none).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from lscbench.model.constraints import uav_pair_violations
from lscbench.model.mobility import (
    must_fly_straight, next_positions, straight_flight_path, straight_heading, wrap_angle,
)
from lscbench.model.scenario import Scenario

SPACED_HEADINGS = 16
"""Headings a UAV may take instead of its proposal: evenly spaced from it, the proposal itself the first."""
DETOUR_HEADINGS = 8
"""Headings of the search's detours and holds, evenly spaced from 0."""
LONGEST_DETOUR = 4
"""The longest detour of the search, in slots (its longest hold lasts twice as long)."""
DETOUR_START_STRIDE = 2
"""The search's detours and holds start every this many slots."""
DESCENT_SWEEPS = 4
"""Sweeps of the search's coordinate descent over the UAVs."""
SEARCH_CACHE_SIZE = 4096
"""Searched plans remembered (by slot and positions): a learner starts every rollout at one of its train
episodes, whose first plan is then searched once."""


@dataclass(frozen=True)
class Completion:
    """A joint completion of B episodes from slot t: K = T − t moves of M UAVs, under the straight-flight rule."""

    headings: np.ndarray
    """(B, K, M) rad: each move's heading (unused where the UAV flies straight)."""
    straight: np.ndarray
    """(B, K, M) bool: the moves that fly straight home."""
    path: np.ndarray
    """(B, K+1, M, 2) m: the positions at slots t … T that the moves lead to."""
    safe: np.ndarray
    """(B,) bool: whether every pair of UAVs stays at least D_min apart along the path."""

    def rows(self, index) -> Completion:
        """The plans of the episodes at ``index``."""
        return Completion(self.headings[index], self.straight[index], self.path[index], self.safe[index])

    def with_rows(self, index, other: Completion) -> Completion:
        """A copy whose episodes at ``index`` have ``other``'s plans, one row of ``other`` per index."""
        parts = {f.name: getattr(self, f.name).copy() for f in dataclasses.fields(self)}
        for name, array in parts.items():
            array[index] = getattr(other, name)
        return Completion(**parts)


@dataclass(frozen=True)
class SafeMove:
    """The layer's answer for B episodes of M UAVs."""

    headings: np.ndarray
    """(B, M) rad: the headings to fly (the proposal where it is kept)."""
    straight: np.ndarray
    """(B, M) bool: the UAVs that fly straight home, the rule's and the layer's."""
    changed: np.ndarray
    """(B, M) bool: the UAVs whose proposed move the layer replaced."""
    plan: Completion
    """The plan from slot t+1, to be handed to the layer's next call."""

    @property
    def safe(self) -> np.ndarray:
        """(B,) bool: whether the plan from the next state is safe (False only where the layer had none)."""
        return self.plan.safe


def keeps_apart(path: np.ndarray, d_min: float) -> np.ndarray:
    """Whether every pair of UAVs is at least D_min apart at every slot of path (..., K+1, M, 2): → bool (...)."""
    return np.sum(uav_pair_violations(path, d_min), axis=-1) == 0


def straight_plan(u: np.ndarray, u_end: np.ndarray, moves: int, scenario: Scenario) -> Completion:
    """Every UAV flies straight home from u (B, M, 2) for ``moves`` slots."""
    path = straight_flight_path(u, np.broadcast_to(u_end, u.shape), moves, scenario.uav_speed)
    shape = (u.shape[0], moves, u.shape[1])
    return Completion(np.zeros(shape), np.ones(shape, dtype=bool), path, keeps_apart(path, scenario.d_min))


def start_plan(u: np.ndarray, u_end: np.ndarray, t: int, scenario: Scenario) -> Completion:
    """The layer's plan from u (B, M, 2) at slot t when it holds none: the straight flights where they keep
    every pair apart, the search's plan elsewhere."""
    plan = straight_plan(u, u_end, scenario.n_slots - t, scenario)
    for b in np.flatnonzero(~plan.safe):
        plan = plan.with_rows([b], _cached_search(u[b], u_end[b], t, scenario))
    return plan


def safe_headings(u: np.ndarray, u_end: np.ndarray, proposal: np.ndarray, rule_straight: np.ndarray, t: int,
                  scenario: Scenario, plan: Completion | None = None) -> SafeMove:
    """The layer's moves at slot t: u, u_end (B, M, 2) m; proposal (B, M) rad; rule_straight (B, M) bool, the
    UAVs that the straight-flight rule (or the method) already flies straight, which the layer leaves so;
    ``plan``, the one the layer's call at slot t − 1 returned (None at the start: it is made from u)."""
    s = scenario
    left = s.n_slots - t - 1
    if plan is None or not plan.safe.all():
        plan = _replan(u, u_end, t, s, plan)
    proposal = np.asarray(proposal, dtype=float)
    headings, straight = proposal.copy(), np.asarray(rule_straight, dtype=bool).copy()
    nxt = next_positions(u, u_end, headings, straight, s.uav_speed)
    kept = straight_plan(nxt, u_end, left, s)
    rows = np.flatnonzero(~kept.safe)
    if left > 0 and not plan.safe[rows].all():
        # Holding no safe plan, the layer could only steer by intrusion; a plan searched from where the proposal
        # leads, if safe, keeps the proposal instead (its search may find one there where it found none from u).
        # Their straight completions are known to fail, so only the search is run, and not remembered: these
        # positions seldom recur, and would push out the searches of the episodes' starts.
        doubtful = rows[~plan.safe[rows]]
        found = search_plan(nxt[doubtful], u_end[doubtful], t + 1, s)
        kept = kept.with_rows(doubtful[found.safe], found.rows(found.safe))
        rows = np.flatnonzero(~kept.safe)
    changed = np.zeros(proposal.shape, dtype=bool)
    if len(rows):
        h, st, ch, chosen = _choose_one_by_one(u[rows], u_end[rows], proposal[rows], straight[rows],
                                              plan.rows(rows), left, s)
        headings[rows], straight[rows], changed[rows] = h, st, ch
        kept = kept.with_rows(rows, chosen)
    return SafeMove(headings, straight, changed, kept)


def _replan(u, u_end, t: int, scenario: Scenario, plan: Completion | None) -> Completion:
    """``plan`` with its rows that are not safe (all rows where it is None) made again from u."""
    if plan is None:
        return start_plan(u, u_end, t, scenario)
    rows = np.flatnonzero(~plan.safe)
    return plan.with_rows(rows, start_plan(u[rows], u_end[rows], t, scenario))


@functools.cache
def _detour_schedules(moves: int) -> tuple[np.ndarray, np.ndarray]:
    """The search's options over ``moves`` slots: straight (O, K) bool and headings (O, K) rad, the straight
    flight first, then detours and holds by their length j, start slot i and heading."""
    straight, headings = [np.ones(moves, dtype=bool)], [np.zeros(moves)]
    directions = 2 * np.pi * np.arange(DETOUR_HEADINGS) / DETOUR_HEADINGS
    for j in range(1, LONGEST_DETOUR + 1):
        for i in range(0, moves - 1, DETOUR_START_STRIDE):
            for theta in directions:
                for turns in ((theta,) * j, (theta, theta + np.pi) * j):  # a detour, then a hold
                    flags, angles = np.ones(moves, dtype=bool), np.zeros(moves)
                    span = slice(i, min(i + len(turns), moves))
                    flags[span] = False
                    angles[span] = np.asarray(turns)[: span.stop - span.start]
                    straight.append(flags)
                    headings.append(angles)
    return np.array(straight), np.array(headings)


def _cached_search(u: np.ndarray, u_end: np.ndarray, t: int, scenario: Scenario) -> Completion:
    """``search_plan`` for one episode, u, u_end (M, 2), remembered by the slot and positions (a learner's
    rollouts start from its train episodes again and again); the scenario's hash names the physics."""
    key = (scenario.content_hash(), t, u.tobytes(), u_end.tobytes())
    plan = _SEARCHED.get(key)
    if plan is None:
        plan = search_plan(u[None], u_end[None], t, scenario)
        if len(_SEARCHED) >= SEARCH_CACHE_SIZE:
            _SEARCHED.pop(next(iter(_SEARCHED)))
        _SEARCHED[key] = plan
    return plan


_SEARCHED: dict[tuple, Completion] = {}


def search_plan(u: np.ndarray, u_end: np.ndarray, t: int, scenario: Scenario) -> Completion:
    """A plan from u, u_end (b, M, 2) at slot t by the search of the module docstring: the UAVs choose in turn,
    starting from the straight flights, each the option with the least intrusion against the others' choices
    (the first such option: the straight flight, then the shortest detours), until every pair keeps apart or
    ``DESCENT_SWEEPS`` sweeps are done. Each choice lowers the total intrusion or keeps it, so the plan is never
    worse than the straight flights. A UAV's options are flown (under the rule) only once it has to choose."""
    s = scenario
    moves = s.n_slots - t
    m_count = u.shape[1]
    flags, angles = _detour_schedules(moves)
    choice = np.zeros(u.shape[:2], dtype=int)
    chosen = np.moveaxis(straight_flight_path(u, u_end, moves, s.uav_speed), 1, 2)  # (b, M, K+1, 2)
    flown: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    limit = s.d_min**2
    for m in np.tile(np.arange(m_count), DESCENT_SWEEPS):
        others = np.delete(chosen, m, axis=1)  # (b, M−1, K+1, 2)
        # Only the episodes where this UAV's choice comes closer than D_min to another's choose again.
        rows = np.flatnonzero(np.any(np.sum((chosen[:, m, None] - others) ** 2, axis=-1) < limit, axis=(1, 2)))
        if len(rows) == 0:
            if keeps_apart(np.moveaxis(chosen, 1, 2), s.d_min).all():
                break
            continue
        if m not in flown:
            flown[m] = _fly_options(u[:, m], u_end[:, m], t, flags, angles, s)
        options = flown[m][0]
        squared = np.sum((options[rows, :, None] - others[rows, None]) ** 2, axis=-1)  # (r, O, M−1, K+1)
        intrusion = np.sum(s.d_min - np.sqrt(np.minimum(squared, limit)), axis=(2, 3))
        choice[rows, m] = np.argmin(intrusion, axis=-1)
        chosen[rows, m] = options[rows, choice[rows, m]]
    chosen_straight = np.ones(choice.shape + (moves,), dtype=bool)  # (b, M, K): the straight flight, option 0
    for m, (_, straight) in flown.items():
        chosen_straight[:, m] = straight[np.arange(len(u)), choice[:, m]]
    chosen_headings = np.where(chosen_straight, 0.0, angles[choice])
    path = np.moveaxis(chosen, 1, 2)
    return Completion(np.moveaxis(chosen_headings, 1, 2), np.moveaxis(chosen_straight, 1, 2), path,
                keeps_apart(path, s.d_min))


def _fly_options(u, u_end, t: int, flags, angles, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """One UAV's O options of the search, from u, u_end (b, 2) at slot t, with the straight-flight rule applied
    along each: → positions (b, O, K+1, 2) m at slots t … T and straight (b, O, K) bool, the moves flown."""
    end = np.broadcast_to(u_end[:, None], (len(u), len(flags), 2))
    path, straight = _fly_under_rule(np.broadcast_to(u[:, None], end.shape), end, t, flags.T, angles.T, scenario)
    return np.stack(path, axis=2), np.stack(straight, axis=-1)


def _fly_under_rule(position, u_end, t: int, flags, angles, scenario: Scenario) -> tuple[list, list]:
    """Fly from ``position`` (..., 2) m at slot t the moves k = 0, 1, …: straight where ``flags[k]`` or the rule
    says so, else heading ``angles[k]`` rad (each broadcastable to position[..., 0]). → the positions at slots
    t … t+K and the straight flags of the K moves flown, as lists for the caller to stack."""
    s = scenario
    path, straight = [position], []
    for k, (flag, angle) in enumerate(zip(flags, angles)):
        fly_straight = flag | must_fly_straight(position, u_end, t + k, s.n_slots, s.uav_speed)
        position = next_positions(position, u_end, angle, fly_straight, s.uav_speed)
        path.append(position)
        straight.append(fly_straight)
    return path, straight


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
    nxt = next_positions(u[:, :, None], u_end[:, :, None], headings, straight, s.uav_speed)  # (b, M, C, 2)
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


def _proposal_then_plan(u, u_end, proposal, plan: Completion, left: int, scenario: Scenario):
    """Every UAV's proposed move, then its plan's moves from slot t+2 on, flown under the rule from where the
    proposal leads: u, u_end (b, M, 2) m, proposal (b, M) rad → positions (b, K+1, M, 2) m at slots t+1 … T and
    straight (b, K, M) bool, the later moves flown straight. A proposal a little off the plan's move then keeps
    a completion near the plan's, where its straight completion may not keep apart."""
    s = scenario
    position = next_positions(u, u_end, proposal, np.zeros(proposal.shape, dtype=bool), s.uav_speed)
    path, straight = _fly_under_rule(position, u_end, s.n_slots - left, np.moveaxis(plan.straight[:, 1:], 1, 0),
                                     np.moveaxis(plan.headings[:, 1:], 1, 0), s)
    return np.stack(path, axis=1), (np.stack(straight, axis=1) if straight else plan.straight[:, 1:].copy())


def _choose_one_by_one(u, u_end, proposal, forced, plan: Completion, left: int, scenario: Scenario):
    """Steps 2 and 3 of the module docstring for b episodes, from their plan at slot t: → headings, straight,
    changed (b, M) and the plan from slot t+1."""
    s = scenario
    b, m_count = proposal.shape
    cand_heading, cand_straight, completions = _candidate_completions(u, u_end, proposal, left, s)
    home = cand_heading[..., -1]
    # The plan's next move is the second to last candidate, its rest the completion.
    cand_heading = np.concatenate([cand_heading, np.where(plan.straight[:, 0], home, plan.headings[:, 0])[..., None]],
                                  axis=-1)
    cand_straight = np.concatenate([cand_straight, plan.straight[:, 0, :, None]], axis=-1)
    # After it, the proposal followed by the plan's later moves, flown from where the proposal leads.
    resumed, resumed_straight = _proposal_then_plan(u, u_end, proposal, plan, left, s)
    cand_heading = np.concatenate([cand_heading, proposal[..., None]], axis=-1)
    cand_straight = np.concatenate([cand_straight, np.zeros(proposal.shape + (1,), dtype=bool)], axis=-1)
    completions = np.concatenate([np.moveaxis(completions, 1, -2), plan.path[:, 1:, None], resumed[:, :, None]],
                                 axis=2)  # (b, K+1, C, M, 2)
    follow = cand_heading.shape[-1] - 2
    resume = follow + 1
    headings, straight = proposal.copy(), plan.straight[:, 0].copy()  # the UAVs not yet decided follow the plan
    chosen = plan.path[:, 1:].copy()  # (b, K+1, M, 2)
    following = np.ones(forced.shape, dtype=bool)
    resuming = np.zeros(forced.shape, dtype=bool)
    changed = np.zeros(forced.shape, dtype=bool)
    pick = np.arange(b)
    for m in range(m_count):
        if forced[:, m].all():  # flown straight in every episode: one move, nothing to choose
            straight[:, m], following[:, m] = True, False
            chosen[:, :, m] = completions[:, :, follow - 1, m]  # the plan's own move where the rule forces it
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
        following[:, m] = best == follow
        resuming[:, m] = best == resume
        # Candidates 0 and ``resume`` are the proposal itself; the plan's next move, a candidate of its own, is the
        # proposal's move to the bit where the proposal is that heading, and then it replaces nothing (and in the
        # torch rollout the policy's heading keeps its gradient).
        own = (best == 0) | (best == resume) | ((headings[:, m] == proposal[:, m]) & ~straight[:, m])
        changed[:, m] = ~own & ~forced[:, m]
    rest_straight = np.where(following[:, None], plan.straight[:, 1:],
                             np.where(resuming[:, None], resumed_straight, True))
    rest_headings = np.where(following[:, None] | resuming[:, None], plan.headings[:, 1:], 0.0)
    after = Completion(rest_headings, rest_straight, chosen, keeps_apart(chosen, s.d_min))
    return np.where(straight, home, headings), straight, changed, after
