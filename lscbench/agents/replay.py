"""Experience replay (methods.md §4–§5): the hierarchical buffer of whole episodes, and CER's transitions.

Both return a ``SequenceBatch``: B sequences of L slots. An episode is one sequence of L = T slots; a transition
is a sequence of L = 1 slot whose second state is S_{t+1}. Both buffers are FIFO and sample uniformly without
replacement from an explicit generator.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class SequenceBatch(NamedTuple):
    """Replayed experience, numpy arrays with batch axes first."""

    states: np.ndarray
    """S_0 … S_L, float32 (B, L+1, state_dim)."""
    actions: np.ndarray
    """Stored (applied) actions A_0 … A_{L−1}, float32 (B, L, action_dim)."""
    rewards: np.ndarray
    """r_0 … r_{L−1} of eq. 16, float32 (B, L)."""
    last: np.ndarray
    """Whether slot ℓ is the episode's last (its target is z = r), bool (B, L)."""
    straight: np.ndarray
    """Whether the straight-flight rule overrides each UAV's heading in state ℓ, bool (B, L+1, M)."""
    straight_heading: np.ndarray
    """The applied heading wrap(a)/π where ``straight``, float32 (B, L+1, M)."""


def _take(arrays: dict[str, np.ndarray], rows: np.ndarray) -> SequenceBatch:
    return SequenceBatch(**{name: array[rows] for name, array in arrays.items()})


class _FifoBuffer:
    """Fixed-capacity FIFO of records with the fields of ``SequenceBatch`` (one record per row)."""

    def __init__(self, capacity: int, shapes: dict[str, tuple[tuple[int, ...], type]]) -> None:
        self.capacity = capacity
        self.arrays = {name: np.zeros((capacity, *shape), dtype=dtype) for name, (shape, dtype) in shapes.items()}
        self.size = 0
        self.next = 0

    def _append(self, **record: np.ndarray) -> None:
        for name, value in record.items():
            self.arrays[name][self.next] = value
        self.next = (self.next + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, count: int, rng: np.random.Generator) -> SequenceBatch:
        """``count`` records uniformly without replacement (all of them while fewer are stored)."""
        rows = rng.choice(self.size, size=min(count, self.size), replace=False)
        return _take(self.arrays, rows)

    def __len__(self) -> int:
        return self.size


def _shapes(length: int, state_dim: int, action_dim: int, n_uavs: int) -> dict:
    return {
        "states": ((length + 1, state_dim), np.float32),
        "actions": ((length, action_dim), np.float32),
        "rewards": ((length,), np.float32),
        "last": ((length,), bool),
        "straight": ((length + 1, n_uavs), bool),
        "straight_heading": ((length + 1, n_uavs), np.float32),
    }


class EpisodeReplay(_FifoBuffer):
    """Holds ``capacity`` whole episodes of T slots; a sample is N_e episodes."""

    def __init__(self, capacity: int, n_slots: int, state_dim: int, action_dim: int, n_uavs: int) -> None:
        super().__init__(capacity, _shapes(n_slots, state_dim, action_dim, n_uavs))

    def add(self, episode: SequenceBatch) -> None:
        """Store one episode given as a SequenceBatch with B = 1 and L = T."""
        self._append(**{name: value[0] for name, value in episode._asdict().items()})


class TransitionReplay(_FifoBuffer):
    """Holds ``capacity`` single transitions (S_t, A_t, r_t, S_{t+1}, last); a sample is N_e·T of them."""

    def __init__(self, capacity: int, state_dim: int, action_dim: int, n_uavs: int) -> None:
        super().__init__(capacity, _shapes(1, state_dim, action_dim, n_uavs))

    def add(self, episode: SequenceBatch) -> None:
        """Split one episode (B = 1, L = T) into its T transitions and store them."""
        for t in range(episode.actions.shape[1]):
            self._append(
                states=episode.states[0, t : t + 2],
                actions=episode.actions[0, t : t + 1],
                rewards=episode.rewards[0, t : t + 1],
                last=episode.last[0, t : t + 1],
                straight=episode.straight[0, t : t + 2],
                straight_heading=episode.straight_heading[0, t : t + 2],
            )


def augmented(batch: SequenceBatch, perms: np.ndarray, state_index: np.ndarray, action_index: np.ndarray
              ) -> SequenceBatch:
    """The batch followed by its permuted copies (augment.py): B·(1 + P) sequences, originals first.

    perms (B, P, M) int; state_index (B, P, state_dim) and action_index (B, P, action_dim) are their gather
    indices. Rewards and ``last`` are copied unchanged.
    """
    b, p = perms.shape[:2]
    if p == 0:
        return batch

    def gather(values: np.ndarray, index: np.ndarray) -> np.ndarray:  # values (B, L, F), index (B, P, F)
        copies = np.take_along_axis(values[:, None], index[:, :, None, :], axis=-1)
        return np.concatenate([values, copies.reshape((b * p,) + values.shape[1:])])

    def repeat(values: np.ndarray) -> np.ndarray:
        return np.concatenate([values, np.repeat(values, p, axis=0)])

    return SequenceBatch(
        states=gather(batch.states, state_index),
        actions=gather(batch.actions, action_index),
        rewards=repeat(batch.rewards),
        last=repeat(batch.last),
        straight=gather(batch.straight, perms),
        straight_heading=gather(batch.straight_heading, perms),
    )
