"""The episode record of system-model §7, computed from what was done: positions and beamformers.

Both the harness (eval episodes) and the learning core (training curves) score episodes with these functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import (
    collision_violations,
    mission_met,
    pairwise_uav_distances,
    power_met,
    sensing_met,
    speed_met,
    target_distances,
)
from lscbench.model.scenario import Scenario
from lscbench.model.units import linear_to_db
from lscbench.model.signal import sensing_snr, sum_rate, total_power


def feasible_score(sum_rate, feasible):
    """The feasible sum-rate (harness §1): sum_rate where the episode meets every constraint, 0 where it does not
    (a plan that breaks one has no value), a failed episode included: it delivered no plan, so it is infeasible
    and scores 0 rather than dropping out of its method's mean. (...), bool (...) → (...)."""
    return np.where(np.asarray(feasible, dtype=bool), np.asarray(sum_rate, dtype=float), 0.0)


def closest_approaches(positions: np.ndarray, altitude: float, target: np.ndarray) -> dict[str, np.ndarray]:
    """The smallest 3-D distance over t = 0 … T between two UAVs (``min_uav_distance_m``; inf for one UAV) and
    between a UAV and the target (``min_target_distance_m``): positions (E, T+1, M, 2), target (E, T+1, 3) m →
    two arrays (E,) m."""
    M = positions.shape[-2]
    between = pairwise_uav_distances(positions, altitude) + np.where(np.eye(M, dtype=bool), np.inf, 0.0)
    return {"min_uav_distance_m": np.min(between, axis=(-3, -2, -1)),
            "min_target_distance_m": np.min(target_distances(positions, altitude, target), axis=(-2, -1))}


def episode_records(
    scenario: Scenario, positions: np.ndarray, W: np.ndarray, target: np.ndarray, uav_end: np.ndarray
) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """The §7 records (without decide_ms) of E episodes scored at once, and their per-slot arrays.

    positions: u(0 … T) (E, T+1, M, 2) m; W: (E, T, N, M+N) complex; target: q(0 … T) (E, T+1, 3) m;
    uav_end: (E, M, 2) m. Returns one record per episode and ``rate`` (bps/Hz), ``snr`` (linear) and
    ``power`` (W), each (E, T). Beyond §7's fields a record holds ``feasible_sum_rate`` (``feasible_score``) and
    the closest approaches (``closest_approaches``).
    """
    s = scenario
    rate = sum_rate(uav_channels(positions[:, :-1], s), W, s.noise_uav_w)
    snr = sensing_snr(channel_vector(target[:, :-1], s), W, s.noise_gbs_w, s.sensing_gain_lin)
    columns = {
        "sum_rate": np.sum(rate, axis=-1),
        "mean_rate": np.mean(rate, axis=-1),
        "sensing_snr_db": linear_to_db(np.mean(snr, axis=-1)),
        "min_slot_snr_db": linear_to_db(np.min(snr, axis=-1)),
        "mission_ok": mission_met(positions, uav_end),
        "n_collisions": np.sum(collision_violations(positions, s.uav_altitude, target, s.d_min), axis=-1),
        "power_ok": power_met(W, s.p_max_w),
        "speed_ok": speed_met(positions, s.uav_speed),
        "sensing_ok": sensing_met(snr, s.snr_min_lin, s.sensing_constraint),
    }
    columns["feasible"] = (columns["mission_ok"] & (columns["n_collisions"] == 0) & columns["power_ok"]
                           & columns["speed_ok"] & columns["sensing_ok"])
    columns["feasible_sum_rate"] = feasible_score(columns["sum_rate"], columns["feasible"])
    columns.update(closest_approaches(positions, s.uav_altitude, target))
    kinds = {key: bool if value.dtype == bool else int if value.dtype.kind in "iu" else float
             for key, value in columns.items()}
    records = [{key: kinds[key](value[e]) for key, value in columns.items()} for e in range(len(positions))]
    return records, {"rate": rate, "snr": snr, "power": total_power(W)}


def episode_record(
    scenario: Scenario, positions: np.ndarray, W: np.ndarray, target: np.ndarray, uav_end: np.ndarray
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The §7 record of one episode (without decide_ms), and its per-slot arrays: ``episode_records`` of a batch
    of one. positions (T+1, M, 2), W (T, N, M+N), target (T+1, 3), uav_end (M, 2); arrays (T,)."""
    records, arrays = episode_records(scenario, positions[None], W[None], target[None], uav_end[None])
    return records[0], {key: value[0] for key, value in arrays.items()}
