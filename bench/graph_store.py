"""Graph-store ingest rate and memory for the n=36 stochastic stream.

Edges are random transitions of the n=36 room with random goals, `coords`
observations, in messages of 4096 edges, hashed as the actors hash them,
until all 1,202,312 (agent, goal) states have been seen. The baseline is a
plain Python dict/set store of the same stream, on a prefix of it.

    python -m bench.graph_store [--edges 12000000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from actors.fourrooms import make_layout, state_hash
from bench.report import target, write
from protocol import StateEdges
from spectral_worker.graph_store import GraphStore

BATCH = 4096


def stream(total: int, seed: int = 0):
    room = make_layout("thesis", 36)
    n = room.size
    rng = np.random.default_rng(seed)
    cells = room.free_flat
    moves = np.array([-n, n, -1, 1])
    for _ in range(total // BATCH):
        a = rng.choice(cells, BATCH)
        g = rng.choice(cells, BATCH)
        b = a + moves[rng.integers(0, 4, BATCH)]
        b = np.where(room.cell_id[b] >= 0, b, a)
        ok = (a != g) & (b != g)
        a, b, g = a[ok], b[ok], g[ok]
        yield StateEdges(actor_id="bench", seq=0, hash_s=state_hash(n, a, g[:, None]),
                         hash_next=state_hash(n, b, g[:, None]), obs=coords(a, g, n), next_obs=coords(b, g, n))


def coords(cells: np.ndarray, goals: np.ndarray, n: int) -> np.ndarray:
    """The ``coords`` observation of flat agent cells beside their goals: (row, col, goal row, goal col)."""
    return np.stack([cells // n, cells % n, goals // n, goals % n], 1).astype(np.uint8)


def python_baseline(messages) -> float:
    states, edges, count = {}, set(), 0
    t0 = time.perf_counter()
    for m in messages:
        for hs, hn, o, on in zip(m.hash_s.tolist(), m.hash_next.tolist(), m.obs, m.next_obs):
            states.setdefault(hs, o)
            states.setdefault(hn, on)
            if hs != hn:
                edges.add((min(hs, hn), max(hs, hn)))
            count += 1
    return count / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.graph_store", description=__doc__.split("\n\n")[0])
    p.add_argument("--edges", type=int, default=12_000_000)
    args = p.parse_args()
    messages = list(stream(args.edges))
    store = GraphStore((4,), np.uint8, max_states=1_300_000, max_edges=2_600_000)
    t0 = time.perf_counter()
    ingested = 0
    for m in messages:
        store.add(m)
        ingested += m.hash_s.size
    rate = ingested / (time.perf_counter() - t0)
    py_rate = python_baseline(messages[: max(1, len(messages) // 20)])
    per_state = store.overhead_bytes() / store.num_states
    figures = {"edges_ingested": ingested, "states": store.num_states, "distinct_edges": store.num_edges,
               "edges_per_s": rate, "python_dict_edges_per_s": py_rate, "speedup_vs_dict": rate / py_rate,
               "overhead_bytes_per_state": per_state, "obs_bytes_per_state": 4, "evicted_states": store.evicted_states}
    rows = [["graph store", f"{rate:,.0f}", store.num_states, store.num_edges, f"{per_state:.1f}"],
            ["python dict/set", f"{py_rate:,.0f}", "", "", ""]]
    write("graph_store", figures, [target("edges_per_s", ">=", 1_000_000), target("overhead_bytes_per_state", "<", 100),
                                   target("states", ">=", 1_202_312)],
          rows, ["store", "edges/s", "states", "distinct edges", "bytes/state beside obs"])


if __name__ == "__main__":
    main()
