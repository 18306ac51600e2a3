"""The episode record of system-model §7, computed from what was done: positions and beamformers.

Both the harness (eval episodes) and the learning core (training curves) score episodes with these functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import collision_violations, mission_met, power_met, sensing_met, speed_met
from lscbench.model.scenario import Scenario, linear_to_db
from lscbench.model.signal import sensing_snr, sum_rate, total_power


def episode_records(
    scenario: Scenario, positions: np.ndarray, W: np.ndarray, target: np.ndarray, uav_end: np.ndarray
) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """The §7 records (without decide_ms) of E episodes scored at once, and their per-slot arrays.

    positions: u(0 … T) (E, T+1, M, 2) m; W: (E, T, N, M+N) complex; target: q(0 … T) (E, T+1, 3) m;
    uav_end: (E, M, 2) m. Returns one record per episode and ``rate`` (bps/Hz), ``snr`` (linear) and
    ``power`` (W), each (E, T).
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
