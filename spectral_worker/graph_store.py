"""The state graph seen so far, built from hashed edge messages.

States are identified by their 64-bit hash, as the thesis' graph builder
does, so that sampling is uniform over distinct states rather than over
visits. Each state's observation is kept once; edges are kept once per
unordered pair {s, s'} (the Laplacian's graph is undirected) and self-loops
(bumping into a wall) are left out, since they do not enter L = D - W.

Memory is bounded by ``max_states`` and ``max_edges``. Eviction policy:
when a batch would overflow either bound, the oldest 10% of states (by first
sight) are dropped together with every edge that touches them, or, for the
edge bound alone, the oldest 10% of edges; both are counted. Overhead per
state, beside its observation: the 8-byte hash, the state index (12 bytes a
slot at load ≤ 0.7) and, per stored edge, 8 bytes of endpoints plus its index slot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol import FieldError, StateEdges

from .hash_index import HashIndex

EVICT_FRACTION = 0.1


def _count_missing(ids: np.ndarray) -> int:
    return int((ids < 0).sum())


@dataclass
class AddResult:
    new_states: int
    new_edges: int
    duplicate_edges: int
    self_loops: int
    evicted_states: int
    evicted_edges: int


class GraphStore:
    def __init__(self, obs_shape: tuple[int, ...], obs_dtype, max_states: int = 1_500_000,
                 max_edges: int | None = None):
        if max_states < 10:
            raise ValueError(f"max_states must be >= 10, got {max_states}")
        self.obs_shape, self.obs_dtype = tuple(obs_shape), np.dtype(obs_dtype)
        self.max_states = int(max_states)
        self.max_edges = int(max_edges if max_edges is not None else 3 * max_states)
        self.hashes = np.zeros(self.max_states, dtype=np.uint64)
        self.obs = np.zeros((self.max_states, *self.obs_shape), dtype=self.obs_dtype)
        self.src = np.zeros(self.max_edges, dtype=np.int32)
        self.dst = np.zeros(self.max_edges, dtype=np.int32)
        self._states = HashIndex(self.max_states)
        self._edges = HashIndex(self.max_edges)
        self.num_states = self.num_edges = 0
        self.evicted_states = self.evicted_edges = 0

    # ingest --------------------------------------------------------------------
    def add(self, msg: StateEdges) -> AddResult:
        """Ingest one edge message; returns what it added, skipped and evicted."""
        if tuple(msg.obs.shape[1:]) != self.obs_shape:
            raise FieldError(f"obs: shape {msg.obs.shape[1:]} per state does not match this store's {self.obs_shape}")
        if msg.obs.dtype != self.obs_dtype:
            raise FieldError(f"obs: dtype {msg.obs.dtype} does not match this store's {self.obs_dtype}")
        return self._add_all(msg.hash_s, msg.hash_next, msg.obs, msg.next_obs)

    def _add_all(self, hs, hn, obs, next_obs) -> AddResult:
        total = AddResult(0, 0, 0, 0, 0, 0)
        piece = max(1, min(self.max_states, self.max_edges) // 4)  # a piece always fits after eviction
        for i in range(0, hs.size, piece):
            part = self._add(hs[i:i + piece], hn[i:i + piece], obs[i:i + piece], next_obs[i:i + piece])
            for f in total.__dataclass_fields__:
                setattr(total, f, getattr(total, f) + getattr(part, f))
        return total

    # checkpoints -------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The stored graph, without the free room of the bounds: states (in order of first sight) and edges."""
        n, m = self.num_states, self.num_edges
        return {"hashes": self.hashes[:n].copy(), "obs": self.obs[:n].copy(), "src": self.src[:m].copy(),
                "dst": self.dst[:m].copy()}

    def restore(self, snap: dict) -> None:
        """Add a snapshot's states, in their order, then its edges (within this store's own bounds)."""
        h, o = snap["hashes"], snap["obs"]
        if tuple(o.shape[1:]) != self.obs_shape or o.dtype != self.obs_dtype:
            raise FieldError(f"snapshot: observations of shape {o.shape[1:]} and dtype {o.dtype}, this store "
                             f"holds {self.obs_shape} {self.obs_dtype}")
        self._add_all(h, h, o, o)  # as self-loops: the states alone
        s, d = snap["src"], snap["dst"]
        self._add_all(h[s], h[d], o[s], o[d])

    def _add(self, hs, hn, obs, next_obs) -> AddResult:
        loops = hs == hn
        evicted_s = evicted_e = 0
        both = np.concatenate([hs, hn])
        uniq, first, inverse = np.unique(both, return_index=True, return_inverse=True)
        while (over := self.num_states + _count_missing(known := self._states.lookup(uniq)) - self.max_states) > 0:
            # evicting may drop states of this very batch, so look them up again afterwards
            s, e = self._evict_states(max(over, int(EVICT_FRACTION * self.max_states)))
            evicted_s, evicted_e = evicted_s + s, evicted_e + e
        ids_u, new_u = self._states.insert_distinct(uniq, known)
        obs_both = np.concatenate([obs, next_obs])
        self.hashes[ids_u[new_u]] = uniq[new_u]
        self.obs[ids_u[new_u]] = obs_both[first[new_u]]
        self.num_states = self._states.size
        ids = ids_u[inverse]
        u, v = ids[: hs.size], ids[hs.size:]
        keep = ~loops
        u, v = np.minimum(u[keep], v[keep]), np.maximum(u[keep], v[keep])
        ukeys, efirst = np.unique(self._edge_keys(u, v), return_index=True)
        while (over := self.num_edges + _count_missing(eknown := self._edges.lookup(ukeys)) - self.max_edges) > 0:
            evicted_e += self._evict_edges(max(over, int(EVICT_FRACTION * self.max_edges)))
        eids, enew = self._edges.insert_distinct(ukeys, eknown)
        self.src[eids[enew]] = u[efirst[enew]]
        self.dst[eids[enew]] = v[efirst[enew]]
        self.num_edges = self._edges.size
        self.evicted_states += evicted_s
        self.evicted_edges += evicted_e
        return AddResult(int(new_u.sum()), int(enew.sum()), int(keep.sum()) - int(enew.sum()), int(loops.sum()),
                         evicted_s, evicted_e)

    @staticmethod
    def _edge_keys(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return (u.astype(np.uint64) << np.uint64(32)) | v.astype(np.uint64)

    def _evict_states(self, count: int) -> tuple[int, int]:
        """Drop the ``count`` oldest states and the edges touching them; renumber the rest."""
        count = min(count, self.num_states)
        keep = slice(count, self.num_states)
        n = self.num_states - count
        self.hashes[:n] = self.hashes[keep]
        self.obs[:n] = self.obs[keep]
        self.num_states = n
        self._states.rebuild(self.hashes[:n])
        alive = (self.src[: self.num_edges] >= count) & (self.dst[: self.num_edges] >= count)
        dropped = int(self.num_edges - alive.sum())
        src, dst = self.src[: self.num_edges][alive] - count, self.dst[: self.num_edges][alive] - count
        self._set_edges(src, dst)
        return count, dropped

    def _evict_edges(self, count: int) -> int:
        count = min(count, self.num_edges)
        self._set_edges(self.src[count: self.num_edges].copy(), self.dst[count: self.num_edges].copy())
        return count

    def _set_edges(self, src: np.ndarray, dst: np.ndarray) -> None:
        m = src.size
        self.src[:m], self.dst[:m] = src, dst
        self.num_edges = m
        self._edges.rebuild(self._edge_keys(src, dst))

    # sampling --------------------------------------------------------------------
    @property
    def edges_per_state(self) -> float:
        """|E| / |S| of the stored graph (0 while empty): scales edge means to YᵀLY / |S|."""
        return self.num_edges / self.num_states if self.num_states else 0.0

    def sample_edges(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Observations of both ends of ``n`` edges, uniform over the distinct edges."""
        if self.num_edges == 0:
            raise ValueError("no edges yet")
        e = rng.integers(self.num_edges, size=n)
        return self.obs[self.src[e]], self.obs[self.dst[e]]

    def sample_states(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Observations of ``n`` states, uniform over the distinct states."""
        if self.num_states == 0:
            raise ValueError("no states yet")
        return self.obs[rng.integers(self.num_states, size=n)]

    # accounting --------------------------------------------------------------------
    def overhead_bytes(self) -> int:
        """Bytes held beside the observations (hashes, indexes, edge endpoints)."""
        return self.hashes.nbytes + self._states.nbytes + self.src.nbytes + self.dst.nbytes + self._edges.nbytes
