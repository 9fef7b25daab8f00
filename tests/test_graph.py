import os
import subprocess
import sys
from collections import deque

import numpy as np
import pytest

from actors.fourrooms import (FourRoomsEnv, adjacency, agent_hash, distances, laplacian, make_layout, optimal_steps,
                              state_hash)
from actors.fourrooms.graph import ACTION_DELTAS


@pytest.fixture(params=[("thesis", 16), ("thesis", 36), ("classic", None)])
def room(request):
    return make_layout(*request.param)


def test_adjacency_and_laplacian(room):
    w = adjacency(room)
    assert (w != w.T).nnz == 0
    deg = np.asarray(w.sum(axis=1)).ravel()
    assert deg.min() >= 1 and deg.max() <= 4
    lap = laplacian(room)
    assert np.allclose(np.asarray(lap.sum(axis=1)).ravel(), 0)
    ev = np.linalg.eigvalsh(laplacian(room, normalized=True).toarray())
    assert ev.min() > -1e-9 and ev.max() < 2 + 1e-9


def _bfs(room, source):
    n, cid = room.size, room.cell_id
    dist = np.full(room.num_free, -1)
    dist[cid[source]] = 0
    todo = deque([source])
    while todo:
        cur = todo.popleft()
        for dr, dc in ACTION_DELTAS:
            nxt = cur + dr * n + dc
            if cid[nxt] >= 0 and dist[cid[nxt]] < 0:
                dist[cid[nxt]] = dist[cid[cur]] + 1
                todo.append(nxt)
    return dist


def test_distances_equal_a_plain_bfs(room):
    d = distances(room)
    rng = np.random.default_rng(1)
    for src in rng.choice(room.free_flat, size=5, replace=False):
        assert np.array_equal(d[room.cell_id[src]], _bfs(room, src))
    assert np.array_equal(d, d.T)


def test_distances_equal_scipy_s_shortest_paths_for_every_pair(room):
    from scipy.sparse import csgraph

    d = distances(room)
    want = csgraph.shortest_path(adjacency(room), method="D", unweighted=True)
    assert d.dtype == np.int32 and not d.flags.writeable and np.array_equal(d, want)


def test_following_distances_reaches_the_goal_in_exactly_that_many_steps():
    env = FourRoomsEnv(size=16, mode="stochastic", obs="coords")
    room, d = env.room, distances(env.room)
    for seed in range(30):
        env.reset(seed=seed)
        goal = room.cell_id[env._goals[0]]
        expected = optimal_steps(room, np.array([env._agent]), np.array([env._goals]))[0]
        steps, terminated = 0, False
        while not terminated:
            r, c = env.agent_cell
            here = d[room.cell_id[env._agent], goal]
            targets = [room.cell_id[room.flat(r + dr, c + dc)] for dr, dc in ACTION_DELTAS]
            # the action whose target cell is one step closer
            a = next(a for a, nxt in enumerate(targets) if nxt >= 0 and d[nxt, goal] == here - 1)
            _, reward, terminated, truncated, _ = env.step(a)
            steps += 1
            assert not truncated
        assert reward == 1.0 and steps == expected


def test_optimal_steps_uses_the_nearest_goal():
    room = make_layout("thesis", 16)
    a, g1, g2 = room.flat(1, 1), room.flat(1, 3), room.flat(14, 14)
    assert optimal_steps(room, np.array([a]), np.array([[g2, g1]]))[0] == 2
    with pytest.raises(ValueError, match="free cells"):
        optimal_steps(room, np.array([0]), np.array([[g1]]))


def test_state_hash_has_no_collisions_over_all_n36_states():
    room = make_layout("thesis", 36)
    cells = room.free_flat
    agent = np.repeat(cells, cells.size)
    goal = np.tile(cells, cells.size)
    keep = agent != goal
    h = state_hash(36, agent[keep], goal[keep, None])
    assert h.dtype == np.uint64 and h.size == 1_202_312
    assert np.unique(h).size == h.size


def test_state_hash_ignores_goal_order_and_depends_on_size():
    a = np.array([20, 20])
    assert state_hash(16, a, np.array([[30, 40], [40, 30]]))[0] == state_hash(16, a, np.array([[40, 30], [30, 40]]))[0]
    assert state_hash(16, a[:1], np.array([[30]]))[0] != state_hash(18, a[:1], np.array([[30]]))[0]
    assert state_hash(16, a[:1], np.array([[30]]))[0] != state_hash(16, np.array([30]), np.array([[20]]))[0]


# The hash identifies states across processes and versions, so its values are a
# contract: these were produced by the first version and must never change.
GOLDEN = {(16, 17, 222): 0xE8CF821EB137C01F, (36, 37, 1258): 0xA4CCB14B80DEC975}


def _same_in_every_process(expr: str) -> set[str]:
    """What ``expr`` prints in fresh interpreters under different hash seeds."""
    code = f"import numpy as np; from actors.fourrooms import agent_hash, state_hash; print(int({expr}))"
    outs = set()
    for seed in ("0", "1", "random"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        outs.add(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                                timeout=60, check=True).stdout.strip())
    return outs


@pytest.mark.slow
def test_state_hash_is_stable_across_processes():
    expr = "state_hash(16, np.array([17]), np.array([[222]]))[0]"
    assert _same_in_every_process(expr) == {str(int(state_hash(16, np.array([17]), np.array([[222]]))[0]))}


def test_state_hash_golden_values():
    for (n, agent, goal), value in GOLDEN.items():
        assert int(state_hash(n, np.array([agent]), np.array([[goal]]))[0]) == value


def test_agent_hash_ignores_goals_and_tells_cells_and_sizes_apart():
    room = make_layout("thesis", 36)
    h = agent_hash(36, room.free_flat)
    assert h.dtype == np.uint64 and h.shape == (room.num_free,) and np.unique(h).size == room.num_free
    assert agent_hash(16, [17])[0] != agent_hash(18, [17])[0]
    # states that differ only in their goals: distinct state hashes, one agent hash
    agent, goals = np.array([17, 17, 17]), np.array([[30], [222], [40]])
    assert np.unique(state_hash(16, agent, goals)).size == 3 and np.unique(agent_hash(16, agent)).size == 1
    # it is the state hash of the cell with no goals, so state_hash's golden values vouch for its mixing
    assert np.array_equal(agent_hash(16, agent), state_hash(16, agent, np.zeros((3, 0), np.int64)))


@pytest.mark.timeout(120)
@pytest.mark.slow
def test_agent_hash_is_stable_across_processes():
    assert _same_in_every_process("agent_hash(16, np.array([17]))[0]") == {str(int(agent_hash(16, np.array([17]))[0]))}
