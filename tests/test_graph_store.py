import numpy as np
import pytest

from actors.fourrooms import adjacency, make_layout, state_hash
from protocol import FieldError, StateEdges
from spectral_worker.graph_store import GraphStore
from spectral_worker.hash_index import HashIndex


def test_hash_index_insert_and_lookup_match_a_dict():
    rng = np.random.default_rng(0)
    index, ref = HashIndex(5000), {}
    for _ in range(20):
        keys = rng.integers(0, 3000, size=400).astype(np.uint64)  # many repeats, within and across batches
        unseen = {k for k in keys.tolist() if k not in ref}
        ids, new = index.insert(keys)
        assert int(new.sum()) == len(unseen)
        for k, i, n in zip(keys.tolist(), ids.tolist(), new.tolist()):
            if n:
                assert k in unseen and k not in ref
                ref[k] = i
            assert ref[k] == i
    assert index.size == len(ref) and sorted(ref.values()) == list(range(len(ref)))
    probe = np.arange(4000, dtype=np.uint64)
    expected = np.array([ref.get(k, -1) for k in probe.tolist()])
    assert np.array_equal(index.lookup(probe), expected)
    with pytest.raises(OverflowError):
        HashIndex(3).insert(np.arange(4, dtype=np.uint64))


def _walk_edges(room, n, rng, seed_goal=None):
    """Random transitions of the deterministic room (goal fixed): (s, s') cell pairs."""
    cells = room.free_flat
    a = rng.choice(cells, size=n)
    moves = np.array([-room.size, room.size, -1, 1])
    b = a + moves[rng.integers(0, 4, size=n)]
    b = np.where(room.cell_id[b] >= 0, b, a)
    return a, b


def _message(room, a, b, goal):
    g = np.full((a.size, 1), goal)
    coords = lambda c: np.stack([c // room.size, c % room.size, g[:, 0] // room.size, g[:, 0] % room.size], 1)
    return StateEdges(actor_id="t", seq=0, hash_s=state_hash(room.size, a, g), hash_next=state_hash(room.size, b, g),
                      obs=coords(a), next_obs=coords(b))


def test_store_rebuilds_the_exact_graph_without_duplicates():
    room = make_layout("thesis", 16)
    goal = int(room.free_flat[-1])
    store = GraphStore((4,), np.int64, max_states=1000)
    rng = np.random.default_rng(1)
    loops = 0
    for _ in range(40):
        a, b = _walk_edges(room, 500, rng)
        r = store.add(_message(room, a, b, goal))
        loops += r.self_loops
    assert loops > 0 and store.num_states == room.num_free
    exact = adjacency(room)
    assert store.num_edges == exact.nnz // 2
    # every stored edge is a real edge, once
    cid = room.cell_id
    cells = store.obs[:, 0] * room.size + store.obs[:, 1]
    u, v = cid[cells[store.src[: store.num_edges]]], cid[cells[store.dst[: store.num_edges]]]
    assert (exact[u, v] == 1).all()
    assert len({(min(x, y), max(x, y)) for x, y in zip(u, v)}) == store.num_edges


def test_samples_are_uniform_over_distinct_states_not_visits():
    room = make_layout("thesis", 16)
    goal = int(room.free_flat[-1])
    store = GraphStore((4,), np.int64, max_states=1000)
    hot = np.full(5000, room.flat(1, 1))  # one state visited very often
    nb = np.full(5000, room.flat(1, 2))
    store.add(_message(room, hot, nb, goal))
    a, b = _walk_edges(room, 5000, np.random.default_rng(2))
    store.add(_message(room, a, b, goal))
    obs = store.sample_states(50_000, np.random.default_rng(3))
    share = np.mean((obs[:, 0] == 1) & (obs[:, 1] == 1))
    assert share == pytest.approx(1 / store.num_states, rel=0.35)


def test_eviction_is_bounded_counted_and_consistent():
    room = make_layout("thesis", 36)
    store = GraphStore((4,), np.int64, max_states=400, max_edges=600)
    rng = np.random.default_rng(4)
    for goal in room.free_flat[:10]:
        a, b = _walk_edges(room, 600, rng)
        store.add(_message(room, a, b, int(goal)))
        assert store.num_states <= 400 and store.num_edges <= 600
    assert store.evicted_states > 0 and store.evicted_edges > 0
    n = store.num_states
    assert np.unique(store.hashes[:n]).size == n
    assert (store.src[: store.num_edges] < n).all() and (store.dst[: store.num_edges] < n).all()
    # the index still finds every stored state where it is
    assert np.array_equal(store._states.lookup(store.hashes[:n]), np.arange(n))


def test_wrong_observation_shape_is_refused():
    store = GraphStore((4,), np.int64, max_states=100)
    msg = StateEdges(actor_id="t", seq=0, hash_s=np.arange(3, dtype=np.uint64), hash_next=np.arange(3, dtype=np.uint64),
                     obs=np.zeros((3, 5), np.int64), next_obs=np.zeros((3, 5), np.int64))
    with pytest.raises(FieldError, match="obs"):
        store.add(msg)


def test_edges_per_state_matches_the_exact_graph_once_it_is_seen():
    room = make_layout("thesis", 16)
    store = GraphStore((4,), np.int64, max_states=1000)
    assert store.edges_per_state == 0.0  # empty: no division by zero
    rng = np.random.default_rng(5)
    for _ in range(40):
        store.add(_message(room, *_walk_edges(room, 500, rng), int(room.free_flat[-1])))
    assert store.edges_per_state == pytest.approx(adjacency(room).nnz / 2 / room.num_free)
