import numpy as np
import pytest

from actors.fourrooms import make_layout
from spectral_worker.heatmaps import align, from_grid, log_heatmaps, plot_eigenvectors, render_rgb, to_grid
from spectral_worker.spectrum import exact_spectrum
from tests.conftest import run_python

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("rotate", [False, True])
def test_grid_round_trip_and_walls(rotate):
    room = make_layout("thesis", 16, rotate180=rotate)
    v = np.random.default_rng(0).normal(size=room.num_free)
    g = to_grid(room, v)
    assert g.shape == (16, 16)
    assert np.array_equal(np.isnan(g), room.walls)
    np.testing.assert_array_equal(from_grid(room, g), v)
    r, c = room.free_cells[5]
    assert g[r, c] == v[5]
    stacked = to_grid(room, np.stack([v, 2 * v], axis=1))
    assert stacked.shape == (2, 16, 16)
    np.testing.assert_array_equal(stacked[1], 2 * g)
    with pytest.raises(ValueError):
        to_grid(room, v[:-1])


def test_rotation_maps_grid_by_180_degrees():
    room = make_layout("thesis", 16)
    rot = room.rotate180()
    v = np.arange(room.num_free, dtype=float)
    # cell id i of the rotated room is cell N-1-i of the room (row-major order reversed)
    np.testing.assert_array_equal(to_grid(rot, v[::-1]), to_grid(room, v)[::-1, ::-1])


def test_align_recovers_exact_vectors_from_rotations_in_degenerate_groups():
    room = make_layout("thesis", 16)
    spec = exact_spectrum(room)
    d = 8
    exact = spec.vectors[:, :d]
    groups = [g for g in spec.groups if g.start < d]
    assert any(len(g) > 1 for g in groups)  # λ2, λ3 and λ5..λ8 are near-degenerate at n=16
    rng = np.random.default_rng(3)
    mixed = exact.copy()
    for g in groups:
        idx = [j for j in g if j < d]
        q, _ = np.linalg.qr(rng.normal(size=(len(idx), len(idx))))
        mixed[:, idx] = exact[:, idx] @ q
    mixed *= rng.choice([-1.0, 1.0], size=d) * rng.uniform(0.5, 3.0, size=d)  # sign and scale too
    assert np.abs(mixed / np.linalg.norm(mixed, axis=0) - exact).max() > 0.1
    np.testing.assert_allclose(align(mixed, spec.vectors, spec.groups), exact, atol=1e-10)


def test_align_flips_signs_only_for_distinct_eigenvalues():
    exact = np.eye(4)
    learned = exact * np.array([1.0, -2.0, 3.0, -1.0])
    out = align(learned, exact, [range(0, 1), range(1, 2), range(2, 3), range(3, 4)])
    np.testing.assert_allclose(out, exact)


def test_png_is_written(tmp_path):
    room = make_layout("thesis", 16)
    spec = exact_spectrum(room)
    noisy = spec.vectors[:, :6] + 0.01 * np.random.default_rng(0).normal(size=(room.num_free, 6))
    learned = align(noisy, spec.vectors, spec.groups)
    rot = room.rotate180()
    spec_rot = exact_spectrum(rot)
    path = plot_eigenvectors([(room.name, room, spec.vectors, learned),
                              (rot.name, rot, spec_rot.vectors, align(spec_rot.vectors[:, :6], spec_rot.vectors,
                                                                      spec_rot.groups))],
                             [1, 2, 4], tmp_path / "sub" / "eig.png", title="test")
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 1000
    from PIL import Image

    with Image.open(path) as im:
        im.verify()


def test_render_rgb_greys_walls():
    room = make_layout("thesis", 16)
    rgb = render_rgb(to_grid(room, np.linspace(-1, 1, room.num_free)))
    assert rgb.shape == (16, 16, 3) and rgb.dtype == np.uint8
    assert (rgb[room.walls] == 128).all()


def test_rerun_logging_writes_rrd(tmp_path):
    from plumbing.telemetry import Telemetry

    room = make_layout("thesis", 16)
    spec = exact_spectrum(room)
    tel = Telemetry("heatmap-test", "heatmaps", "spectral", sink="save", run_dir=tmp_path)
    n = log_heatmaps(tel, room.name, room, spec.vectors, spec.vectors[:, :5], [2, 4], update=7)
    tel.close()
    assert n == 4 and tel.failures == 0
    assert tel.path.exists() and tel.path.stat().st_size > 0
    import rerun.chunk as chunk

    entities = {str(c.entity_path).lstrip("/") for c in chunk.RrdReader(str(tel.path)).stream()}
    assert f"spectral/heatmaps/{room.name}/v3/exact" in entities
    assert f"spectral/heatmaps/{room.name}/v5/learned" in entities


def test_log_heatmaps_with_telemetry_off_is_a_no_op():
    from plumbing.telemetry import Telemetry

    room = make_layout("thesis", 16)
    spec = exact_spectrum(room)
    assert log_heatmaps(Telemetry("x", "p", "e", sink="off"), room.name, room, spec.vectors, spec.vectors, [1]) == 0


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_cli_writes_pngs(tmp_path):
    proc = run_python("-m", "spectral_worker.heatmaps", "--size", "8", "--iterations", "2", "--k", "4",
                      "--out", str(tmp_path), timeout=170)
    assert proc.returncode == 0, proc.stderr
    printed = [line for line in proc.stdout.splitlines() if line.endswith(".png")]
    assert len(printed) == 3
    for line in printed:
        assert open(line, "rb").read(8) == PNG_MAGIC
    assert (tmp_path / "heatmaps.rrd").stat().st_size > 0
