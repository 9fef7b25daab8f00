"""The exact state graph of a layout, for evaluation and for hashing states.

Nodes are the free cells in the layout's cell-id order (row-major). Two free
cells are adjacent when one action moves the agent between them; bumping into
a wall is a self-loop, which the combinatorial Laplacian ignores (it cancels in
D - W), so it is left out of W.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from protocol.hashing import mix64

from .layout import Layout

if TYPE_CHECKING:
    import scipy.sparse as sp

# scipy is imported where a sparse matrix is built, not with this module: the actors and the learner read
# distances only, and importing scipy.sparse is a second of a (re)start under load (docs/results.md,
# "Faults and hostile input")

# Action order shared by the environments: up, down, left, right.
ACTION_DELTAS = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)], dtype=np.int64)


def adjacency(layout: Layout) -> sp.csr_matrix:
    """Symmetric 0/1 adjacency W (N×N, float64) of the deterministic grid graph."""
    import scipy.sparse as sp

    n, free, cid = layout.size, layout.free_flat, layout.cell_id
    rows, cols = [], []
    for step in (1, n):  # right and down neighbours; symmetrised below
        nb = free + step
        ok = cid[nb] >= 0
        rows.append(cid[free[ok]])
        cols.append(cid[nb[ok]])
    r, c = np.concatenate(rows), np.concatenate(cols)
    data = np.ones(2 * r.size)
    w = sp.coo_matrix((data, (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(layout.num_free,) * 2)
    return w.tocsr()


def laplacian(layout: Layout, normalized: bool = False) -> sp.csr_matrix:
    """Combinatorial L = D - W, or the symmetric normalised I - D^-1/2 W D^-1/2."""
    import scipy.sparse as sp

    w = adjacency(layout)
    deg = np.asarray(w.sum(axis=1)).ravel()
    if not normalized:
        return (sp.diags(deg) - w).tocsr()
    inv_sqrt = sp.diags(1.0 / np.sqrt(deg))
    return (sp.identity(layout.num_free) - inv_sqrt @ w @ inv_sqrt).tocsr()


def _moves(layout: Layout) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per direction, the (from, to) cell ids of every move between two free cells."""
    n, free, cid = layout.size, layout.free_flat, layout.cell_id
    out = []
    for step in (1, -1, n, -n):
        nb = free + step
        ok = (nb >= 0) & (nb < n * n)
        ok[ok] = cid[nb[ok]] >= 0
        out.append((cid[free[ok]], cid[nb[ok]]))
    return out


@lru_cache(maxsize=8)
def _distances_cached(layout: Layout) -> np.ndarray:
    """Breadth-first from every cell at once: column j of ``frontier`` is source j's cells at the current depth
    (cells in rows, so a move copies whole rows; distances are symmetric)."""
    count = layout.num_free
    d = np.zeros((count, count), dtype=np.int32)
    reached = np.eye(count, dtype=bool)
    frontier, depth = reached.copy(), 0
    moves = _moves(layout)
    while frontier.any():
        depth += 1
        nxt = np.zeros_like(frontier)
        for src, dst in moves:  # dst is unique within one direction, so the in-place OR is safe
            nxt[dst] |= frontier[src]
        nxt &= ~reached
        reached |= nxt
        d[nxt] = depth
        frontier = nxt
    if not reached.all():
        raise ValueError(f"layout {layout.name!r} is not connected")
    d.setflags(write=False)
    return d


def distances(layout: Layout) -> np.ndarray:
    """All-pairs BFS shortest-path lengths (N×N int32, read-only) between cell ids."""
    return _distances_cached(layout)


def optimal_steps(layout: Layout, agent_flat: np.ndarray, goals_flat: np.ndarray) -> np.ndarray:
    """Fewest actions from each agent cell to its nearest goal.

    ``agent_flat`` is (B,) and ``goals_flat`` is (B, G), both flat cell indices.
    """
    d = distances(layout)
    cid = layout.cell_id
    a = cid[np.asarray(agent_flat)]
    g = cid[np.asarray(goals_flat)]
    if (a < 0).any() or (g < 0).any():
        raise ValueError("optimal_steps: agent and goals must be free cells")
    return d[a[:, None], g].min(axis=1)


# --- state hashing ---------------------------------------------------------
# Chaining splitmix64 over the state's integers gives a hash that is stable
# across processes, platforms and Python's hash randomisation, and cheap to
# compute for a whole batch at once.


def state_hash(size: int, agent_flat, goals_flat) -> np.ndarray:
    """Stable 64-bit hash of (grid size, agent cell, set of goal cells).

    ``agent_flat``: (B,) flat cell indices; ``goals_flat``: (B, G). The goal
    order does not matter. Returns (B,) uint64.
    """
    agent = np.asarray(agent_flat, dtype=np.uint64).reshape(-1)
    goals = np.sort(np.asarray(goals_flat, dtype=np.uint64).reshape(agent.size, -1), axis=1)
    h = mix64(np.full(agent.shape, size, dtype=np.uint64))
    h = mix64(h ^ agent)
    for j in range(goals.shape[1]):
        h = mix64(h ^ goals[:, j])
    return h


def agent_hash(size: int, agent_flat) -> np.ndarray:
    """Stable 64-bit hash of (grid size, agent cell), without the goals: the agent's own state.

    The spectral worker's graph is over these (see ``actors/service.py``): the goal never
    changes within an episode, so a graph over full states falls apart into one copy of the
    room per goal. It is ``state_hash`` of the cell with no goals, so it is as stable, and
    for a given size distinct cells get distinct hashes (splitmix64 is a bijection).
    ``agent_flat``: (B,) flat cell indices. Returns (B,) uint64.
    """
    agent = np.asarray(agent_flat, dtype=np.uint64).reshape(-1)
    return mix64(mix64(np.full(agent.shape, size, dtype=np.uint64)) ^ agent)
