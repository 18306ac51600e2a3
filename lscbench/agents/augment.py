"""Symmetric experience augmentation (methods.md §4, §8.1): relabel the UAVs of a stored episode.

A permutation p makes new UAV m the old UAV p[m]. It acts on the columns of H_c and W_c, the rows of U(t), the
headings and, when observed, the destination offsets. H_s and W_s are indexed by antenna and stay as they are.
Every SINR set, the SNR and the collisions are unchanged, so the rewards are too.
"""

from __future__ import annotations

import itertools
import math

import numpy as np


def n_permutations(omega: int, n_uavs: int, decay: float) -> int:
    """Λ(ω) = ⌊(M! − 1) ζ^ω⌋, the number of permuted copies of each sampled episode."""
    return math.floor((math.factorial(n_uavs) - 1) * decay**omega)


def non_identity_permutations(n_uavs: int) -> np.ndarray:
    """Every permutation of range(M) except the identity, in lexicographic order: (M! − 1, M) int."""
    return np.array(list(itertools.permutations(range(n_uavs)))[1:], dtype=np.int64).reshape(-1, n_uavs)


def draw_permutations(n_uavs: int, count: int, n_episodes: int, rng: np.random.Generator) -> np.ndarray:
    """For each of ``n_episodes`` episodes, ``count`` distinct non-identity permutations drawn uniformly.

    Returns (n_episodes, count, M) int.
    """
    table = non_identity_permutations(n_uavs)
    picks = np.stack([rng.choice(len(table), size=count, replace=False) for _ in range(n_episodes)])
    return table[picks.reshape(n_episodes, count)]


def state_feature_index(perm: np.ndarray, n_antennas: int, observe_mission: bool,
                        time_feature: bool = False) -> np.ndarray:
    """Gather index over the encoded state (encoding.py layout) that applies UAV permutations ``perm`` (..., M).

    Returns (..., state_dim) int: permuted_state = state[..., index].
    """
    n, m = n_antennas, perm.shape[-1]
    batch = perm.shape[:-1]
    nm, nn = n * m, n * n
    columns = (np.arange(n)[:, None] * m + perm[..., None, :]).reshape(batch + (nm,))  # H_c[n, p[m]]
    rows = (2 * perm[..., :, None] + np.arange(2)).reshape(batch + (2 * m,))  # U[p[m], :]
    parts = [columns, nm + columns, np.broadcast_to(2 * nm + np.arange(2 * nn), batch + (2 * nn,)),
             2 * nm + 2 * nn + rows]
    end = 2 * nm + 2 * nn + 2 * m
    if observe_mission:
        parts.append(end + rows)
        end += 2 * m
    if observe_mission or time_feature:  # (T − t)/T is not indexed by UAV
        parts.append(np.full(batch + (1,), end))
    return np.concatenate(parts, axis=-1)


def action_index(perm: np.ndarray, n_antennas: int, action_space: str = "direct") -> np.ndarray:
    """Gather index over the stored action that applies UAV permutations ``perm`` (..., M), in the direct layout
    (decode_action) or the span layout (span_to_direct: C[i, j] over basis i and stream j, both indexed by UAV
    but for the target's basis vector and the sensing stream, index M).

    Returns (..., action_dim) int: permuted_action = action[..., index].
    """
    n, m = n_antennas, perm.shape[-1]
    batch = perm.shape[:-1]
    if action_space == "span":
        extended = np.concatenate([perm, np.full(batch + (1,), m)], axis=-1)  # (..., M+1)
        k = (m + 1) ** 2
        entries = (extended[..., :, None] * (m + 1) + extended[..., None, :]).reshape(batch + (k,))
        return np.concatenate([entries, k + entries, 2 * k + perm], axis=-1)
    nm, nn = n * m, n * n
    columns = (np.arange(n)[:, None] * m + perm[..., None, :]).reshape(batch + (nm,))
    sensing = np.broadcast_to(2 * nm + np.arange(2 * nn), batch + (2 * nn,))
    return np.concatenate([columns, nm + columns, sensing, 2 * nm + 2 * nn + perm], axis=-1)
