"""LSPI on state bases (spectral_worker/pvf.py): exactness on the full basis, the policy's failure counts,
the sampled LSTD against the model's, the learned basis from a weights file, and the command."""

import json

import numpy as np
import pytest

from actors.fourrooms import Layout, adjacency, distances, make_layout
from spectral_worker import learned_basis, pvf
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
    y, info = learned_basis.read_file(path, room)
    outputs = learned_basis.network_outputs(modules, Observer("coords", room).agent(room.free_flat))
    np.testing.assert_allclose(y, outputs, atol=1e-6)
    assert y.shape == (room.num_free, 4) and info["version"] == 7 and info["k"] == 4 and info["laplacian"] == "comb"
    np.testing.assert_allclose(y[:, 0], y[0, 0])  # the constant first output
    # a network whose states were drawn by degree learns L_sym's basis divided by √d
    spec = spectral_spec("coords", (2,), 8, 4, (16,))
    spec.params["states"] = "degree"
    checkpoint.write_bytes(tmp_path / "sym.bin", encode(to_weights(modules, spec, 7)))
    y, info = learned_basis.read_file(tmp_path / "sym.bin", room)
    degree = np.asarray(adjacency(room).sum(axis=1)).ravel()
    np.testing.assert_allclose(y, np.sqrt(degree)[:, None] * outputs, atol=1e-6)
    assert info["laplacian"] == "lsym"
    with pytest.raises(ValueError, match="n=8"):
        learned_basis.read_file(path, make_layout("thesis", 10))
    (tmp_path / "junk.bin").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="neither"):
        learned_basis.read_file(tmp_path / "junk.bin", room)
    with pytest.raises(ValueError, match="no such file"):
        learned_basis.read_file(tmp_path / "missing.bin", room)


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
    y, info = learned_basis.read_file(path, room)
    np.testing.assert_allclose(y, trainer.evaluate_on(sampler.obs), atol=1e-6)
    assert info["version"] == 1 and info["k"] == 3


def test_degree_drawn_states_repeat_each_cell_by_its_degree():
    from spectral_worker.train import ExactSampler

    room = make_layout("thesis", 8)
    sampler = ExactSampler(room, "coords", agent_only=True, shuffled=True, states="degree")
    degree = np.asarray(adjacency(room).sum(axis=1)).ravel()
    assert sampler.state_pool_size == degree.sum()
    drawn = sampler.sample_states(sampler.state_pool_size, np.random.default_rng(0))  # one shuffled pass
    cells = room.cell_id[drawn[:, 0] * room.size + drawn[:, 1]]
    np.testing.assert_array_equal(np.bincount(cells, minlength=room.num_free), degree)
    with pytest.raises(ValueError, match="states"):
        ExactSampler(room, "coords", agent_only=True, states="visits")


@pytest.mark.parametrize("laplacian", ["comb", "lsym"])
def test_each_state_draw_is_minimised_by_its_laplacians_eigenvectors(laplacian):
    # the thesis objective over one full pass: the exact basis of the Laplacian a draw is for beats the other's
    import torch

    from nets.spectral import sequential_quotient
    from spectral_worker.train import ExactSampler

    room, k = make_layout("thesis", 8), 6
    sampler = ExactSampler(room, "coords", agent_only=True, shuffled=True,
                           states=learned_basis.STATE_DRAWS[laplacian])
    scale = learned_basis.degree_scale(room)[:, None]
    candidates = {"comb": pvf.laplacian_basis(room, False)[:, :k],
                  "lsym": pvf.laplacian_basis(room, True)[:, :k] / scale}  # its network's outputs, before √d
    drawn = sampler.sample_states(sampler.state_pool_size, np.random.default_rng(0))  # one pass: each state by degree
    pool = room.cell_id[drawn[:, 0] * room.size + drawn[:, 1]]

    def objective(f):
        f = torch.as_tensor(f)
        return float(sequential_quotient(f[pool], f[sampler.src], f[sampler.dst], sampler.edges_per_state)[0])

    other = "lsym" if laplacian == "comb" else "comb"
    assert objective(candidates[laplacian]) < objective(candidates[other])


def test_training_is_seeded_and_cached(tmp_path):
    room = make_layout("thesis", 8)
    t = learned_basis.Training("lsym", k=3, iterations=2, batch=32, obs="coords", hidden=(16,))
    first, info = learned_basis.cached(room, t, tmp_path / "a")
    again, _ = learned_basis.cached(room, t, tmp_path / "b")
    np.testing.assert_array_equal(first, again)  # same seed, same weights
    assert not info["cached"] and info["training"]["laplacian"] == "lsym"
    frame = tmp_path / "a" / (t.cache_name() + ".bin")
    stamp = frame.stat().st_mtime_ns
    read, info = learned_basis.cached(room, t, tmp_path / "a")
    assert info["cached"] and frame.stat().st_mtime_ns == stamp  # read back, not trained again
    np.testing.assert_allclose(read, first, atol=1e-6)
    other = learned_basis.Training("lsym", k=3, iterations=2, batch=32, obs="coords", hidden=(16,), seed=1)
    assert other.cache_name() != t.cache_name()
    assert not np.allclose(learned_basis.cached(room, other, tmp_path / "a")[0], first)


@pytest.mark.parametrize("laplacian", ["comb", "lsym"])
def test_the_ritz_step_turns_a_mixed_basis_into_the_first_eigenvectors(tiny, laplacian):
    exact = pvf.laplacian_basis(tiny.room, normalized=laplacian == "lsym")[:, :10]
    rng = np.random.default_rng(3)
    mixing = np.eye(10)
    mixing[0, 1:] = rng.normal(size=9)  # the constant (√d for L_sym) into the rest, as a network's raw outputs
    mixing[1:, 1:] = rng.normal(size=(9, 9))  # every column a blend of all nine: no first s span the right ones
    mixed = exact @ mixing
    assert pvf.subspace_similarity(mixed[:, :5], exact[:, :5]) < 0.95
    y = learned_basis.ritz_basis(mixed, tiny.room, laplacian)
    for size in (3, 5, 10):
        assert pvf.subspace_similarity(y[:, :size], exact[:, :size]) == pytest.approx(1.0, abs=1e-9)
    data, v_star = pvf.model_transitions(tiny), pvf.value_iteration(tiny).max(axis=1)
    for size in (3, 5):  # the same LSPI figures as the exact basis of that size
        got, want = (pvf.lspi(tiny, pvf.orthonormal_features(tiny, b[:, :size]), data) for b in (y, exact))
        a, b = pvf.assess(tiny, got.q, got.policy, v_star), pvf.assess(tiny, want.q, want.policy, v_star)
        assert a["success"] == b["success"] and a["rel_error"] == pytest.approx(b["rel_error"], rel=1e-6)
    with pytest.raises(ValueError, match="rank"):
        learned_basis.ritz_basis(np.repeat(exact[:, :3], 2, axis=1), tiny.room, laplacian)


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
    flags = ["--size", "8", "--sizes", "3,full", "--samples", "2000", "--walkers", "4", "--learn-obs", "coords",
             "--learn-k", "4", "--learn-iterations", "2", "--learn-batch", "64", "--learn-hidden", "16",
             "--learn-curve", "1", "--out", str(out)]
    assert pvf.main(flags) == 0
    printed = capsys.readouterr().out
    assert "false absorbing" in printed and "smallest size succeeding" in printed
    result = json.loads((out / "table.json").read_text())
    rows = result["rows"]
    # the networks have k=4 outputs: size 3 only; the others 3 and 32, each from the model and from samples
    assert {(r["basis"], r["source"], r["size"]) for r in rows} == {
        *((b, s, n) for b in ("lsym", "comb", "ggk") for s in ("model", "samples") for n in (3, 32)),
        *((b, s, 3) for b in pvf.LEARNS for s in ("model", "samples"))}
    for r in rows:
        if r["size"] == 32:
            assert r["rel_error"] <= 1e-6 and r["success"] == 1.0 and r["false_absorbing"] == 0
        # the learned bases carry their columns' similarity to the exact eigenvectors they learn
        assert (r["subspace"] is None) == (r["basis"] not in pvf.LEARNS)
    room8 = make_layout("thesis", 8)
    for r in rows:
        if r["basis"] not in pvf.LEARNS:
            continue
        net = result["bases"][r["basis"]]["networks"][0]
        laplacian = pvf.LEARNS[r["basis"]]
        y = learned_basis.read_file(net["source"], room8)[0]
        if r["basis"] in pvf.RITZ:  # the Ritz vectors' first columns, against the Laplacian the network learns
            y = learned_basis.ritz_basis(y, room8, laplacian)
        exact = pvf.laplacian_basis(room8, normalized=laplacian == "lsym")
        assert r["subspace"] == pytest.approx(pvf.subspace_similarity(y[:, :3], exact[:, :3]), abs=1e-6)
        if r["basis"] not in pvf.RITZ:  # what --learn-curve measured at the network's last iteration
            assert r["subspace"] == pytest.approx(net["curve"][-1]["sizes"]["3"]["subspace"], abs=1e-6)
    assert result["smallest_succeeding"]["lsym/model"] in (3, 32)
    for name in ("values_lsym.png", "values_learned.png", "values_all.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    import rerun.chunk as chunk

    entities = {str(c.entity_path).lstrip("/") for c in chunk.RrdReader(str(out / "pvf.rrd")).stream()}
    assert {"pvf/values/v_star", "pvf/values/lsym/model/32", "pvf/values/learned/samples/3"} <= entities
    for name, laplacian in pvf.LEARNS.items():
        (net,) = result["bases"][name]["networks"]
        assert not net["cached"] and [c["iteration"] for c in net["curve"]] == [1, 2]
        assert set(net["curve"][-1]["sizes"]) == {"3"}
        # the trained network's weights read back as the same basis
        y, info = learned_basis.read_file(net["source"], make_layout("thesis", 8))
        assert y.shape == (33, 4) and info["version"] == 2 and info["laplacian"] == laplacian
    # a second run, elsewhere, reads the saved networks back (--learn-dir) and gives the same table
    other = tmp_path / "other"
    assert pvf.main([*flags, "--samples", "0", "--rerun", "off", "--bases", ",".join(pvf.LEARNS),
                     "--out", str(other), "--learn-dir", str(out)]) == 0
    assert not list(other.glob("learned_*"))
    again = json.loads((other / "table.json").read_text())
    assert all(again["bases"][name]["networks"][0]["cached"] for name in pvf.LEARNS)
    assert again["rows"] == [r for r in rows if r["source"] == "model" and r["basis"] in pvf.LEARNS]


def test_cli_refuses_bad_flags(tmp_path):
    with pytest.raises(SystemExit, match="--bases"):
        pvf.main(["--size", "8", "--bases", "lsym,fourier", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--goal"):
        pvf.main(["--size", "8", "--goal", "3", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="wall"):
        pvf.main(["--size", "8", "--goal", "0,0", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--learn-iterations"):
        pvf.main(["--size", "8", "--sizes", "3", "--learn-k", "4,8,full", "--learn-iterations", "1,2",
                  "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--learn-k"):
        pvf.main(["--size", "8", "--sizes", "3", "--learn-k", "1", "--out", str(tmp_path)])


@pytest.mark.timeout(60)
def test_live_asks_the_workers_now_once(tmp_path, port):
    # a fake spectral worker in this process: a peer session listening on a free port, serving a frame
    from torch import nn

    from nets.spectral import CholeskyLayer, SpectralNetwork
    from plumbing.responder import Responder
    from protocol import encode
    from protocol.keys import Keys
    from protocol.models import spectral_spec, to_weights
    from protocol.session import ZenohSettings

    endpoint = f"tcp/127.0.0.1:{port}"
    modules = nn.ModuleDict({"net": SpectralNetwork("coords", (2,), 8, 4, (16,)), "chol": CholeskyLayer(4)})
    frame = encode(to_weights(modules, spectral_spec("coords", (2,), 8, 4, (16,)), 41))
    worker = ZenohSettings(mode="peer", connect=(), listen=(endpoint,)).open()
    now = Responder(worker, Keys("pvf-test").weights_now("spectral"), lambda: frame)
    try:
        out = tmp_path / "pvf"
        flags = ["--size", "8", "--sizes", "3", "--samples", "0", "--bases", "learned", "--rerun", "off",
                 "--out", str(out), "--run-id", "pvf-test", "--connect", endpoint]
        assert pvf.main([*flags, "--live"]) == 0
        assert now.served == 1
        result = json.loads((out / "table.json").read_text())
        (live,) = result["bases"]["learned"]["networks"]
        assert live["source"] == "eigenhrl/pvf-test/weights/spectral/now" and live["version"] == 41
        assert live["laplacian"] == "comb" and not list(out.glob("learned_*.bin"))  # nothing trained here
        with pytest.raises(SystemExit, match="no reply on eigenhrl/other/weights/spectral/now"):
            pvf.main([*flags, "--live", "--run-id", "other", "--live-timeout", "0.5"])
    finally:
        now.close()
        worker.close()


def test_networks_wider_than_the_room_become_the_full_one():
    # the default 20,64,full on a room of 30 non-goal cells: 64 outputs cannot be independent there
    args = pvf.build_parser().parse_args(["--learn-k", "20,64,full", "--learn-iterations", "5,6,7"])
    plan = pvf.LearnPlan.of(args, 30)
    assert (plan.ks, plan.iterations) == ([20, 30], [5, 6])
    wide = pvf.LearnPlan.of(args, 176)
    assert (wide.ks, wide.iterations) == ([20, 64, 176], [5, 6, 7])
