"""A vectorised open-addressing hash map from uint64 keys to dense int ids.

Keys are looked up and inserted a whole batch at a time: each probing round
is a handful of numpy operations over the keys still unresolved, so the cost
per key stays far below a Python dict's while the memory is two flat arrays.
"""

from __future__ import annotations

import numpy as np

from protocol.hashing import mix64

class HashIndex:
    """uint64 key → id in [0, len). Holds at most ``capacity`` keys at load ≤ 0.7."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        size = 1 << max(4, int(-(-capacity * 10 // 7) - 1).bit_length())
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

        Returns (ids, new) where ``new`` marks, for each key added by this
        call, its first position in ``keys``. Raises OverflowError if the new
        keys do not fit: evict first.
        """
        keys = np.asarray(keys, dtype=np.uint64)
        uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        ids_u, new_u = self.insert_distinct(uniq, self.lookup(uniq))
        new = np.zeros(keys.size, dtype=bool)
        new[first[new_u]] = True
        return ids_u[inverse], new

    def insert_distinct(self, keys: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add the distinct ``keys`` whose ``known`` id (from ``lookup``) is -1; returns (ids, new)."""
        new = known < 0
        missing = np.flatnonzero(new)
        if self.size + missing.size > self.capacity:
            raise OverflowError(f"{missing.size} new keys do not fit ({self.size} of {self.capacity} used)")
        ids = known.copy()
        ids[missing] = self.size + np.arange(missing.size)
        self._place(keys[missing], ids[missing])
        self.size += missing.size
        return ids, new

    def _place(self, keys: np.ndarray, ids: np.ndarray) -> None:
        """Put absent, distinct ``keys`` into empty slots."""
        slots = mix64(keys) & self._mask
        pending = np.arange(keys.size)
        while pending.size:
            s = slots[pending]
            empty = self._ids[s] < 0
            cand, cslots = pending[empty], s[empty]
            # several keys may aim at one empty slot: write them all, the last write stays
            self._keys[cslots] = keys[cand]
            won = self._keys[cslots] == keys[cand]
            self._ids[cslots[won]] = ids[cand[won]]
            placed = np.zeros(keys.size, dtype=bool)
            placed[cand[won]] = True
            pending = pending[~placed[pending]]
            slots[pending] = (slots[pending] + np.uint64(1)) & self._mask

    def rebuild(self, keys: np.ndarray) -> None:
        """Reset to exactly ``keys`` (distinct), with ids 0..len-1 in their order."""
        self._ids.fill(-1)
        self.size = 0
        if keys.size:
            self._place(np.asarray(keys, dtype=np.uint64), np.arange(keys.size))
            self.size = keys.size
