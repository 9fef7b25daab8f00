"""LSPI on state bases (spectral_worker/pvf.py): exactness on the full basis, the policy's failure counts,
the sampled LSTD against the model's, the learned basis from a weights file, and the command."""

import json

import numpy as np
import pytest

from actors.fourrooms import Layout, distances, make_layout
from spectral_worker import pvf
from tests.conftest import run_python

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# a corridor of three cells, 0 | 1 | 2, walls all round (a layout is square)
CORRIDOR = """\
wwwww
w   w
wwwww
wwwww
wwwww
"""


@pytest.fixture(scope="module")
def tiny():
    return pvf.GoalTask.of(8, gamma=0.9)  # the n=8 thesis room, 33 cells


def test_value_iteration_is_gamma_to_the_distance(tiny):
    q = pvf.value_iteration(tiny)
    d = distances(tiny.room)[:, tiny.goal].astype(float)
    s = tiny.states
    np.testing.assert_allclose(q.max(axis=1)[s], tiny.gamma ** (d[s] - 1), rtol=1e-12)
    assert (q[tiny.goal] == 0).all()


@pytest.mark.parametrize("normalized", [True, False])
def test_full_basis_recovers_q_star(tiny, normalized):
    q_star = pvf.value_iteration(tiny)
    f = pvf.orthonormal_features(tiny, pvf.laplacian_basis(tiny.room, normalized))
    assert f.shape[1] == tiny.states.size  # N eigenvectors span the N-1 non-goal cells
    res = pvf.lspi(tiny, f, pvf.model_transitions(tiny))
    assert res.outcome == "converged"
    s = tiny.states
    np.testing.assert_allclose(res.q[s], q_star[s], atol=1e-10)
    fig = pvf.assess(tiny, res.q, res.policy, q_star.max(axis=1))
    assert fig["rel_error"] <= 1e-6 and fig["success"] == 1.0 and fig["start_success"]
    assert fig["false_absorbing"] == 0


def test_five_eigenvectors_leave_false_absorbing_states():
    # the thesis' observation on the n=16 room
    task = pvf.GoalTask.of(16)
    f = pvf.orthonormal_features(task, pvf.laplacian_basis(task.room, True)[:, :5])
    res = pvf.lspi(task, f, pvf.model_transitions(task))
    fig = pvf.assess(task, res.q, res.policy, pvf.value_iteration(task).max(axis=1))
    assert fig["false_absorbing"] > 0 and fig["success"] < 1.0 and fig["rel_error"] > 0.1


def test_false_absorbing_and_success_on_a_hand_built_corridor():
    room = Layout.from_text("corridor", CORRIDOR)
    task = pvf.GoalTask(room, start=0, goal=2)
    up, left, right = 0, 2, 3
    stuck = np.array([left, right, up])  # cell 0 walks into the wall, cell 1 enters the goal
    np.testing.assert_array_equal(pvf.false_absorbing(task, stuck), [0])
    np.testing.assert_array_equal(pvf.reaches_goal(task, stuck), [False, True, True])
    loop = np.array([right, left, up])  # 0 and 1 swap forever: no absorbing cell, no success either
    assert pvf.false_absorbing(task, loop).size == 0
    np.testing.assert_array_equal(pvf.reaches_goal(task, loop), [False, False, True])
    q = np.zeros((3, 4))
    q[1, right] = 1.0
    fig = pvf.assess(task, q, stuck, pvf.value_iteration(task).max(axis=1))
    assert fig["false_absorbing"] == 1 and fig["success"] == 0.5 and not fig["start_success"]


def test_all_up_policy_is_absorbing_exactly_under_walls(tiny):
    up = np.zeros(tiny.room.num_free, dtype=np.int64)
    cells = tiny.room.free_cells
    under_wall = tiny.room.walls[cells[:, 0] - 1, cells[:, 1]]
    under_wall[tiny.goal] = False
    np.testing.assert_array_equal(pvf.false_absorbing(tiny, up), np.flatnonzero(under_wall))


def test_sampled_lspi_agrees_with_the_model(tiny):
    samples = pvf.random_walk_transitions(tiny, 20_000, walkers=8, seed=0)
    assert samples.coverage(tiny) == 1.0
    model = pvf.model_transitions(tiny)
    q_star = pvf.value_iteration(tiny)
    s = tiny.states
    basis = pvf.laplacian_basis(tiny.room, True)
    full = pvf.orthonormal_features(tiny, basis)
    np.testing.assert_allclose(pvf.lspi(tiny, full, samples).q[s], q_star[s], atol=1e-9)
    # on a partial basis the weightings differ (the walk's visits against uniform), so only close
    part = pvf.orthonormal_features(tiny, basis[:, :8])
    a, b = pvf.lspi(tiny, part, model), pvf.lspi(tiny, part, samples)
    fa, fb = (pvf.assess(tiny, r.q, r.policy, q_star.max(axis=1)) for r in (a, b))
    assert fa["success"] == fb["success"] == 1.0
    assert abs(fa["rel_error"] - fb["rel_error"]) < 0.05
    assert np.abs(a.q[s] - b.q[s]).max() < 0.1


def test_sampled_transitions_are_the_models(tiny):
    samples = pvf.random_walk_transitions(tiny, 4_000, walkers=4, seed=1)
    np.testing.assert_array_equal(samples.s2, tiny.next[samples.s, samples.a])
    np.testing.assert_array_equal(samples.terminal, samples.s2 == tiny.goal)
    np.testing.assert_array_equal(samples.r, samples.terminal.astype(float))
    assert samples.count.sum() == 4_000
    again = pvf.random_walk_transitions(tiny, 4_000, walkers=4, seed=1)
    np.testing.assert_array_equal(again.count, samples.count)


def test_kernel_centres_spread_and_cover(tiny):
    order = pvf.kernel_centres(tiny.room)
    assert sorted(order) == list(range(tiny.room.num_free))
    d = distances(tiny.room)
    assert order[1] == int(np.argmax(d[order[0]]))  # the second centre is the farthest from the first
    k = pvf.geodesic_kernels(tiny.room, width=2.0)
    np.testing.assert_allclose(k[order, np.arange(k.shape[1])], 1.0)
    with pytest.raises(ValueError, match="width"):
        pvf.geodesic_kernels(tiny.room, width=0.0)


def test_rank_deficient_basis_is_reduced(tiny):
    b = pvf.laplacian_basis(tiny.room, True)[:, :3]
    f = pvf.orthonormal_features(tiny, np.concatenate([b, b[:, :1] + b[:, 1:2]], axis=1))
    assert f.shape[1] == 3
    np.testing.assert_allclose(f.T @ f, np.eye(3), atol=1e-12)
    assert (f[tiny.goal] == 0).all()
    with pytest.raises(ValueError, match="basis"):
        pvf.orthonormal_features(tiny, b[:-1])


def test_learned_basis_reads_a_weights_file(tmp_path):
    import torch
    from torch import nn

    from actors.fourrooms.observe import Observer
    from nets.spectral import CholeskyLayer, SpectralNetwork
    from plumbing import checkpoint
    from protocol import encode
    from protocol.models import spectral_spec, to_weights

    room = make_layout("thesis", 8)
    torch.manual_seed(0)
    modules = nn.ModuleDict({"net": SpectralNetwork("coords", (2,), 8, 4, (16,)), "chol": CholeskyLayer(4)})
    path = tmp_path / "weights.bin"
    checkpoint.write_bytes(path, encode(to_weights(modules, spectral_spec("coords", (2,), 8, 4, (16,)), 7)))
    y, info = pvf.learned_basis(path, room)
    np.testing.assert_allclose(y, pvf.network_outputs(modules, Observer("coords", room).agent(room.free_flat)),
                               atol=1e-6)
    assert y.shape == (room.num_free, 4) and info["version"] == 7 and info["k"] == 4
    np.testing.assert_allclose(y[:, 0], y[0, 0])  # the constant first output
    with pytest.raises(ValueError, match="n=8"):
        pvf.learned_basis(path, make_layout("thesis", 10))
    (tmp_path / "junk.bin").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="neither"):
        pvf.learned_basis(tmp_path / "junk.bin", room)
    with pytest.raises(ValueError, match="no such file"):
        pvf.learned_basis(tmp_path / "missing.bin", room)


def test_learned_basis_reads_a_worker_checkpoint(tmp_path):
    from plumbing import checkpoint
    from protocol.models import spectral_spec
    from spectral_worker.train import ExactSampler, SpectralConfig, SpectralTrainer

    room = make_layout("thesis", 8)
    sampler = ExactSampler(room, "coords", agent_only=True)
    trainer = SpectralTrainer("coords", (2,), 8, SpectralConfig(k=3, hidden=(16,), state_batch=32, edge_batch=32))
    trainer.step(sampler)
    path = tmp_path / "checkpoint.pt"  # what the worker saves (spectral_worker/service.py)
    checkpoint.save(path, {"spec": spectral_spec("coords", (2,), 8, 3, (16,)).params, "trainer": trainer})
    y, info = pvf.learned_basis(path, room)
    np.testing.assert_allclose(y, trainer.evaluate_on(sampler.obs), atol=1e-6)
    assert info["version"] == 1 and info["k"] == 3


def test_parse_sizes():
    assert pvf.parse_sizes("50,5,full,5", 176) == [5, 50, 176]
    for bad in ("0", "177", "five", ""):
        with pytest.raises(ValueError, match="sizes"):
            pvf.parse_sizes(bad, 176)


def test_cli_help():
    proc = run_python("-m", "spectral_worker.pvf", "--help", timeout=60)
    assert proc.returncode == 0, proc.stderr
    for flag in ("--sizes", "--bases", "--gamma", "--learned", "--kernel-width", "--out"):
        assert flag in proc.stdout


def test_cli_tiny_run(tmp_path, capsys):
    out = tmp_path / "pvf"
    assert pvf.main(["--size", "8", "--sizes", "3,full", "--samples", "2000", "--walkers", "4",
                     "--learn-k", "4", "--learn-iterations", "2", "--learn-batch", "64", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "false absorbing" in printed and "smallest size succeeding" in printed
    result = json.loads((out / "table.json").read_text())
    rows = result["rows"]
    # learned has k=4 outputs: size 3 only; the others 3 and 32, each from the model and from samples
    assert {(r["basis"], r["source"], r["size"]) for r in rows} == {
        *((b, s, n) for b in ("lsym", "comb", "ggk") for s in ("model", "samples") for n in (3, 32)),
        ("learned", "model", 3), ("learned", "samples", 3)}
    for r in rows:
        if r["size"] == 32:
            assert r["rel_error"] <= 1e-6 and r["success"] == 1.0 and r["false_absorbing"] == 0
    assert result["smallest_succeeding"]["lsym/model"] in (3, 32)
    for name in ("values_lsym.png", "values_learned.png", "values_all.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    import rerun.chunk as chunk

    entities = {str(c.entity_path).lstrip("/") for c in chunk.RrdReader(str(out / "pvf.rrd")).stream()}
    assert {"pvf/values/v_star", "pvf/values/lsym/model/32", "pvf/values/learned/samples/3"} <= entities
    # the trained network's weights read back as the same basis
    y, info = pvf.learned_basis(out / "learned_weights.bin", make_layout("thesis", 8))
    assert y.shape == (33, 4) and info["version"] == 2


def test_cli_refuses_bad_flags(tmp_path):
    with pytest.raises(SystemExit, match="--bases"):
        pvf.main(["--size", "8", "--bases", "lsym,fourier", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--goal"):
        pvf.main(["--size", "8", "--goal", "3", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="wall"):
        pvf.main(["--size", "8", "--goal", "0,0", "--out", str(tmp_path)])
