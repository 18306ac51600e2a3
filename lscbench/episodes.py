"""Seeded episodes (system-model §8).

Episode i of split s under base seed b draws from ``SeedSequence(b, spawn_key=(split_code(s), i, part))``:
part 0 gives the target trajectory, part 1 the UAV start and end points. The target path therefore depends
only on the target parameters and T, never on M, and the two splits never share an episode.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from lscbench.model.channel import channel_vector, uav_channels, uav_xyz
from lscbench.model.constraints import pairwise_uav_distances
from lscbench.model.mobility import gauss_markov_angles, straight_flight_path, target_path
from lscbench.model.scenario import ConfigError, Scenario

# system-model §8: codes 2 and 3 are the harness's method streams and the agents' streams.
SPLITS = {"train": 0, "eval": 1, "val": 4}
TARGET_PART, UAV_PART = 0, 1
MAX_REDRAWS = 10_000
# Hashes round positions to a micrometre so that last-bit differences between libm builds cannot change them.
HASH_DECIMALS = 6


def split_code(split: str) -> int:
    """The spawn-key code of a split name."""
    if split not in SPLITS:
        raise ConfigError(f"split: must be one of {', '.join(SPLITS)}, got {split!r}")
    return SPLITS[split]


def episode_rng(seed: int, split: str, index: int, part: int) -> np.random.Generator:
    """The generator of one part of one episode."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(split_code(split), index, part)))


def draw_target(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    """Target trajectory q(0 … T) of shape (T+1, 3) in metres (system-model §4).

    Draws (T−1, 2) standard normals, azimuth then elevation per slot, so a longer episode extends a shorter one.
    """
    s = scenario
    noise = rng.standard_normal((s.n_slots - 1, 2))
    rad = np.deg2rad
    azimuth = gauss_markov_angles(
        rad(s.target_azimuth0), s.gm_memory_azimuth, rad(s.gm_mean_azimuth), rad(s.gm_std_azimuth), noise[:, 0]
    )
    elevation = gauss_markov_angles(
        rad(s.target_elevation0),
        s.gm_memory_elevation,
        rad(s.gm_mean_elevation),
        rad(s.gm_std_elevation),
        noise[:, 1],
    )
    return target_path(s.target_start, s.target_speed, azimuth, elevation)


def _uniform_in_box(rng: np.random.Generator, box, m: int) -> np.ndarray:
    (x0, x1), (y0, y1) = box
    return np.stack([rng.uniform(x0, x1, m), rng.uniform(y0, y1, m)], axis=-1)


def _separated(points: np.ndarray, altitude: float, d_min: float) -> bool:
    dist = pairwise_uav_distances(points, altitude)
    return bool(np.all(dist[np.triu_indices(len(points), k=1)] >= d_min))


def _draw_separated(rng: np.random.Generator, box, scenario: Scenario, accept) -> np.ndarray:
    s = scenario
    for _ in range(MAX_REDRAWS):
        points = _uniform_in_box(rng, box, s.n_uavs)
        if _separated(points, s.uav_altitude, s.d_min) and accept(points):
            return points
    raise ConfigError(
        f"d_min: no {s.n_uavs} points at least {s.d_min:g} m apart found in {MAX_REDRAWS} draws; "
        "lower d_min or n_uavs, or enlarge uav_start_box / uav_end_box"
    )


def draw_uav_endpoints(scenario: Scenario, q0: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Starts, then ends, (M, 2) in metres, each redrawn from ``rng`` until its points are pairwise ≥ D_min
    apart; starts must also be ≥ D_min from q(0) (3-D distances)."""
    s = scenario

    def clear_of_target(start: np.ndarray) -> bool:
        return bool(np.all(np.linalg.norm(uav_xyz(start, s.uav_altitude) - q0, axis=-1) >= s.d_min))

    start = _draw_separated(rng, s.uav_start_box, s, clear_of_target)
    end = _draw_separated(rng, s.uav_end_box, s, lambda points: True)
    return start, end


@dataclass(frozen=True)
class Episodes:
    """A batch of episodes.

    uav_start, uav_end: (n, M, 2) m; target: (n, T+1, 3) m; index: (n,) episode numbers within ``split``.
    """

    scenario: Scenario
    seed: int
    split: str
    index: np.ndarray
    uav_start: np.ndarray
    uav_end: np.ndarray
    target: np.ndarray

    def __len__(self) -> int:
        return len(self.index)

    def hash(self, i: int) -> str:
        """Content hash (16 hex digits) of episode ``i`` of this batch: its three arrays, rounded to 1 µm."""
        digest = hashlib.sha256()
        for a in (self.uav_start[i], self.uav_end[i], self.target[i]):
            rounded = np.round(np.asarray(a, dtype="<f8"), HASH_DECIMALS) + 0.0  # +0.0 folds −0 into 0
            digest.update(str(a.shape).encode())
            digest.update(rounded.tobytes())
        return digest.hexdigest()[:16]

    def select(self, rows) -> Episodes:
        """The sub-batch of the given row positions (not episode numbers)."""
        rows = np.atleast_1d(np.asarray(rows, dtype=int))
        return Episodes(
            self.scenario, self.seed, self.split, self.index[rows],
            self.uav_start[rows], self.uav_end[rows], self.target[rows],
        )


def make_episodes(scenario: Scenario, n: int, seed: int = 0, split: str = "eval", first: int = 0) -> Episodes:
    """Episodes ``first … first+n−1`` of ``split`` under base seed ``seed`` (system-model §8)."""
    split_code(split)
    for name, value, low in (("n", n, 1), ("seed", seed, 0), ("first", first, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ConfigError(f"{name}: must be an integer >= {low}, got {value!r}")
    index = np.arange(first, first + n)
    targets, starts, ends = [], [], []
    for i in index:
        target = draw_target(scenario, episode_rng(seed, split, int(i), TARGET_PART))
        start, end = draw_uav_endpoints(scenario, target[0], episode_rng(seed, split, int(i), UAV_PART))
        targets.append(target)
        starts.append(start)
        ends.append(end)
    return Episodes(scenario, int(seed), split, index, np.stack(starts), np.stack(ends), np.stack(targets))


def straight_flight_channels(scenario: Scenario, episodes: Episodes) -> tuple[np.ndarray, np.ndarray]:
    """Channels of straight flights: H_c (n, T, N, M) and h_s (n, T, N) for slots 0 … T−1."""
    s = scenario
    positions = straight_flight_path(episodes.uav_start, episodes.uav_end, s.n_slots, s.uav_speed)
    return uav_channels(positions[:, :-1], s), channel_vector(episodes.target[:, :-1], s)
