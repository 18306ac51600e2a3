"""The episode record of system-model §7, computed from what was done: positions and beamformers.

Both the harness (eval episodes) and the learning core (training curves) score episodes with this one function.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lscbench.channel import channel_vector, uav_channels
from lscbench.constraints import collision_violations, mission_met, power_met, sensing_met, speed_met
from lscbench.scenario import Scenario, linear_to_db
from lscbench.signal import sensing_snr, sum_rate, total_power


def episode_record(
    scenario: Scenario, positions: np.ndarray, W: np.ndarray, target: np.ndarray, uav_end: np.ndarray
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The §7 record of one episode (without decide_ms), and its per-slot arrays.

    positions: u(0 … T) (T+1, M, 2) m; W: (T, N, M+N) complex; target: q(0 … T) (T+1, 3) m; uav_end: (M, 2) m.
    Returns the record and ``rate`` (bps/Hz), ``snr`` (linear) and ``power`` (W), each (T,).
    """
    s = scenario
    rate = sum_rate(uav_channels(positions[:-1], s), W, s.noise_uav_w)
    snr = sensing_snr(channel_vector(target[:-1], s), W, s.noise_gbs_w, s.sensing_gain_lin)
    record = {
        "sum_rate": float(np.sum(rate)),
        "mean_rate": float(np.mean(rate)),
        "sensing_snr_db": float(linear_to_db(np.mean(snr))),
        "min_slot_snr_db": float(linear_to_db(np.min(snr))),
        "mission_ok": bool(mission_met(positions, uav_end)),
        "n_collisions": int(np.sum(collision_violations(positions, s.uav_altitude, target, s.d_min))),
        "power_ok": bool(power_met(W, s.p_max_w)),
        "speed_ok": bool(speed_met(positions, s.uav_speed)),
        "sensing_ok": bool(sensing_met(snr, s.snr_min_lin, s.sensing_constraint)),
    }
    record["feasible"] = bool(
        record["mission_ok"] and record["n_collisions"] == 0 and record["power_ok"]
        and record["speed_ok"] and record["sensing_ok"]
    )
    return record, {"rate": rate, "snr": snr, "power": total_power(W)}
