import numpy as np
import pytest
from scipy.sparse import csgraph

from actors.fourrooms import distances, laplacian, make_layout
from actors.fourrooms.layout import Layout, thesis_walls


@pytest.mark.parametrize("n, free", [(16, 177), (36, 1097)])
def test_thesis_free_cell_counts(n, free):
    room = make_layout("thesis", n)
    assert room.num_free == free
    assert room.free_cells.shape == (free, 2)


def test_n36_has_1202312_agent_goal_states():
    n_free = make_layout("thesis", 36).num_free
    assert n_free * (n_free - 1) == 1_202_312


@pytest.mark.parametrize("n", range(8, 42, 2))
def test_any_even_size_is_four_connected_rooms(n):
    room = make_layout("thesis", n)
    inner = n - 2
    assert room.num_free == inner * inner - (2 * inner - 1) + 8  # two crossing walls, four 2-cell doorways
    w = n // 2
    doors_v = np.flatnonzero(~room.walls[1:-1, w]) + 1
    doors_h = np.flatnonzero(~room.walls[w, 1:-1]) + 1
    for doors in (doors_v, doors_h):
        assert doors.size == 4
        runs = np.split(doors, np.flatnonzero(np.diff(doors) != 1) + 1)
        assert [len(r) for r in runs] == [2, 2]
    # closing the doorways splits the free cells into exactly four rooms
    closed = room.walls.copy()
    closed[doors_v, w] = True
    closed[w, doors_h] = True
    n_rooms, _ = csgraph.connected_components(_adjacency_of(closed), directed=False)
    assert n_rooms == 4
    distances(room)  # connected: raises otherwise


def _adjacency_of(walls):
    from actors.fourrooms import adjacency
    return adjacency(Layout("probe", walls))


@pytest.mark.parametrize("bad", [7, 9, 6, 0, -4])
def test_bad_sizes_are_refused(bad):
    with pytest.raises(ValueError, match="even integer >= 8"):
        thesis_walls(bad)


def test_unknown_layout_and_classic_size():
    with pytest.raises(ValueError, match="unknown layout"):
        make_layout("maze", 16)
    with pytest.raises(ValueError, match="13x13"):
        make_layout("classic", 16)


def test_classic_layout_is_sutton_precup_singh():
    room = make_layout("classic", None)
    assert room.size == 13 and room.num_free == 104
    # the four hallway cells of the original map
    hallways = [(3, 6), (6, 2), (7, 9), (10, 6)]
    assert all(room.is_free(*c) for c in hallways)
    closed = room.walls.copy()
    for r, c in hallways:
        closed[r, c] = True
    n_rooms, labels = csgraph.connected_components(_adjacency_of(closed), directed=False)
    assert n_rooms == 4
    assert sorted(np.bincount(labels)) == [20, 25, 25, 30]  # 4x5, 5x5, 5x5, 6x5 rooms


def _spectrum(room, k=10):
    return np.linalg.eigvalsh(laplacian(room).toarray())[:k]


def test_thesis_spectrum_n16_matches_the_thesis():
    ev = _spectrum(make_layout("thesis", 16))
    assert ev[0] == pytest.approx(0, abs=1e-9)
    assert ev[1] == pytest.approx(0.02314, abs=5e-5)
    assert ev[2] == pytest.approx(0.02355, abs=5e-5)
    assert 0.205 <= ev[4] and ev[7] <= 0.216 + 5e-4
    assert ev[8] == pytest.approx(0.302, abs=1e-3)


def test_thesis_spectrum_n36_matches_the_thesis():
    ev = _spectrum(make_layout("thesis", 36))
    assert ev[1] == pytest.approx(0.00288, abs=5e-5)
    assert ev[2] == pytest.approx(0.00288, abs=5e-5)
    assert ev[7] == pytest.approx(0.0356, abs=1e-4)
    assert ev[8] == pytest.approx(0.0434, abs=1e-4)


@pytest.mark.parametrize("layout, size", [("thesis", 16), ("thesis", 20), ("classic", None)])
def test_rotate180(layout, size):
    room = make_layout(layout, size)
    rot = room.rotate180()
    assert np.array_equal(rot.walls, room.walls[::-1, ::-1])
    assert np.array_equal(rot.rotate180().walls, room.walls)
    assert rot.num_free == room.num_free
    assert np.allclose(_spectrum(rot), _spectrum(room), atol=1e-9)
    assert make_layout(layout, size, rotate180=True).name == rot.name


def test_thesis_room_is_not_symmetric_under_rotation():
    room = make_layout("thesis", 16)
    assert not np.array_equal(room.rotate180().walls, room.walls)


def test_layout_validation():
    with pytest.raises(ValueError, match="square"):
        Layout("x", np.ones((3, 4), bool))
    walls = np.ones((5, 5), bool)
    walls[2, 0] = False
    with pytest.raises(ValueError, match="outer border"):
        Layout("x", walls)


def test_text_round_trip():
    room = make_layout("thesis", 10)
    assert np.array_equal(Layout.from_text("t", room.to_text()).walls, room.walls)
