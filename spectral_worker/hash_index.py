"""A vectorised open-addressing hash map from uint64 keys to dense int ids.

Keys are looked up and inserted a whole batch at a time: each probing round
is a handful of numpy operations over the keys still unresolved, so the cost
per key stays far below a Python dict's while the memory is two flat arrays.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def mix64(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser: spreads structured keys over the table."""
    with np.errstate(over="ignore"):
        z = x.astype(np.uint64) + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


class HashIndex:
    """uint64 key → id in [0, len). Holds at most ``capacity`` keys at load ≤ 1/2."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        size = 1 << max(4, int(2 * capacity - 1).bit_length())
        self._mask = np.uint64(size - 1)
        self._keys = np.zeros(size, dtype=np.uint64)
        self._ids = np.full(size, -1, dtype=np.int32)  # -1: empty slot
        self.size = 0

    @property
    def nbytes(self) -> int:
        return self._keys.nbytes + self._ids.nbytes

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """ids of ``keys`` (-1 where absent)."""
        keys = np.asarray(keys, dtype=np.uint64)
        out = np.full(keys.shape, -1, dtype=np.int64)
        slots = mix64(keys) & self._mask
        pending = np.arange(keys.size)
        while pending.size:
            s = slots[pending]
            ids = self._ids[s]
            hit = (ids >= 0) & (self._keys[s] == keys[pending])
            out[pending[hit]] = ids[hit]
            go_on = (ids >= 0) & ~hit
            pending = pending[go_on]
            slots[pending] = (slots[pending] + np.uint64(1)) & self._mask
        return out

    def insert(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ids of ``keys``, adding the new ones with consecutive ids.

        Returns (ids, new) where ``new`` marks the keys added by this call.
        Raises OverflowError if the new keys do not fit: evict first.
        """
        keys = np.asarray(keys, dtype=np.uint64)
        uniq, inverse = np.unique(keys, return_inverse=True)
        ids = self.lookup(uniq)
        missing = np.flatnonzero(ids < 0)
        if self.size + missing.size > self.capacity:
            raise OverflowError(f"{missing.size} new keys do not fit ({self.size} of {self.capacity} used)")
        new_ids = self.size + np.arange(missing.size)
        self._place(uniq[missing], new_ids)
        self.size += missing.size
        ids[missing] = new_ids
        new_first = np.zeros(uniq.size, dtype=bool)
        new_first[missing] = True
        # report "new" once per key, at its first position in the batch
        _, first_pos = np.unique(inverse, return_index=True)
        new = np.zeros(keys.size, dtype=bool)
        new[first_pos[new_first]] = True
        return ids[inverse], new

    def _place(self, keys: np.ndarray, ids: np.ndarray) -> None:
        """Put absent, distinct ``keys`` into empty slots."""
        slots = mix64(keys) & self._mask
        pending = np.arange(keys.size)
        while pending.size:
            s = slots[pending]
            empty = self._ids[s] < 0
            cand, cslots = pending[empty], s[empty]
            taken, first = np.unique(cslots, return_index=True)
            winners = cand[first]
            self._keys[taken] = keys[winners]
            self._ids[taken] = ids[winners]
            placed = np.zeros(keys.size, dtype=bool)
            placed[winners] = True
            pending = pending[~placed[pending]]
            slots[pending] = (slots[pending] + np.uint64(1)) & self._mask

    def rebuild(self, keys: np.ndarray) -> None:
        """Reset to exactly ``keys`` (distinct), with ids 0..len-1 in their order."""
        self._ids.fill(-1)
        self.size = 0
        if keys.size:
            self._place(np.asarray(keys, dtype=np.uint64), np.arange(keys.size))
            self.size = keys.size
