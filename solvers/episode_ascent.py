"""Episode ascent (methods.md §3): the oracle's search over whole flights by exact gradients through the model.

The headings a_m(t) of K starts, (K, T, M), are the variables. They are flown at speed v under the straight-flight
rule (``lscbench.model.mobility``), so every iterate meets its mission and the speed limit by construction, and
Adam maximises Σ_t R(t) through the torch model, with the target's path known.

- **Beams.** Each slot's beams are the engine's at the episode's λ, and they follow the flights: every step
  refines the previous step's beams by a few WMMSE cycles (``solvers.engine.refine_slots``), and every
  ``cold_every`` steps they are solved afresh from the engine's starts. The rate is differentiated at those beams,
  held fixed: beams that maximise the slot objective make its gradient in the positions the gradient at fixed W
  (the envelope theorem), as in ``apg-hybrid``'s training.
- **Collisions** with the other UAVs and with the known target are constraints 1 − d²/(margin·D_min)² ≤ 0 at every
  slot, handled by an augmented Lagrangian: the penalty (1/2μ) Σ [max(0, y + μg)² − y²], the multipliers updated
  y ← max(0, y + μg) every ``dual_every`` steps.
- **Sensing** does not depend on the UAVs' positions, only on the beams: it is priced by λ here, and the caller
  refits each answer's beams to meet it with the least slack.

Each start returns its best collision-free iterate by the tracked rate, or None if no iterate was collision-free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from lscbench.model.channel import uav_channels
from lscbench.model.constraints import closeness, collision_violations
from lscbench.model.mobility import must_fly_straight, next_positions, straight_heading
from lscbench.model.scenario import Scenario
from lscbench.model.signal import sum_rate
from solvers.engine import refine_slots, solve_slots

if TYPE_CHECKING:  # torch loads where the oracle plans, not where the registry imports its settings
    import torch


@dataclass(frozen=True)
class AscentSettings:
    """The ascent's budget and constants. The defaults were chosen on the `quick` eval episodes where learners led
    the oracle before it had the ascent (by up to 28 %): 200 steps with 5 refinement cycles came within 1.2 % of
    300 steps with 10 (800.5 against 809.6 and 622.0 against 615.5 on two episodes) in two thirds of the time."""

    steps: int = 200
    learning_rate: float = 0.05  # rad per step at the start, cosine-annealed to a tenth
    refine_cycles: int = 5
    cold_every: int = 50
    penalty: float = 20.0  # μ
    dual_every: int = 20
    margin: float = 1.02  # the constraint holds the UAVs at 1.02 D_min, so that the checked D_min holds
    perturbed_starts: int = 3
    perturbation_rad: float = 0.5


def heading_starts(uav_start: np.ndarray, uav_end: np.ndarray, gbs_xy, n_slots: int, settings: AscentSettings,
                   rng: np.random.Generator) -> np.ndarray:
    """Starts (K, T, M) rad: the straight flights' headings, the headings towards the GBS (the rule brings the
    UAVs home in time), and ``perturbed_starts`` of the latter with N(0, perturbation²) noise from ``rng``."""
    home = straight_heading(uav_start, uav_end)
    offset = np.asarray(gbs_xy, dtype=float) - uav_start
    to_gbs = np.arctan2(offset[:, 1], offset[:, 0])
    starts = [np.tile(home, (n_slots, 1)), np.tile(to_gbs, (n_slots, 1))]
    starts += [to_gbs + settings.perturbation_rad * rng.standard_normal((n_slots, len(to_gbs)))
               for _ in range(settings.perturbed_starts)]
    return np.stack(starts)


def fly(headings: torch.Tensor, uav_start: torch.Tensor, uav_end: torch.Tensor, scenario: Scenario) -> torch.Tensor:
    """Positions u(0 … T) (K, T+1, M, 2) m of headings (K, T, M) rad flown under the straight-flight rule."""
    import torch

    s = scenario
    u = uav_start.expand(headings.shape[0], -1, -1)
    path = [u]
    for t in range(s.n_slots):
        straight = must_fly_straight(u.detach(), uav_end, t, s.n_slots, s.uav_speed)
        u = next_positions(u, uav_end, headings[:, t], straight, s.uav_speed)
        path.append(u)
    return torch.stack(path, dim=1)


def ascend(scenario: Scenario, uav_start: np.ndarray, uav_end: np.ndarray, target: np.ndarray, hs: np.ndarray,
           lam: float, starts: np.ndarray, settings: AscentSettings = AscentSettings()
           ) -> tuple[list[np.ndarray | None], np.ndarray]:
    """Run the ascent from ``starts`` (K, T, M) rad for one episode: uav_start, uav_end (M, 2) m, the target's
    path (T+1, 3) m and its channels hs (T, N), beams at ``lam``. Returns, per start, its best collision-free
    positions (T+1, M, 2) m or None, and their sum-rates (K,) bps/Hz under the tracked beams (−inf for None).
    The first iterate's beams are the engine's, so a collision-free start scores at least its own flights."""
    import torch

    s, c = scenario, settings
    k, n, m = len(starts), s.n_antennas, s.n_uavs
    u0, u_end, q = (torch.as_tensor(a, dtype=torch.float64) for a in (uav_start, uav_end, target))
    headings = torch.tensor(starts, dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.Adam([headings], lr=c.learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, c.steps, eta_min=c.learning_rate / 10)
    hs_slots = np.tile(hs, (k, 1))
    W, duals = None, None
    best_rate, best = np.full(k, -np.inf), [None] * k
    for step in range(c.steps):
        positions = fly(headings, u0, u_end, s)
        Hc = uav_channels(positions[:, :-1], s)
        Hc_slots = Hc.detach().numpy().reshape(-1, n, m)
        if step % c.cold_every == 0:
            W = solve_slots(Hc_slots, hs_slots, s, lam=lam).W
        else:
            W = refine_slots(Hc_slots, hs_slots, s, W, lam=lam, max_cycles=c.refine_cycles)
        rate = sum_rate(Hc, torch.as_tensor(W.reshape(k, s.n_slots, n, -1)), s.noise_uav_w).sum(dim=-1)
        g = 1.0 - closeness(positions[:, 1:], s.uav_altitude, q[1:], c.margin * s.d_min)
        duals = torch.zeros_like(g) if duals is None else duals
        penalty = torch.sum(torch.relu(duals + c.penalty * g) ** 2 - duals**2, dim=(-2, -1)) / (2 * c.penalty)
        flown = positions.detach().numpy()
        free = ~np.any(collision_violations(flown, s.uav_altitude, target, s.d_min) > 0, axis=-1)
        rates = rate.detach().numpy()
        for i in np.flatnonzero(free & (rates > best_rate)):
            best_rate[i], best[i] = rates[i], flown[i].copy()
        optimiser.zero_grad()
        torch.sum(penalty - rate).backward()
        optimiser.step()
        schedule.step()
        if (step + 1) % c.dual_every == 0:
            duals = torch.relu(duals + c.penalty * g.detach())
    return best, best_rate

