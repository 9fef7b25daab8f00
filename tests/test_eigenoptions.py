"""Eigenoptions (learner/eigenoptions.py): exact eigenfunctions, intrinsic rewards, on-option advantages, and
options that learn to climb them."""

import copy
import functools

import numpy as np
import pytest
import torch

from actors.fourrooms import FourRoomsVectorEnv, laplacian, make_layout
from actors.fourrooms.graph import distances
from actors.fourrooms.observe import Observer
from actors.rollout import Rollout
from learner import eigenoptions as eo
from learner.config import TrainConfig
from learner.trainer import Trainer
from tests.conftest import flat_parameters as _params

ROOM = make_layout("thesis", 8)


def test_closed_eigenoptions_are_never_chosen_and_open_ones_are():
    from nets.policy import build_model
    from protocol.models import policy_spec

    model = build_model(policy_spec("coords", (4,), 8, 6, option_duration=8, eigenoptions=4))
    x = model.preprocess(np.array([[1, 1, 6, 6], [3, 2, 1, 5]]))
    model.close_eigenoptions()
    p = model.gate_logp(x).exp()
    assert (p[:, 2:] == 0).all() and torch.allclose(p.sum(1), torch.ones(2))
    assert model.open_options.tolist() == [True, True, False, False, False, False]
    lp = model.gate_logp(x)
    assert torch.isfinite((lp.exp() * lp).sum())  # entropies and KLs stay finite
    model.close_eigenoptions(False)
    assert (model.gate_logp(x).exp()[:, 2:] > 0.1).all() and "closed" in model.state_dict()


def test_the_exact_table_holds_scaled_laplacian_eigenvectors_with_a_fixed_sign():
    table = eo.exact_table(ROOM, 3)
    phi = table[ROOM.free_flat].astype(np.float64)
    assert np.allclose(phi.mean(0), 0, atol=1e-6) and np.allclose(phi.std(0), 1, atol=1e-5)
    clear = (np.abs(phi) > 1e-6).argmax(0)  # φ_3 is 0 at the first free cell, on its nodal line
    assert (phi[clear, np.arange(3)] > 0).all() and clear[0] == 0  # positive at the first cell where non-zero
    assert np.allclose(table[~np.isin(np.arange(64), ROOM.free_flat)], 0)
    lap = laplacian(ROOM).toarray()
    values = np.linalg.eigvalsh(lap)
    for i in range(3):  # L φ_i = λ_{i+1} φ_i: the smoothest non-constant ones, in order
        assert np.allclose(lap @ phi[:, i], values[i + 1] * phi[:, i], atol=1e-4)
    with pytest.raises(ValueError, match="eigenfunctions"):
        eo.exact_table(ROOM, 0)


def test_the_sign_of_phi_does_not_hang_on_rounding_noise_at_the_first_cell():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(30, 2))
    f[0, 1] = 0.0  # the second function's first cell on a nodal line
    noisy = [f.copy(), f.copy()]
    noisy[0][0, 1], noisy[1][0, 1] = 1e-13, -1e-13
    a, b = eo.normalise_columns(noisy[0]), eo.normalise_columns(noisy[1])
    assert np.allclose(a, b) and np.allclose(np.abs(a), np.abs(eo.normalise_columns(-f)))
    assert a[0, 0] > 0 and a[np.flatnonzero(np.abs(a[:, 1]) > 1e-6)[0], 1] > 0
    # n=36: φ_3 is about 1e-13 at the top-left corner; the table's sign is that of the next cell, (0, 1)
    room = make_layout("thesis", 36)
    phi = eo.exact_table(room, 2)[room.free_flat]
    assert abs(phi[0, 1]) < 1e-6 and phi[1, 1] > 1e-3 and phi[0, 0] > 0


@pytest.mark.parametrize("kind", ["coords", "onehot", "rgb"])
def test_cells_are_read_back_from_every_kind_of_observation(kind):
    rng = np.random.default_rng(0)
    picks = np.stack([rng.choice(ROOM.free_flat, 2, replace=False) for _ in range(20)])
    obs = Observer(kind, ROOM)(picks[:, 0], picks[:, 1:])
    assert (eo.cells(obs, kind, 8) == picks[:, 0]).all()
    assert (eo.cells(obs, kind, 8, which="goal") == picks[:, 1]).all()


def _walk(kind="onehot", t_len=40, b=6, max_steps=12, seed=1):
    env = FourRoomsVectorEnv(num_envs=b, size=8, mode="stochastic", obs=kind, max_steps=max_steps)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rec = {k: [] for k in ("obs", "actions", "rewards", "terminated", "truncated", "agent", "next_agent")}
    for _ in range(t_len):
        a = rng.integers(4, size=b)
        before = env.agent
        rec["obs"].append(obs)
        obs, r, term, trunc, info = env.step(a)
        after = env.agent
        if "final_agent" in info:
            after[info["_final_agent"]] = info["final_agent"][info["_final_agent"]]
        for k, v in zip(("actions", "rewards", "terminated", "truncated", "agent", "next_agent"),
                        (a, r, term, trunc, before, after)):
            rec[k].append(v)
    arrays = {k: np.stack(v) for k, v in rec.items()}
    zeros = np.zeros((t_len, b))
    rollout = Rollout(obs=arrays["obs"], actions=arrays["actions"], options=zeros.astype(np.int64),
                      decisions=zeros.astype(bool), rewards=arrays["rewards"], terminated=arrays["terminated"],
                      truncated=arrays["truncated"], logp_action=zeros, logp_option=zeros, bootstrap_obs=obs,
                      bootstrap_option=np.zeros(b, np.int64), bootstrap_decision=np.zeros(b, bool))
    return rollout, arrays


@pytest.mark.parametrize("kind", ["coords", "onehot", "rgb"])
def test_intrinsic_rewards_are_the_change_of_phi_along_each_step(kind):
    rollout, arrays = _walk(kind)
    assert arrays["terminated"].any() and arrays["truncated"].any()  # both kinds of episode end are covered
    table = eo.exact_table(ROOM, 2)
    r = eo.intrinsic_rewards(rollout, table, kind, 8)
    want = table[arrays["next_agent"]] - table[arrays["agent"]]
    cut = arrays["truncated"]
    assert np.allclose(r[~cut], want[~cut], atol=1e-6) and np.allclose(r[cut], 0)
    signed = eo.signed_rewards(r)
    assert signed.shape[-1] == 4 and np.allclose(signed[..., 2:], -signed[..., :2])


def test_on_option_gae_runs_over_one_execution_of_the_option_only():
    g, lam = 0.9, 0.5
    rewards = np.array([[1.0, 0], [2, 0], [4, 0], [8, 0], [16, 0]])[:, None, :]  # (T=5, B=1, E=2)
    values = np.array([[0.5, 9], [0.25, 9], [0.0, 9], [1.0, 9], [3.0, 9]])[:, None, :]
    boot = np.array([[2.0, 9]])
    options = np.array([0, 0, -1, 0, 0])[:, None]  # eigenoption 0 twice, a task option, eigenoption 0 again
    decisions = np.array([1, 0, 1, 1, 0], bool)[:, None]
    done = np.zeros((5, 1), bool)

    def run(bootstrap_decision, done=done):
        return eo.on_option_gae(rewards, values, boot, options, decisions, np.array([bootstrap_decision]), done,
                                g, lam)
    adv, ret = run(False)
    d1 = 2 - 0.25  # its execution ends where the gate chooses next: no value beyond
    d0 = 1 + g * 0.25 - 0.5
    d4 = 16 + g * 2.0 - 3.0  # the execution goes on after the rollout: bootstrapped
    d3 = 8 + g * 3.0 - 1.0
    assert adv[:, 0] == pytest.approx([d0 + g * lam * d1, d1, 0.0, d3 + g * lam * d4, d4])
    assert ret[:, 0] == pytest.approx([d0 + g * lam * d1 + 0.5, d1 + 0.25, 0.0, d3 + g * lam * d4 + 1.0, d4 + 3.0])
    adv, _ = run(True)  # the gate chooses right after the rollout
    assert adv[4, 0] == pytest.approx(16 - 3.0)
    ended = done.copy()
    ended[0, 0] = True  # an episode end cuts the execution
    adv, _ = run(False, ended)
    assert adv[0, 0] == pytest.approx(1 - 0.5)


def test_a_greedy_step_raises_its_return_where_it_climbs_its_signed_phi():
    """φ = the cell's column: +φ's return rises stepping right, −φ's stepping left, nothing else raises it."""
    n, free = ROOM.size, ROOM.free_flat
    phi = (np.arange(n * n) % n).astype(np.float32)[:, None]
    c = free.size
    right, up, left = (np.full((1, c), a) for a in (3, 0, 2))  # actors.fourrooms.ACTION_DELTAS' order
    for greedy, want in ((right, [1.0, 0.0]), (up, [0.0, 0.0]), (left, [0.0, 1.0])):
        assert eo.raising_shares(np.stack([greedy, greedy]), phi, ROOM).tolist() == want
    # +φ's cells are those with a free cell to their right; a wall there leaves the agent in place
    climbs = ~ROOM.walls.ravel()[free + 1]
    assert 0 < climbs.sum() < c
    alternate = np.where(np.arange(c) % 2 == 0, 3, 0)[None].repeat(2, 0)  # right on even cells, up on odd
    share = eo.raising_shares(np.stack([alternate, np.concatenate([left, up])]), phi, ROOM)
    assert share[0] == pytest.approx((np.arange(c) % 2 == 0)[climbs].mean()) and share[1] == 0.5  # −φ: 1 of 2 goals

    exact = eo.exact_table(ROOM, 2)  # hill-climbing the exact φ raises it wherever some step does
    signed, moves = eo.signed_rewards(exact), eo._moves(ROOM)
    climb = np.stack([(signed[moves, e] - signed[free, e][:, None]).argmax(1)[None] for e in range(4)])
    assert eo.raising_shares(climb, exact, ROOM).tolist() == [1.0] * 4


def test_peaks_are_the_cells_where_no_step_raises_the_signed_phi():
    """φ = the cell's column: +φ peaks where a wall is to the right, −φ where one is to the left."""
    n, free = ROOM.size, ROOM.free_flat
    phi = (np.arange(n * n) % n).astype(np.float32)[:, None]
    top = eo.peaks(phi, ROOM)
    walls = ROOM.walls.ravel()
    assert top.shape == (n * n, 2) and not top[walls].any()
    assert (top[free, 0] == walls[free + 1]).all() and (top[free, 1] == walls[free - 1]).all()
    exact = eo.exact_table(ROOM, 1)  # each signed φ_2 peaks at its argmax
    signed = eo.signed_rewards(exact)
    assert all(eo.peaks(exact, ROOM)[free[np.argmax(signed[free, e])], e] for e in range(2))


def test_an_eigenoption_learns_from_its_steps_off_its_peaks_only():
    cfg = TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=32, batch_steps=2048, options=2,
                      eigenoptions="exact", eigenfunctions=1, seed=0)
    t = Trainer(cfg)
    rollout = t.actor.collect(cfg.rollout_length)
    part = t.learner.prepare(rollout)
    at = eo.cells(rollout.obs.reshape(-1, 4), "coords", 8)
    opts = rollout.options.reshape(-1)
    eigen = opts >= 2
    at_peak = eigen & t.learner.peaks[at, np.maximum(opts - 2, 0)]
    assert at_peak.any() and (eigen & ~at_peak).any()  # the batch has both kinds of eigenoption step
    assert (part["learn"] == ~at_peak).all()  # every task-option step counts, and eigenoption steps off a peak
    plain = Trainer(TrainConfig(**{**cfg.to_dict(), "eigenoptions": "none"}))
    assert plain.learner.prepare(plain.actor.collect(8))["learn"].all()


@functools.cache
def trained(seed: int, stop: str = "tau", updates: int = 60, settings: tuple = ()):
    """n=8 stochastic coords, m=1: options 0-1 are the task's, 2 climbs φ_2 (the first non-constant
    eigenvector) and 3 descends it; 60 updates (or ``updates``), once per seed and ``settings`` (TrainConfig
    (name, value) pairs) for the module's tests."""
    cfg = TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=32, batch_steps=1024, total_steps=200_000,
                      eval_episodes=32, options=2, eigenoptions="exact", eigenfunctions=1, max_kl=0.02, seed=seed,
                      eigen_stop=stop, **dict(settings))
    t = Trainer(cfg)
    before = t.evaluate()
    for _ in range(updates):
        stats = t.train_update()
    return t, before, stats


def walk_ratios(model, room, option: int, phi_e: np.ndarray) -> list[tuple[float, float]]:
    """Per fixed goal, the drawn walk of ``option`` from every cell to the argmax of ``phi_e`` (n*n,): its exact
    expected steps over the shortest path's, summed over the cells, and the worst cell's."""
    top = room.free_flat[np.argmax(phi_e[room.free_flat])]
    shortest = distances(room)[room.cell_id[top]].astype(float)
    away = shortest > 0
    out = []
    for goal in eo.fixed_goals(room):
        x = model.preprocess(Observer("coords", room)(room.free_flat, np.full((room.free_flat.size, 1), goal)))
        with torch.no_grad():
            probs = model.option_logp(x, option).exp().double().numpy()
        steps = eo.hitting_steps(probs, room, top)
        out.append((steps[away].sum() / shortest[away].sum(), (steps[away] / shortest[away]).max()))
    return out


@pytest.mark.slow
def test_eigenoptions_join_the_gate_and_learn_to_climb_their_eigenfunction():
    t, before, stats = trained(0)
    assert t.model.k == 4 and t.model.spec.params["options"] == 4
    assert min(stats[f"usage{o}"] for o in range(4)) > 0.02  # the gate keeps picking every option
    after = t.evaluate()
    shares = [(before[f"eigen{j}.optimal"], after[f"eigen{j}.optimal"]) for j in range(2)]
    raises = [(before[f"eigen{j}.raises"], after[f"eigen{j}.raises"]) for j in range(2)]
    # the share of cells where the greedy action is optimal for the eigenpurpose: +φ_2 learns it in these 60
    # updates; −φ_2, which the gate picks less here, gets better but slower
    assert shares[0][1] >= 0.9 > shares[0][0] and shares[1][1] > shares[1][0] + 0.1, shares
    # the measure, the share of cells whose greedy step climbs: at its target (0.9) for +φ_2
    assert raises[0][1] >= 0.9 > raises[0][0] and raises[1][1] > raises[1][0] + 0.1, raises
    with pytest.raises(ValueError, match="trhpo"):
        TrainConfig(algo="trpo", eigenoptions="exact")


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_plus_phi2_eigenoption_walks_to_the_argmax_of_phi2_from_every_cell(seed):
    """From every cell, whatever the goal in the observation, acting as the actors do (drawing its actions),
    the +φ_2 eigenoption reaches the argmax of φ_2 in a few times the shortest path's steps, on each of 3
    seeds: exact expected steps (eo.hitting_steps). The untrained option takes about 28× the shortest steps
    on average and 64× from the worst cell; its greedy argmax is no measure, as one near tie beside the
    argmax makes a loop that the drawn actions leave."""
    t, option = trained(seed)[0], 2
    room, phi = t.env.room, t.learner.phi[:, 0]
    untrained = Trainer(t.cfg).model
    for (mean, worst), (mean0, _) in zip(walk_ratios(t.model, room, option, phi),
                                         walk_ratios(untrained, room, option, phi)):
        assert mean <= 2.5 and worst <= 10 and mean0 > 10, (mean, worst, mean0)


@pytest.mark.slow
@pytest.mark.parametrize("settings", [(), (("eigen_view", "agent"),)], ids=["defaults", "agent-view"])
def test_every_eigenoption_climbs_from_nine_cells_in_ten_with_the_default_entropy_weight(settings):
    """The issue's option-quality target on n=8 with exact φ: after 150 updates both eigenoptions' greedy steps
    climb in at least 90% of their cells, with the whole observation (the default) or the agent's part, where
    entropy weight 0.01, the default up to stop 42, left −φ_2 at 0.78–0.99 on seeds 0–4 (docs/results.md,
    "Option quality"); and each one's drawn walk reaches its maximum in at most twice the shortest steps,
    summed over the cells, for every goal."""
    t, before, _ = trained(0, updates=150, settings=settings)
    after = t.evaluate()
    raises = [(before[f"eigen{j}.raises"], after[f"eigen{j}.raises"]) for j in range(2)]
    assert all(a >= 0.9 > b for b, a in raises), raises
    phi = t.learner.phi[:, 0]
    for option, phi_e in ((2, phi), (3, -phi)):
        ratios = walk_ratios(t.model, t.env.room, option, phi_e)
        assert max(mean for mean, _ in ratios) <= 2.0, (option, ratios)


def test_hitting_steps_are_the_shortest_path_for_a_policy_that_follows_it_and_grow_for_a_random_one():
    room = make_layout("thesis", 8)
    top = room.free_flat[0]
    shortest = distances(room)[room.cell_id[top]].astype(float)
    nxt = eo._moves(room)
    closer = shortest[room.cell_id[nxt]] < shortest[:, None]  # (C, 4): the actions that shorten the path
    closer[room.cell_id[top]] = True
    follow = closer / closer.sum(1, keepdims=True)
    assert np.allclose(eo.hitting_steps(follow, room, top), shortest)
    uniform = eo.hitting_steps(np.full((room.free_flat.size, 4), 0.25), room, top)
    assert uniform[room.cell_id[top]] == 0 and (uniform[shortest > 0] > shortest[shortest > 0]).all()


@pytest.mark.slow
def test_learned_eigenfunctions_come_from_a_spectral_worker_s_weights_file(tmp_path):
    """A spectral network trained on the n=8 room, published as the worker publishes it, gives the learner
    eigenfunctions that span what the exact ones span; the run records the network's version."""
    from plumbing import checkpoint
    from protocol import encode
    from protocol.models import spectral_spec, to_weights
    from spectral_worker.spectrum import subspace_similarity
    from spectral_worker.train import ExactSampler, SpectralConfig, SpectralTrainer
    from torch import nn

    sampler = ExactSampler(ROOM, "coords", agent_only=True)
    cfg = SpectralConfig(k=3, hidden=(64, 64), state_batch=256, edge_batch=256)
    spectral = SpectralTrainer("coords", sampler.obs.shape[1:], 8, cfg)
    for _ in range(150):
        spectral.step(sampler)
    spec = spectral_spec("coords", sampler.obs.shape[1:], 8, 3, (64, 64))
    frame = encode(to_weights(nn.ModuleDict({"net": spectral.net, "chol": spectral.chol}), spec, 150))
    path = tmp_path / "weights.bin"
    checkpoint.write_bytes(path, frame)

    table, version = eo.learned_table(frame, ROOM, "coords", 2)
    exact = eo.exact_table(ROOM, 2)
    assert version == 150 and subspace_similarity(table[ROOM.free_flat], exact[ROOM.free_flat]) > 0.95
    phi = table[ROOM.free_flat]
    assert np.allclose(phi.std(0), 1, atol=1e-4) and (phi[0] > 0).all()
    with pytest.raises(ValueError, match="k=3"):
        eo.learned_table(frame, ROOM, "coords", 3)

    run = TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=16, batch_steps=512, eval_episodes=16,
                      options=2, eigenoptions="learned", eigenfunctions=2, spectral_weights=str(path))
    t = Trainer(run)
    assert t.model.k == 6 and t.train_update()["phi_version"] == 150
    with pytest.raises(ValueError, match="spectral_weights"):
        TrainConfig(spectral_weights=str(path))  # read by learned eigenoptions only
    from learner.local import train
    with pytest.raises(ValueError, match="--spectral-weights"):  # one process has no live spectral worker
        train(TrainConfig(eigenoptions="learned"), tmp_path / "run")
    with pytest.raises(ValueError, match="no weights file"):
        Trainer(TrainConfig(**{**run.to_dict(), "hidden": (64, 64), "spectral_weights": str(tmp_path / "none")}))


def test_usage_over_the_task_options_leaves_the_eigenoptions_share_free():
    from learner.trhpo import _usage_columns

    cfg = TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=8, batch_steps=256, options=2,
                      eigenoptions="exact", eigenfunctions=1, usage_over="task", seed=0)
    trainer = Trainer(cfg)
    assert _usage_columns(trainer.model, cfg).tolist() == [True, True, False, False]
    assert _usage_columns(trainer.model, TrainConfig(**{**cfg.to_dict(), "usage_over": "all"})).all()
    stats = trainer.train_update()
    assert np.isfinite(stats["usage_shortfall"]) and stats["gate.accepted"] in (0.0, 1.0)


def test_usage_task_below_frees_the_eigenoptions_share_after_the_first_good_evaluation():
    cfg = TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=8, batch_steps=256, options=2,
                      eigenoptions="exact", eigenfunctions=1, usage_task_below=3.0, seed=0)
    freed, kept = Trainer(cfg), Trainer(cfg)
    for t in (freed, kept):
        t.start()
    freed.curve[0].update(success_rate=1.0, ratio_to_optimal=1.0)  # the untrained policy's row never counts
    first = [t.train_update() for t in (freed, kept)]
    assert first[0]["usage_over_task"] == first[1]["usage_over_task"] == 0.0
    assert torch.equal(_params(freed.model), _params(kept.model))  # the usage term over all options until then
    row = {"update": 1, "env_steps": 256, "success_rate": 1.0}
    freed.curve.append({**row, "ratio_to_optimal": 2.9})
    kept.curve.append({**row, "ratio_to_optimal": 3.1})
    kept.curve.append({**row, "success_rate": 0.9, "ratio_to_optimal": 1.2})  # short but not successful enough
    second = [t.train_update() for t in (freed, kept)]
    assert (second[0]["usage_over_task"], second[1]["usage_over_task"]) == (1.0, 0.0)
    assert not torch.equal(_params(freed.model), _params(kept.model))
    resumed = Trainer(cfg)
    resumed.load_state_dict(freed.state_dict())  # the switch is read from the checkpointed curve
    assert resumed.train_update()["usage_over_task"] == 1.0
    for bad, match in (({"usage_task_below": 0.5}, "ratio >= 1"), ({"usage_over": "task"}, "usage_over=all"),
                       ({"eigenoptions": "none"}, "needs usage_over=all and eigenoptions"),
                       ({"usage_after": "all"}, "usage_after task or task-pull")):
        with pytest.raises(ValueError, match=match):
            TrainConfig(**{**cfg.to_dict(), "hidden": (64, 64), **bad})


def test_usage_after_task_pull_pulls_the_eigenoptions_share_down_where_task_leaves_it_free():
    def eigen_share(after: str) -> float:
        cfg = TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=32, batch_steps=1024, options=2,
                          eigenoptions="exact", eigenfunctions=1, usage_task_below=2.0, usage_after=after, seed=0)
        trainer = Trainer(cfg)
        trainer.start()
        trainer.curve.append({"update": 1, "env_steps": 0, "success_rate": 1.0, "ratio_to_optimal": 1.5})
        for _ in range(6):
            stats = trainer.train_update()
        assert stats["usage_over_task"] == 1.0
        return stats["usage2"] + stats["usage3"]
    free, pulled = eigen_share("task"), eigen_share("task-pull")
    assert pulled < 0.75 * free, (pulled, free)


def test_mi_over_the_task_options_ignores_the_eigenoptions_columns():
    from learner.information import mutual_information

    g = torch.log_softmax(torch.randn(50, 4, generator=torch.Generator().manual_seed(0)), dim=1)
    a = torch.log_softmax(torch.randn(50, 4, 5, generator=torch.Generator().manual_seed(1)), dim=2)[:, :, 0]
    task = torch.tensor([True, True, False, False])
    other_g, other_a = g.clone(), a.clone()
    other_g[:, 2:] += 3.0  # the eigenoptions picked far more often, and their actions more likely
    other_a[:, 2:] = -0.01
    sub = mutual_information(g, a, task)
    assert torch.allclose(sub.mi, mutual_information(other_g, other_a, task).mi)
    renorm = g[:, :2] - torch.logsumexp(g[:, :2], dim=1, keepdim=True)
    assert torch.allclose(sub.mi, mutual_information(renorm, a[:, :2]).mi)
    assert not torch.allclose(mutual_information(g, a).mi, mutual_information(other_g, other_a).mi)
    with pytest.raises(ValueError, match="mi_options=task .* needs eigenoptions"):
        TrainConfig(mi_options="task")
    with pytest.raises(ValueError, match="mi_after .* needs usage_task_below"):
        TrainConfig(eigenoptions="exact", mi_after="task")
    with pytest.raises(ValueError, match="gate_max_kl_after .* needs usage_task_below"):
        TrainConfig(eigenoptions="exact", gate_max_kl_after=0.02)
    with pytest.raises(ValueError, match="gate_max_kl_after=0.0"):
        TrainConfig(eigenoptions="exact", usage_task_below=2.0, gate_max_kl_after=0.0)


def _switching_run(cfg: TrainConfig, before: int, after: int, state: dict | None = None) -> Trainer:
    """``before`` updates, an evaluation that switches the usage term, ``after`` updates; or, from a
    ``state`` saved at that evaluation, a branch of ``after`` updates."""
    t = Trainer(cfg)
    if state is not None:
        t.load_state_dict(state, branch=True)
    else:
        t.start()
        for _ in range(before):
            t.train_update()
        t.curve.append({"update": t.updates, "env_steps": t.env_steps, "success_rate": 1.0, "ratio_to_optimal": 1.5})
    for _ in range(after):
        stats = t.train_update()
    assert stats["usage_over_task"] == 1.0
    return t


def test_a_run_branched_at_its_switch_trains_what_the_new_settings_train_from_the_start():
    base = dict(size=8, mode="stochastic", obs="coords", num_envs=16, batch_steps=512, options=2,
                eigenoptions="exact", eigenfunctions=1, usage_task_below=2.0, seed=0)
    parent_cfg = TrainConfig(**base)
    branch_cfg = TrainConfig(**base, mi_after="task", usage_after="task-pull", gate_max_kl_after=0.05,
                             entropy_weight_after=0.05, eigen_entropy_weight_after=0.01)
    parent = _switching_run(parent_cfg, 2, 1)
    at_switch = Trainer(parent_cfg)
    at_switch.start()
    for _ in range(2):
        at_switch.train_update()
    at_switch.curve.append(dict(parent.curve[-1]))
    state = at_switch.state_dict()
    branched = _switching_run(branch_cfg, 0, 1, state)
    scratch = _switching_run(branch_cfg, 2, 1)
    assert torch.equal(_params(branched.model), _params(scratch.model))
    assert not torch.equal(_params(branched.model), _params(parent.model))  # the new settings do act
    assert parent.learner.switched_config().delta_gate == 0.01
    assert branched.learner.switched_config().delta_gate == 0.05  # the gate's bound after the switch
    assert branched.learner.cfg.delta_gate == 0.01  # and before it
    assert (branched.learner.cfg.entropy_weight, branched.learner.switched_config().entropy_weight) == (0.0, 0.05)
    assert (branched.learner.cfg.eigenoption_entropy_weight,
            branched.learner.switched_config().eigenoption_entropy_weight) == (0.3, 0.01)
    with pytest.raises(ValueError, match="eigen_entropy_weight_after is what usage_task_below switches"):
        TrainConfig(**{**base, "usage_task_below": None}, eigen_entropy_weight_after=0.01)
    with pytest.raises(ValueError, match="mi_after='all' \\(now 'task'\\)"):
        Trainer(branch_cfg).load_state_dict(state)  # a resume keeps every setting but RESUMABLE
    with pytest.raises(ValueError, match="seed=0 \\(now 1\\)"):
        Trainer(TrainConfig(**{**base, "seed": 1})).load_state_dict(state, branch=True)
    with pytest.raises(ValueError, match="cannot branch: the checkpoint switched after update 2"):
        Trainer(branch_cfg).load_state_dict(parent.state_dict(), branch=True)


def test_eigen_stop_and_start_after_come_in_with_the_first_update_after_the_switch_and_branch_from_tau():
    from nets.policy import build_model
    from protocol.models import load_weights, to_weights

    base = dict(size=8, mode="stochastic", obs="coords", num_envs=16, batch_steps=512, options=2,
                eigenoptions="exact", eigenfunctions=1, usage_task_below=2.0, seed=0)
    tau_cfg = TrainConfig(**base)
    after_cfg = TrainConfig(**base, eigen_stop_after="no-raise", eigen_start_after="climbing")
    held, plain = Trainer(after_cfg), Trainer(tau_cfg)
    assert held.model.spec.params["eigen_stop"] == "no-raise" and held.model.spec.params["eigen_start"] == "climbing"
    cells = np.arange(8 * 8)
    eigen = np.full(cells.shape, held.model.k - 1)
    for t in (held, plain):
        t.start()
        for _ in range(2):
            t.train_update()
    assert torch.equal(_params(held.model), _params(plain.model))  # held back, the rules act as tau and anywhere
    assert held.model.rules_in_force.tolist() == [0.0, 0.0] and not held.model.stalled_cells(cells, cells, eigen).any()
    wire = lambda model: to_weights(model, model.spec, 1)  # noqa: E731
    actors_copy = build_model(held.model.spec)
    load_weights(actors_copy, wire(held.model))  # the actors hold the rules back with the learner
    assert not actors_copy.stalled_cells(cells, cells, eigen).any()
    state = plain.state_dict()
    state["curve"] = state["curve"] + [{"update": 2, "env_steps": plain.env_steps, "success_rate": 1.0,
                                        "ratio_to_optimal": 1.5}]
    scratch = _switching_run(after_cfg, 2, 1)
    assert scratch.model.rules_in_force.tolist() == [1.0, 1.0]  # in force for the batches after this update
    assert scratch.model.stalled_cells(cells, cells, eigen).all()  # a bump ends the eigenoption
    load_weights(actors_copy, wire(scratch.model))
    assert actors_copy.stalled_cells(cells, cells, eigen).all()
    branched = _switching_run(after_cfg, 0, 1, state)
    assert branched.model.rules_in_force.tolist() == [1.0, 1.0]
    tau_run = _switching_run(tau_cfg, 0, 2, state)
    for t in (scratch, branched):
        t.train_update()  # on a batch collected under the rules
    assert torch.equal(_params(branched.model), _params(scratch.model))
    assert not torch.equal(_params(branched.model), _params(tau_run.model))  # the rules do act
    with pytest.raises(ValueError, match="eigen_stop_after=None \\(now 'no-raise'\\)"):
        Trainer(after_cfg).load_state_dict(state)  # only a branch may add them
    switches = "is what usage_task_below \\(or eigen_rules_below\\) switches"
    with pytest.raises(ValueError, match="eigen_stop_after " + switches):
        TrainConfig(**{**base, "usage_task_below": None}, eigen_stop_after="no-raise")
    with pytest.raises(ValueError, match="eigen_start_after " + switches):
        TrainConfig(**base, eigen_start="climbing", eigen_start_after="climbing")


def test_eigen_rules_below_brings_the_rules_in_at_their_own_switch_before_the_usage_terms():
    base = dict(size=8, mode="stochastic", obs="coords", num_envs=16, batch_steps=512, options=2,
                eigenoptions="exact", eigenfunctions=1, usage_task_below=2.0, seed=0)
    cfg = TrainConfig(**base, eigen_stop_after="no-raise", eigen_rules_below=20.0)
    t = Trainer(cfg)
    t.start()
    t.train_update()
    t.curve.append({"update": t.updates, "env_steps": t.env_steps, "success_rate": 1.0, "ratio_to_optimal": 10.0})
    assert t.model.rules_in_force.tolist() == [0.0, 1.0]  # held until the update after the evaluation
    stats = t.train_update()
    assert t.model.rules_in_force.tolist() == [1.0, 1.0] and stats["usage_over_task"] == 0.0
    assert stats["rules_in_force"] == 1.0
    state = t.state_dict()
    t.curve.append({"update": t.updates, "env_steps": t.env_steps, "success_rate": 1.0, "ratio_to_optimal": 1.5})
    assert t.train_update()["usage_over_task"] == 1.0  # and the usage term's switch comes later, at its own
    with pytest.raises(ValueError, match="eigen_stop_after='no-raise' \\(now None\\)"):
        Trainer(TrainConfig(**base, eigen_rules_below=20.0, eigen_start_after="climbing")).load_state_dict(
            state, branch=True)  # a branch past the rules' switch may not change them
    for bad, message in (({"eigen_rules_below": 20.0}, "eigen_rules_below is when"),
                         ({"eigen_rules_below": 0.5, "eigen_stop_after": "no-raise"}, "finite steps/optimal"),
                         ({"usage_task_below": None, "eigen_stop_after": "no-raise"}, "or eigen_rules_below")):
        with pytest.raises(ValueError, match=message):
            TrainConfig(**{**base, **bad})
    alone = TrainConfig(**{**base, "usage_task_below": None}, eigen_stop_after="no-raise", eigen_rules_below=20.0)
    assert alone.rules_below == 20.0 and cfg.rules_below == 20.0 and TrainConfig(**base).rules_below == 2.0


def test_a_checkpoint_from_before_rules_in_force_resumes_with_its_rules_in_force():
    cfg = TrainConfig(size=8, obs="coords", num_envs=16, batch_steps=512, options=2, eigenoptions="exact",
                      eigenfunctions=1, eigen_stop="no-raise", eigen_start="climbing")
    t = Trainer(cfg)
    t.start()
    t.train_update()
    state = t.state_dict()
    older = {**state, "model": {k: v for k, v in state["model"].items() if k != "rules_in_force"}}
    resumed = Trainer(cfg)
    resumed.model.set_rules_in_force(False, False)
    resumed.load_state_dict(older)
    assert resumed.model.rules_in_force.tolist() == [1.0, 1.0]
    assert torch.equal(_params(resumed.model), _params(t.model))
    broken = {**state, "model": {k: v for k, v in state["model"].items() if k != "phi_options"}}
    with pytest.raises(ValueError, match="checkpoint's model lacks phi_options"):
        Trainer(cfg).load_state_dict(broken)


def test_eigenoptions_have_their_own_discount_and_entropy_weight_and_older_runs_keep_the_task_s():
    from learner.config import PREDATING

    cfg = TrainConfig(eigenoptions="exact", gamma=0.95, entropy_weight=0.02)
    assert (cfg.eigenoption_gamma, cfg.eigenoption_entropy_weight) == (0.8, 0.3)
    older = TrainConfig(**{**cfg.to_dict(), **{k: PREDATING[k] for k in ("eigen_gamma", "eigen_entropy_weight")}})
    assert (older.eigenoption_gamma, older.eigenoption_entropy_weight) == (0.95, 0.02)  # as they trained then
    for bad in ({"eigen_gamma": 0.0}, {"eigen_gamma": 1.5}, {"eigen_entropy_weight": -0.1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            TrainConfig(**bad)
    # runs saved with the default of stop 42 (0.01): the same run without eigenoptions, another with them
    from learner.runs import _trained_alike

    for eigen, alike in (("none", True), ("exact", False)):
        saved = {**TrainConfig(eigenoptions=eigen).to_dict(), "eigen_entropy_weight": 0.01}
        assert _trained_alike(saved, TrainConfig(eigenoptions=eigen).to_dict()) is alike


def test_shaping_is_the_discounted_change_of_the_laplacian_potential_and_zero_where_an_episode_is_cut():
    rollout, arrays = _walk("onehot")
    table = eo.exact_table(ROOM, 2)
    goal = eo.cells(rollout.obs.reshape(-1, *rollout.obs.shape[2:]), "onehot", 8, "goal").reshape(arrays["agent"].shape)
    potential = lambda at: -0.5 * np.linalg.norm(table[at] - table[goal], axis=-1)
    f = eo.shaping_rewards(rollout, table, "onehot", 8, 0.9, 0.5)
    want = 0.9 * potential(arrays["next_agent"]) - potential(arrays["agent"])
    cut, done = arrays["truncated"], arrays["terminated"]
    assert done.any() and cut.any()
    assert np.allclose(f[~cut], want[~cut], atol=1e-6) and np.allclose(f[cut], 0)
    # on the goal's cell the potential is 0: the step that reaches it gets back what the start cost
    assert np.allclose(f[done], -potential(arrays["agent"])[done], atol=1e-6) and (f[done] > 0).all()


def test_shaping_needs_eigenfunctions_and_a_non_negative_weight():
    with pytest.raises(ValueError, match="shaping_weight needs eigenfunctions"):
        TrainConfig(shaping_weight=0.5)
    with pytest.raises(ValueError, match="shaping_weight=-1"):
        TrainConfig(eigenoptions="exact", shaping_weight=-1.0)


@pytest.mark.parametrize("obs,encoder", [("coords", None), ("onehot", None), ("onehot", "mlp"), ("onehot", "cnn")])
def test_eigen_inputs_read_the_agent_s_and_the_goal_s_cell_from_the_network_input(obs, encoder):
    from learner.core import spec_for
    from nets.policy import build_model

    env = FourRoomsVectorEnv(num_envs=40, size=8, obs=obs)
    o, _ = env.reset(seed=3)
    cfg = TrainConfig(size=8, obs=obs, encoder=encoder, eigenoptions="exact", eigen_uses="inputs")
    model = build_model(spec_for(cfg, o.shape[1:], 8))
    table = eo.exact_table(ROOM, 2)
    model.set_phi_inputs(table)
    x = model.preprocess(o)
    features = model._inputs(x)["extra"].numpy()
    agent, goal = eo.cells(o, obs, 8), eo.cells(o, obs, 8, "goal")
    assert np.allclose(features, np.concatenate([table[agent], table[goal]], axis=1))


def test_with_eigen_inputs_the_networks_read_phi_and_the_actors_copy_carries_it():
    from protocol.models import load_weights, to_weights

    trainer = Trainer(TrainConfig(size=8, obs="onehot", num_envs=16, batch_steps=256, total_steps=1024,
                                  eigenoptions="exact", eigen_uses="inputs", seed=0))
    model = trainer.learner.model
    assert model.k == 4 and not model.eigenoptions  # inputs only: no eigenoptions join the gate
    assert np.allclose(model.phi_inputs.numpy(), eo.exact_table(ROOM, 2))
    trainer.train_update()
    o, _ = FourRoomsVectorEnv(num_envs=32, size=8, obs="onehot").reset(seed=1)
    x = model.preprocess(o)
    with torch.no_grad():
        before = model.gate_logp(x), model.option_logp(x), model.value(x)
        copy = type(model)(model.spec)  # an actor's model, built from the spec and loaded from the wire
        load_weights(copy, to_weights(model, model.spec, 1))
        assert all(torch.equal(a, b) for a, b in zip(before, (copy.gate_logp(x), copy.option_logp(x), copy.value(x))))
        model.set_phi_inputs(np.zeros_like(model.phi_inputs.numpy()))
        assert not torch.allclose(model.option_logp(x), before[1])  # φ is an input the options read


def test_eigen_uses_is_checked():
    with pytest.raises(ValueError, match="eigen_uses must be one of"):
        TrainConfig(eigenoptions="exact", eigen_uses="everything")
    with pytest.raises(ValueError, match="use obs coords or onehot"):
        TrainConfig(obs="rgb", eigenoptions="exact", eigen_uses="both")
    assert TrainConfig(eigenoptions="exact", eigen_uses="both").num_eigenoptions == 4
    assert TrainConfig(eigenoptions="exact", eigen_uses="inputs").num_eigenoptions == 0
    with pytest.raises(ValueError, match="eigen_uses=inputs needs eigenfunctions"):
        TrainConfig(eigen_uses="inputs")


def test_the_offline_spectral_network_is_a_frame_the_learned_eigenoptions_read(tmp_path):
    import json

    from spectral_worker import offline

    out = tmp_path / "w.bin"
    assert offline.main(["--size", "8", "--obs", "onehot", "--iterations", "4", "--report-every", "2",
                         "--out", str(out)]) == 0
    table, version = eo.learned_table(out.read_bytes(), ROOM, "onehot", 2)
    assert version == 4 and table.shape == (64, 2) and np.isfinite(table).all()
    assert np.allclose(table[ROOM.free_flat].std(axis=0), 1, atol=1e-5)  # normalised as the exact ones
    curve = json.loads(out.with_suffix(".json").read_text())["curve"]
    assert [row["iteration"] for row in curve] == [2, 4] and all(0 <= row["ritz_strict"] <= 1 for row in curve)
    with pytest.raises(SystemExit):
        offline.main(["--size", "8", "--iterations", "0", "--out", str(out)])
    # a learner that follows the worker live reads nothing until a frame arrives, then both uses open
    from learner.core import Learner

    live = Learner(TrainConfig(size=8, obs="onehot", eigenoptions="learned", eigen_uses="both"))
    assert not live.model.phi_inputs.any() and not live.model.open_options[4:].any()
    assert live.set_phi(out.read_bytes()) == 4
    assert np.allclose(live.model.phi_inputs.numpy(), table) and live.model.open_options.all()


def test_a_new_phi_version_keeps_each_eigenoption_on_the_function_its_policy_learned(tmp_path):
    """A learner following the live worker matches each φ version to the one before (``follow``): a version
    whose columns come flipped or swapped must not swap the eigenoptions under their policies."""
    from learner.core import Learner
    from spectral_worker import offline

    exact = eo.exact_table(ROOM, 2)
    flipped = np.stack([-exact[:, 1], exact[:, 0]], axis=1)  # φ_2 first, φ_1 with its sign flipped
    assert np.allclose(eo.follow(flipped, exact, ROOM), exact)
    noisy = flipped + np.random.default_rng(0).normal(scale=0.1, size=flipped.shape).astype(np.float32)
    matched = eo.follow(noisy, exact, ROOM)
    assert all(np.corrcoef(matched[ROOM.free_flat, j], exact[ROOM.free_flat, j])[0, 1] > 0.9 for j in (0, 1))
    assert eo.follow(flipped, None, ROOM) is flipped and eo.follow(flipped, exact[:, :1], ROOM) is flipped

    out = tmp_path / "w.bin"
    assert offline.main(["--size", "8", "--obs", "onehot", "--iterations", "4", "--report-every", "4",
                         "--out", str(out)]) == 0
    live = Learner(TrainConfig(size=8, obs="onehot", eigenoptions="learned", eigen_uses="both",
                               eigen_stop="no-raise"))
    live.set_phi(out.read_bytes())
    first = live.phi.copy()
    live.phi = np.stack([first[:, 1], -first[:, 0]], axis=1)  # as if the version before had them so
    live.set_phi(out.read_bytes())
    assert np.allclose(live.phi, np.stack([first[:, 1], -first[:, 0]], axis=1))
    assert np.allclose(live.model.phi_inputs.numpy(), live.phi)  # what the actors read follows too
    assert np.array_equal(live.peaks, eo.peaks(live.phi, ROOM))
    # a restarted learner takes the φ its checkpoint holds, open, and matches the next version to it
    restarted = Learner(TrainConfig(size=8, obs="onehot", eigenoptions="learned", eigen_uses="both",
                                    eigen_stop="no-raise"))
    assert restarted.phi is None and not restarted.model.open_options[4:].any()
    restarted.load_state_dict(live.state_dict())
    assert np.array_equal(restarted.phi, live.phi) and restarted.phi_version == 4
    assert restarted.model.open_options.all() and np.allclose(restarted.model.phi_options.numpy(), live.phi)
    restarted.set_phi(out.read_bytes())
    assert np.allclose(restarted.phi, live.phi)


def test_optimum_reach_is_full_for_the_exact_eigenvectors_and_short_where_a_function_has_a_local_maximum():
    room = make_layout("thesis", 8)
    assert (eo.optimum_reach(eo.exact_table(room, 2), room, 0.8) == 1).all()
    d = distances(room).astype(float)
    a, b = room.cell_id[room.free_flat[0]], room.cell_id[room.free_flat[-1]]  # opposite corners
    bumps = np.zeros((room.size ** 2, 1))
    bumps[room.free_flat, 0] = np.maximum(3 - d[a], 0) + np.maximum(2 - d[b], 0)  # a higher, b a lower maximum
    myopic, patient = eo.optimum_reach(bumps, room, 0.3), eo.optimum_reach(bumps, room, 0.99)
    assert myopic.shape == (2,) and myopic[0] < 1 and patient[0] == 1
    t = Trainer(TrainConfig(size=8, obs="coords", num_envs=8, batch_steps=64, total_steps=64, eval_episodes=8,
                            eigenoptions="exact", eigenfunctions=2, seed=0))
    row = t.evaluate()  # every evaluation reports it, at the eigenoptions' discount
    assert [row[f"eigen{j}.optimum_reach"] for j in range(4)] == [1.0] * 4


def _eigen_steps(stop: str, obs: str = "onehot"):
    """One rollout of an n=8 trainer with exact φ (m=1) and eigen_stop ``stop``: per step, whether an
    eigenoption acted, whether its step raised its signed φ, whether the next step is a decision, and the
    steps since the last decision."""
    cfg = TrainConfig(size=8, mode="stochastic", obs=obs, num_envs=32, batch_steps=32 * 64, options=2,
                      eigenoptions="exact", eigenfunctions=1, eigen_stop=stop, seed=0)
    t = Trainer(cfg)
    r = t.actor.collect(cfg.rollout_length)
    rise = eo.signed_rewards(eo.intrinsic_rewards(r, t.learner.phi, obs, 8))  # (T, B, 2)
    column = r.options - 2
    eigen = column >= 0
    raised = np.take_along_axis(rise, np.maximum(column, 0)[..., None], axis=2)[..., 0] > 1e-6
    following = np.concatenate([r.decisions[1:], r.bootstrap_decision[None]], axis=0)
    ended = r.terminated | r.truncated
    age = np.zeros(r.decisions.shape, dtype=int)  # steps since the segment's decision, 0 at it
    for s in range(1, age.shape[0]):
        age[s] = np.where(r.decisions[s], 0, age[s - 1] + 1)
    return eigen & ~ended, raised, following, age


@pytest.mark.parametrize("obs", ["onehot", "coords", "rgb"])
def test_with_eigen_stop_no_raise_an_eigenoption_ends_after_each_step_that_does_not_climb(obs):
    eigen, raised, following, age = _eigen_steps("no-raise", obs)
    stalls = eigen & ~raised
    assert stalls.sum() > 20 and (eigen & raised).sum() > 20  # the rollout has both kinds of eigenoption step
    assert following[stalls].all()  # the gate decides after every step that did not climb
    # and only then, or after τ steps, as before
    climbing = eigen & raised & (age + 1 < 8)
    assert climbing.any() and not following[climbing].any()
    # fixed τ, the default, lets an eigenoption run on after such a step
    eigen, raised, following, age = _eigen_steps("tau", obs)
    assert not following[eigen & ~raised & (age + 1 < 8)].all()


def _segments(r, first_eigen: int):
    """(option, length) of every execution in rollout ``r`` that started and ended inside it by a decision."""
    out = []
    for b in range(r.decisions.shape[1]):
        starts = np.flatnonzero(r.decisions[:, b])
        ended = r.terminated[:, b] | r.truncated[:, b]
        for s, e in zip(starts[:-1], starts[1:]):
            if not ended[s:e].any():
                out.append((int(r.options[s, b]) >= first_eigen, int(e - s)))
    return np.array(out)


@pytest.mark.parametrize("stop", ["tau", "no-raise"])
def test_eigen_duration_runs_each_eigenoption_tau_e_steps_and_each_task_option_tau(stop):
    from nets.policy import build_model
    from protocol.models import load_weights, policy_spec, to_weights

    cfg = TrainConfig(size=8, mode="stochastic", obs="onehot", num_envs=32, batch_steps=32 * 64, options=2,
                      option_duration=3, eigenoptions="exact", eigenfunctions=1, eigen_duration=7, eigen_stop=stop,
                      seed=0)
    t = Trainer(cfg)
    seg = _segments(t.actor.collect(cfg.rollout_length), first_eigen=2)
    eigen, length = seg[:, 0].astype(bool), seg[:, 1]
    assert eigen.sum() > 20 and (~eigen).sum() > 20
    assert (length[~eigen] == 3).all()  # a task option runs τ
    if stop == "tau":
        assert (length[eigen] == 7).all()
    else:  # under no-raise τ_e is the most it runs: it still ends after a step that does not climb
        assert (length[eigen] <= 7).all() and (length[eigen] > 3).any() and (length[eigen] < 3).any()
    # the actors' copy, built from the spec, acts with the same τ_e; the evaluation and the pictures ask it too
    copy = build_model(t.learner.model.spec)
    load_weights(copy, to_weights(t.learner.model, t.learner.model.spec, 1))
    assert copy.option_limits(3).tolist() == [3, 3, 7, 7]
    assert build_model(policy_spec("coords", (4,), 8, 4, eigenoptions=2)).option_limits(5).tolist() == [5] * 4
    assert "eigen_duration" not in Trainer(TrainConfig(size=8, num_envs=8, batch_steps=64, total_steps=64,
                                                       eigenoptions="exact")).learner.model.spec.params
    # --eigen-duration-after: τ_e changes with the rules, which reach the actors' copy with the weights
    held_cfg = dict(size=8, obs="onehot", num_envs=8, batch_steps=64, total_steps=64, options=2, option_duration=3,
                    eigenoptions="exact", eigenfunctions=1, eigen_duration=7, eigen_duration_after=2,
                    eigen_stop_after="no-raise", eigen_rules_below=150)
    held = Trainer(TrainConfig(**held_cfg))
    model = held.learner.model
    assert model.option_limits(3).tolist() == [3, 3, 7, 7] and held.actor.limits.tolist() == [3, 3, 7, 7]
    model.set_rules_in_force(True, True)
    assert held.actor.limits.tolist() == [3, 3, 2, 2]
    load_weights(copy := build_model(model.spec), to_weights(model, model.spec, 2))
    assert copy.option_limits(3).tolist() == [3, 3, 2, 2]
    switched = Trainer(TrainConfig(**held_cfg, usage_task_below=3.0)).learner.switched_config()  # the usage switch
    assert (switched.eigen_duration, switched.eigen_duration_after) == (2, None)
    with pytest.raises(ValueError, match="eigen_duration_after=2 is what the switch"):
        TrainConfig(eigenoptions="exact", eigen_duration_after=2)
    with pytest.raises(ValueError, match="eigen_duration_after=0"):
        TrainConfig(eigenoptions="exact", eigen_duration_after=0, eigen_stop_after="no-raise", eigen_rules_below=150)
    with pytest.raises(ValueError, match="eigen_duration_after=3 acts once"):
        policy_spec("coords", (4,), 8, 6, eigenoptions=2, eigen_duration_after=3)
    with pytest.raises(ValueError, match="eigen_duration=4 sets the eigenoptions' tau"):
        TrainConfig(eigen_duration=4)
    with pytest.raises(ValueError, match="eigen_duration=-1"):
        TrainConfig(eigenoptions="exact", eigen_duration=-1)
    with pytest.raises(ValueError, match="needs eigenoptions"):
        policy_spec("coords", (4,), 8, 4, eigen_duration=3)
    with pytest.raises(ValueError, match="eigen_duration must be >= 1"):
        policy_spec("coords", (4,), 8, 6, eigenoptions=2, eigen_duration=0)


def test_eigen_stop_is_checked_and_the_actors_copy_carries_its_phi():
    from nets.policy import build_model
    from protocol.models import load_weights, policy_spec, to_weights

    with pytest.raises(ValueError, match="eigen_stop must be one of"):
        TrainConfig(eigenoptions="exact", eigen_stop="never")
    with pytest.raises(ValueError, match="eigen_stop=no-raise ends eigenoptions"):
        TrainConfig(eigen_stop="no-raise")
    with pytest.raises(ValueError, match="eigen_stop=no-raise ends eigenoptions"):
        TrainConfig(eigenoptions="exact", eigen_uses="inputs", eigen_stop="no-raise")
    with pytest.raises(ValueError, match="needs eigenoptions"):
        policy_spec("coords", (4,), 8, 4, eigen_stop="no-raise")
    assert "eigen_stop" not in policy_spec("coords", (4,), 8, 6, eigenoptions=2).params  # older specs mean tau
    t = Trainer(TrainConfig(size=8, obs="coords", num_envs=8, batch_steps=64, total_steps=64, eigenoptions="exact",
                            eigen_stop="no-raise", seed=0))
    model = t.learner.model
    assert np.allclose(model.phi_options.numpy(), eo.exact_table(ROOM, 2))
    copy = build_model(model.spec)  # an actor's model, built from the spec and loaded from the wire
    load_weights(copy, to_weights(model, model.spec, 1))
    assert np.array_equal(copy.phi_options.numpy(), model.phi_options.numpy())
    # options 4..7 are +φ_1, +φ_2, −φ_1, −φ_2. From the top-left corner, +φ_1's peak, a step down climbs −φ_1
    # and stalls +φ_1; a bump into a wall (no move) stalls both; a task option never stalls
    phi = eo.exact_table(ROOM, 2)[:, 0]
    here, down = 1 * 8 + 1, 2 * 8 + 1
    assert phi[down] < phi[here] - 1e-3
    steps = np.full(5, here), np.array([down, down, here, here, down])
    assert copy.stalled_cells(*steps, np.array([4, 6, 4, 6, 0])).tolist() == [True, False, True, True, False]


@pytest.mark.slow
def test_eigenoptions_that_end_where_they_stop_climbing_still_learn_to_climb():
    t, before, _ = trained(0, "no-raise")
    after = t.evaluate()
    # the measure for +φ_2, at its target; the gate picks −φ_2 less and it learns slower
    assert after["eigen0.raises"] >= 0.9 > before["eigen0.raises"], (before["eigen0.raises"], after["eigen0.raises"])
    assert after["eigen1.raises"] > before["eigen1.raises"] + 0.1
    # and the task is learned beside them: steps/optimal falls to under a third of the untrained policy's
    # (success alone says little here: the untrained policy already scores about 0.94 at the step limit)
    assert after["success_rate"] >= 0.95 and after["ratio_to_optimal"] < before["ratio_to_optimal"] / 3, (
        before["success_rate"], before["ratio_to_optimal"], after["success_rate"], after["ratio_to_optimal"])


@pytest.mark.parametrize("obs, encoder", [("coords", "mlp"), ("onehot", "mlp"), ("onehot", "keypoints")])
def test_with_eigen_start_climbing_the_gate_never_starts_an_eigenoption_on_its_peak(obs, encoder):
    from learner.evaluate import cell_inputs
    from protocol.models import load_weights, to_weights

    cfg = TrainConfig(size=8, mode="stochastic", obs=obs, encoder=encoder, num_envs=32, batch_steps=32 * 64,
                      options=2, eigenoptions="exact", eigenfunctions=1, eigen_stop="no-raise",
                      eigen_start="climbing", seed=0)
    t = Trainer(cfg)
    model, top = t.learner.model, eo.peaks(eo.exact_table(ROOM, 1), ROOM)  # (n*n, 2): +φ_1, −φ_1
    assert top[ROOM.free_flat].any(axis=0).all() and np.array_equal(model.peak_cells.numpy(), top)
    # every free cell, for two goals: the gate's probability of each eigenoption is 0 exactly on its peaks
    _, x = cell_inputs(model, cfg.world.env_options, ROOM.free_flat[[0, -1]])  # two goals, every free cell
    with torch.no_grad():
        p = model.gate_logp(x).exp().numpy()
    assert np.array_equal(p[:, 2:] == 0, np.tile(top[ROOM.free_flat], (2, 1)))
    assert (p[:, :2] > 0).all() and np.allclose(p.sum(1), 1)
    # the actors' copy carries the table, and a rollout starts no eigenoption on its peak
    copy = type(model)(model.spec)
    load_weights(copy, to_weights(model, model.spec, 1))
    assert np.array_equal(copy.peak_cells.numpy(), top)

    def on_peaks(trainer):  # one rollout: whether each eigenoption start was on a peak of its φ
        r = trainer.actor.collect(cfg.rollout_length)
        starts = r.decisions & (r.options >= 2)
        return top[eo.agent_cells(r, obs, 8)[starts], r.options[starts] - 2]

    starts = on_peaks(t)
    assert starts.size > 50 and not starts.any()
    # without it the gate starts them there too
    assert on_peaks(Trainer(TrainConfig(**{**cfg.__dict__, "eigen_start": "anywhere"}))).any()


def test_eigen_start_is_checked_and_older_specs_start_anywhere():
    from protocol.models import policy_spec

    with pytest.raises(ValueError, match="eigen_start must be one of"):
        TrainConfig(eigenoptions="exact", eigen_start="somewhere")
    with pytest.raises(ValueError, match="eigen_start=climbing closes eigenoptions on their peaks"):
        TrainConfig(eigen_start="climbing")
    with pytest.raises(ValueError, match="eigen_start=climbing closes eigenoptions on their peaks"):
        TrainConfig(eigenoptions="exact", obs="rgb", eigen_start="climbing")
    with pytest.raises(ValueError, match="needs eigenoptions"):
        policy_spec("coords", (4,), 8, 4, eigen_start="climbing")
    with pytest.raises(ValueError, match="not rgb"):
        policy_spec("rgb", (8, 8, 3), 8, 6, eigenoptions=2, eigen_start="climbing")
    assert "eigen_start" not in policy_spec("coords", (4,), 8, 6, eigenoptions=2).params


def test_with_task_stop_bump_a_task_option_ends_after_each_step_into_a_wall():
    from nets.policy import build_model
    from protocol.models import policy_spec

    def steps(stop: str):
        cfg = TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=32, batch_steps=32 * 64, options=2,
                          eigenoptions="exact", eigenfunctions=1, eigen_stop="no-raise", task_stop=stop, seed=0)
        t = Trainer(cfg)
        cells = []
        records = []
        for _ in range(cfg.rollout_length):
            cells.append(t.actor.env.agent.copy())
            records.append(t.actor.step())
        r = t.actor.rollout_from(records)
        moved = np.stack(cells[1:] + [t.actor.env.agent]) != np.stack(cells)
        following = np.concatenate([r.decisions[1:], r.bootstrap_decision[None]], axis=0)
        age = np.zeros(r.decisions.shape, dtype=int)
        for s in range(1, age.shape[0]):
            age[s] = np.where(r.decisions[s], 0, age[s - 1] + 1)
        task = (r.options < 2) & ~(r.terminated | r.truncated)
        return task, moved, following, age

    task, moved, following, age = steps("bump")
    bumps = task & ~moved
    assert bumps.sum() > 20 and following[bumps].all()  # the gate decides after every bump of a task option
    walking = task & moved & (age + 1 < 8)
    assert walking.any() and not following[walking].any()  # and a task option that moves runs its τ steps
    task, moved, following, age = steps("tau")
    assert not following[task & ~moved & (age + 1 < 8)].all()  # the default runs on after a bump
    model = build_model(policy_spec("coords", (4,), 8, 4, eigenoptions=2, task_stop="bump"))
    assert model.ends_early and model.spec.params["task_stop"] == "bump"
    here = np.full(3, 9)
    assert model.stalled_cells(here, np.array([9, 9, 10]), np.array([0, 2, 1])).tolist() == [True, False, False]
    assert "task_stop" not in policy_spec("coords", (4,), 8, 4).params  # older specs mean tau
    with pytest.raises(ValueError, match="task_stop must be one of"):
        TrainConfig(task_stop="never")
    with pytest.raises(ValueError, match="task_stop=bump .* needs algo=trhpo"):
        TrainConfig(algo="trpo", task_stop="bump")


def _turned(table: np.ndarray, degrees: float) -> np.ndarray:
    """The table with its φ_1, φ_2 turned by ``degrees`` in their plane: another eigenbasis where λ_2 = λ_3."""
    a = np.radians(degrees)
    out = table.astype(np.float64)
    out[:, :2] = table[:, :2] @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return out


def test_plane_directions_point_eigenoptions_at_every_corner_whatever_rotation_of_the_pair_was_learned():
    room = make_layout("thesis", 36)  # λ_2 = λ_3: any turn of the pair is an eigenbasis
    free, exact = room.free_flat, eo.exact_table(room, 3)
    corners = {room.flat(1, 1), room.flat(1, 34), room.flat(34, 1), room.flat(34, 34)}

    def tops(table):  # the cell each eigenoption climbs to
        return set(eo.maxima(table, room).tolist())

    assert np.allclose(eo.plane_directions(exact, room, 0), exact)
    two = eo.plane_directions(exact, room, 2)  # θ = 0°, 90°: the pair itself, normalised alike
    assert two.shape == exact.shape and np.allclose(two, exact, atol=1e-5)
    assert corners <= tops(exact[:, :2])
    half = _turned(exact, 45)  # the worst turn: ±φ_1, ±φ_2 lead to the middles of the outer walls
    assert not corners & tops(half[:, :2])
    four = eo.plane_directions(half, room, 4)
    assert four.shape == (room.size ** 2, 5) and np.allclose(four[:, 4], exact[:, 2])  # φ_3 follows unchanged
    assert np.allclose(four[free, :4].std(axis=0), 1, atol=1e-5) and (four[room.walls.ravel()] == 0).all()
    assert corners <= tops(four[:, :4])
    with pytest.raises(ValueError, match="d >= 2"):
        eo.plane_directions(exact[:, :1], room, 4)


def test_varimax_pair_turns_any_rotation_of_the_n36_pair_to_the_one_that_climbs_to_the_corners():
    room = make_layout("thesis", 36)
    free, exact = room.free_flat, eo.exact_table(room, 3)
    corners = {room.flat(1, 1), room.flat(1, 34), room.flat(34, 1), room.flat(34, 34)}
    for degrees in (0, 20, -37.6, 45, 70):
        turned = _turned(exact, degrees)
        turned[free, 1] += 0.1 * turned[free, 0]  # not orthogonal, as a learned pair need not be
        back = eo.varimax_pair(turned, room)
        assert back.shape == exact.shape and back.dtype == np.float32
        assert set(eo.maxima(back[:, :2], room).tolist()) == corners, degrees
        # the exact pair again, up to order and sign: each column is ±1 times one exact column
        cos = np.abs(back[free, :2].T @ exact[free, :2]) / len(free)
        assert np.allclose(np.sort(cos.max(axis=1)), 1, atol=1e-4), degrees
        assert np.allclose(back[free, :2].std(axis=0), 1, atol=1e-5) and (back[room.walls.ravel()] == 0).all()
        assert np.array_equal(back[:, 2], exact[:, 2])  # φ_3 as it was
        assert np.allclose(eo.arrange(turned, room, "varimax", 0), back)
    assert np.allclose(eo.arrange(exact, room, "none", 0), exact)
    with pytest.raises(ValueError, match="two eigenfunctions"):
        eo.varimax_pair(exact[:, :1], room)
    with pytest.raises(ValueError, match="rotation must be one of none, varimax"):
        eo.arrange(exact, room, "quartimax", 0)


def test_eigen_rotation_and_directions_are_checked_and_size_the_eigenoptions_and_the_inputs():
    for bad in ({"eigen_directions": 1, "eigenoptions": "exact"}, {"eigen_directions": 4},
                {"eigen_directions": 4, "eigenoptions": "exact", "eigenfunctions": 1}):
        with pytest.raises(ValueError, match="eigen_directions="):
            TrainConfig(**bad)
    for bad in ({"eigen_rotation": "varimax"}, {"eigen_rotation": "varimax", "eigenoptions": "exact",
                                                "eigenfunctions": 1}):
        with pytest.raises(ValueError, match="eigen_rotation=varimax"):
            TrainConfig(**bad)
    with pytest.raises(ValueError, match="eigen_rotation must be one of"):
        TrainConfig(eigen_rotation="quartimax", eigenoptions="exact")
    cfg = TrainConfig(size=8, obs="onehot", num_envs=8, batch_steps=64, total_steps=64, eval_episodes=8,
                      options=2, eigenoptions="exact", eigenfunctions=3, eigen_rotation="varimax",
                      eigen_directions=4, eigen_uses="both", eigen_stop="no-raise", eigen_start="climbing", seed=0)
    assert cfg.num_eigenoptions == 10 and cfg.eigen_inputs == 5
    t = Trainer(cfg)
    phi = t.learner.phi
    turned = eo.varimax_pair(eo.exact_table(ROOM, 3), ROOM)
    assert np.allclose(phi, eo.plane_directions(turned, ROOM, 4))
    model = t.learner.model
    assert model.open_options.numel() == 12 and np.allclose(model.phi_inputs.numpy(), phi)
    assert np.array_equal(model.peak_cells.numpy(), eo.peaks(phi, ROOM))
    assert np.allclose(model.phi_options.numpy(), phi)
    t.train_update()
    row = t.evaluate()
    assert all(np.isfinite(row[f"eigen{j}.raises"]) for j in range(10))


@pytest.mark.parametrize("obs, encoder", [("coords", "mlp"), ("onehot", "mlp"), ("onehot", "keypoints"),
                                          ("onehot", "cnn")])
def test_with_eigen_view_agent_the_eigenoptions_ignore_the_goal_and_the_task_options_still_read_it(obs, encoder):
    from nets.policy import build_model
    from protocol.models import load_weights, to_weights

    cfg = TrainConfig(size=8, obs=obs, encoder=encoder, num_envs=8, batch_steps=64, total_steps=128, options=2,
                      eigenoptions="exact", eigenfunctions=1, eigen_uses="both", eigen_view="agent", seed=0)
    t = Trainer(cfg)
    model = t.learner.model
    cells, goals = ROOM.free_flat[:12], ROOM.free_flat[-12:]
    view = Observer(obs, ROOM)

    def logits(m, goal_cells):
        with torch.no_grad():
            return m.option_logp(m.preprocess(view(cells, goal_cells[:, None])))

    def differ(m):  # per option, the largest change of a log-probability when only the goals move
        return (logits(m, goals) - logits(m, goals[::-1])).abs().amax(dim=(0, 2))

    t.train_update()  # a trust-region step on every option keeps the eigenoptions blind
    moved = differ(model)
    assert (moved[:2] > 1e-4).all() and (moved[2:] == 0).all(), moved
    copy = build_model(model.spec)  # the actors' copy, built from the spec and loaded from the wire
    load_weights(copy, to_weights(model, model.spec, 1))
    assert (differ(copy)[2:] == 0).all() and torch.equal(logits(copy, goals), logits(model, goals))
    full = Trainer(TrainConfig(**{**cfg.to_dict(), "eigen_view": "full"})).learner.model
    assert (differ(full) > 1e-4).all()  # by default an eigenoption reads the goal as a task option does
    assert "eigen_view" not in full.spec.params  # older specs mean full


def test_eigen_view_is_checked():
    from protocol.models import policy_spec

    with pytest.raises(ValueError, match="eigen_view must be one of"):
        TrainConfig(eigenoptions="exact", eigen_view="goal")
    with pytest.raises(ValueError, match="eigen_view=agent masks the goal"):
        TrainConfig(eigen_view="agent")
    with pytest.raises(ValueError, match="eigen_view=agent masks the goal"):
        TrainConfig(eigenoptions="exact", obs="rgb", eigen_view="agent")
    with pytest.raises(ValueError, match="needs eigenoptions"):
        policy_spec("coords", (4,), 8, 4, eigen_view="agent")
    with pytest.raises(ValueError, match="coords or onehot"):
        policy_spec("rgb", (8, 8, 3), 8, 6, eigenoptions=2, eigen_view="agent")


def test_with_eigen_learning_off_the_eigenoptions_take_no_step_and_the_switch_can_turn_it_off():
    def members(model, options):
        return torch.cat([p[i].detach().flatten() for o in options for p, i in model.options.member_parameters(o)])

    cfg = dict(size=8, obs="coords", num_envs=8, batch_steps=128, total_steps=1024, options=2, eigenoptions="exact",
               eigenfunctions=1, seed=0)
    for learning in ("on", "off"):
        t = Trainer(TrainConfig(**cfg, eigen_learning=learning))
        before = [members(t.model, range(2)), members(t.model, range(2, 4))]
        stats = t.train_update()
        task_moved = not torch.equal(before[0], members(t.model, range(2)))
        eigen_moved = not torch.equal(before[1], members(t.model, range(2, 4)))
        assert task_moved and eigen_moved == (learning == "on"), learning
        assert (stats["option2.samples"] == 0) == (learning == "off")
    switched = Trainer(TrainConfig(**cfg, usage_task_below=3.0, eigen_learning_after="off")).learner.switched_config()
    assert (switched.eigen_learning, switched.eigen_learning_after) == ("off", None)
    with pytest.raises(ValueError, match="eigen_learning must be one of"):
        TrainConfig(eigenoptions="exact", eigen_learning="later")
    with pytest.raises(ValueError, match="eigen_learning=off holds the eigenoptions still"):
        TrainConfig(eigen_learning="off")
    with pytest.raises(ValueError, match="eigen_learning_after is what usage_task_below switches"):
        TrainConfig(eigenoptions="exact", eigen_learning_after="off")


def test_eigen_calibration_first_holds_the_eigenoptions_keypoints_statistics_after_the_first_batch():
    cfg = dict(size=8, obs="onehot", encoder="keypoints", num_envs=8, batch_steps=128, total_steps=1024, options=2,
               eigenoptions="exact", eigenfunctions=1, seed=0)

    def stats(model):
        return [torch.cat([enc.mean, enc.scale]).clone() for enc in model.options.keypoints]

    for calibration in ("running", "first"):
        t = Trainer(TrainConfig(**cfg, eigen_calibration=calibration))
        t.train_update()
        first = stats(t.model)
        t.train_update()
        later = stats(t.model)
        moved = [not torch.equal(a, b) for a, b in zip(first, later)]
        assert moved == [True, True] + [calibration == "running"] * 2, (calibration, moved)
    with pytest.raises(ValueError, match="eigen_calibration must be one of"):
        TrainConfig(eigenoptions="exact", eigen_calibration="never")
    assert TrainConfig(eigenoptions="exact").eigen_calibration == "first"  # the default, since stop 42
    # a run saved before the setting held the statistics running; without eigenoptions it does not matter
    from learner.config import PREDATING
    from learner.runs import _trained_alike

    saved = {k: v for k, v in TrainConfig().to_dict().items() if k != "eigen_calibration"}
    assert PREDATING["eigen_calibration"] == "running" and _trained_alike(saved, TrainConfig().to_dict())
    with_eigen = {k: v for k, v in TrainConfig(eigenoptions="exact").to_dict().items() if k != "eigen_calibration"}
    assert not _trained_alike(with_eigen, TrainConfig(eigenoptions="exact").to_dict())


def _explore_trainer(share: float) -> Trainer:
    return Trainer(TrainConfig(size=8, mode="stochastic", obs="coords", num_envs=8, batch_steps=256, options=2,
                               eigenoptions="exact", eigenfunctions=1, eigen_explore=share, seed=0))


def test_explore_envs_draw_eigenoptions_uniformly_where_the_gate_chooses_elsewhere():
    t = _explore_trainer(0.25)
    t.start()
    assert t.model.explore_envs(8).tolist() == [False] * 6 + [True] * 2
    r = t.actor.collect(64)
    k = t.model.k
    dec = r.decisions
    drawn = r.options[:, 6:][dec[:, 6:]]
    assert drawn.size > 8 and set(drawn.tolist()) == {k - 2, k - 1}  # both eigenoptions, nothing else
    assert np.allclose(r.logp_option[:, 6:][dec[:, 6:]], np.log(0.5))
    assert (r.options[:, :6][dec[:, :6]] < k - 2).any()  # the gate's envs choose task options too
    # a draw never starts an eigenoption the gate closes (its log-probability is finite, its probability 0):
    # one closed in a row leaves the other; all closed leave the gate's own choice
    gate = torch.log_softmax(torch.tensor([[0.0, 0.0, 0.0, -1e4], [0.0, 1.0, -1e4, -1e4]]), dim=-1)
    drawn_p = t.model.explore_logp(gate).exp()
    assert torch.equal(drawn_p[0], torch.tensor([0.0, 0.0, 1.0, 0.0])) and torch.equal(drawn_p[1], gate[1].exp())
    t.model.close_eigenoptions()
    closed = t.actor.collect(64)
    assert (closed.options[closed.decisions] < k - 2).all()
    t.model.close_eigenoptions(False)
    # an evaluation acts with the gate in every env
    from actors.rollout import HierarchicalActor

    assert not HierarchicalActor(t.env, t.model, 8, 0).explore.any()
    with pytest.raises(ValueError, match="eigen_explore must be a share"):
        TrainConfig(eigenoptions="exact", eigen_explore=1.0)
    with pytest.raises(ValueError, match="eigen_explore must be a share"):
        TrainConfig(eigen_explore=-0.1)
    # without eigenoptions there is nothing to draw: the share, on by default, is not read
    from learner.core import spec_for

    plain = TrainConfig(size=8, obs="coords")
    assert plain.eigen_explore > 0 and "eigen_explore" not in spec_for(plain, t.obs_shape, 8).params


def test_the_explore_envs_steps_train_the_eigenoptions_and_nothing_else():
    from learner.trhpo import join_parts, policy_update

    t = _explore_trainer(0.25)
    t.start()
    t.train_update()  # φ in place, statistics set
    batch = join_parts([t.learner.prepare(t.actor.collect(32))])
    assert batch.explore.sum() == 2 * 32
    without = batch.rows(~batch.explore)
    models = [copy.deepcopy(t.model) for _ in range(2)]
    policy_update(models[0], batch, t.cfg)
    policy_update(models[1], without, t.cfg)
    gate = lambda m: torch.cat([p.detach().flatten() for p in m.gate.parameters()])
    member = lambda m, o: torch.cat([p[i].detach().flatten() for p, i in m.options.member_parameters(o)])
    assert torch.equal(gate(models[0]), gate(models[1]))  # the gate and the task options: as without them
    for o in range(2):
        assert torch.equal(member(models[0], o), member(models[1], o))
    assert not torch.equal(member(models[0], 2), member(models[1], 2))  # the eigenoptions learn from them
