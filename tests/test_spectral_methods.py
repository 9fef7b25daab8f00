"""The thesis' spectral update and the baselines, on graphs whose eigenvectors are known."""

import numpy as np
import pytest
import torch

from nets.spectral import sequential_quotient
from spectral_worker.baselines import Batch
from spectral_worker.thesis_step import ThesisStep, ThesisStepConfig, grassmann_distance, independence
from spectral_worker.train import SpectralConfig, SpectralTrainer
from tests.factories import FullPath


def _path_spectrum(n):
    lap = np.diag(np.r_[1, 2 * np.ones(n - 2), 1]) - np.eye(n, k=1) - np.eye(n, k=-1)
    return np.linalg.eigh(lap)


def _cosines(trainer, n, vectors, k):
    f = trainer.evaluate_on(np.eye(n, dtype=np.uint8))
    return np.abs((f / np.linalg.norm(f, axis=0)).T @ vectors[:, :k]).diagonal()


@pytest.mark.slow
def test_thesis_update_recovers_the_path_eigenvectors_in_order():
    torch.set_num_threads(1)
    n, k = 8, 4
    values, vectors = _path_spectrum(n)  # distinct eigenvalues: each vector is determined up to sign
    trainer = SpectralTrainer("onehot", (n,), n, SpectralConfig(method="thesis", k=k, alpha=0.5, hidden=(32,), seed=1))
    for _ in range(300):
        info = trainer.step(FullPath(n))
    cos = _cosines(trainer, n, vectors, k)
    assert (cos > 0.99).all(), cos
    assert info["loss"] == pytest.approx(np.sum((k - np.arange(k)) * values[:k]), rel=0.02)


@pytest.mark.parametrize("gn_subsample", [1, 2])
@pytest.mark.slow
def test_thesis_step_never_accepts_a_worse_quotient(gn_subsample):
    torch.set_num_threads(1)
    n, k = 8, 3
    trainer = SpectralTrainer("onehot", (n,), n, SpectralConfig(method="thesis", k=k, hidden=(16,), seed=2,
                                                                max_change=10.0, gn_subsample=gn_subsample))
    for _ in range(40):
        info = trainer.step(FullPath(n))
        if info["accepted"]:
            assert info["quotient_after"] <= info["quotient"] + 1e-6
        else:
            assert info["quotient_after"] == info["quotient"]


def test_thesis_step_is_safe_on_a_rank_deficient_batch():
    net = torch.nn.Linear(4, 3)
    torch.nn.init.zeros_(net.weight)
    x = torch.randn(32, 4)
    step = ThesisStep(list(net.parameters()))

    def outputs():
        return torch.cat([torch.ones(32, 1), net(x)], 1)  # every column constant: covariance of rank 1

    def quotient():
        y = outputs()
        return sequential_quotient(y, y[:16], y[16:])[0]

    info = step.step(quotient, outputs)
    assert np.isfinite(info["quotient"]) and all(torch.isfinite(p).all() for p in net.parameters())


def test_grassmann_distance_is_zero_exactly_on_orthonormal_outputs():
    q, _ = torch.linalg.qr(torch.randn(100, 4, dtype=torch.float64))
    y = q * 10.0  # Y/√m orthonormal
    assert float(grassmann_distance(y)) == pytest.approx(0.0, abs=1e-12)
    assert float(grassmann_distance(2 * y)) == pytest.approx(4.0, rel=1e-9)  # four σ = 2


def _span_similarity(trainer, n, vectors, k):
    f = trainer.evaluate_on(np.eye(n, dtype=np.uint8))
    qf, _ = np.linalg.qr(f)
    return float(np.mean(np.linalg.svd(qf.T @ vectors[:, :k], compute_uv=False) ** 2))


@pytest.mark.slow
def test_allo_learns_the_span_without_nans():
    torch.set_num_threads(1)
    n, k = 8, 3
    _, vectors = _path_spectrum(n)
    trainer = SpectralTrainer("onehot", (n,), n, SpectralConfig(method="allo", k=k, lr=3e-3, hidden=(32,), seed=0))
    before = _span_similarity(trainer, n, vectors, k)
    for _ in range(600):
        info = trainer.step(FullPath(n))
    assert np.isfinite(info["loss"]) and np.isfinite(info["rayleigh"]).all()
    assert _span_similarity(trainer, n, vectors, k) > max(before, 0.9)


def test_spectralnet_whitens_each_batch_brutally_and_stays_finite():
    # SpectralNet's layer is the batch's own Cholesky factor, frozen for the gradient step; its
    # loss Tr(YᵀLY) is minimised by shrinking the raw outputs, which the next layer undoes
    # (the failure the thesis describes), so only finiteness and the per-batch layer are asserted.
    torch.set_num_threads(1)
    n, k = 8, 3
    cfg = SpectralConfig(method="spectralnet", k=k, lr=1e-3, hidden=(32,), seed=0)
    trainer = SpectralTrainer("onehot", (n,), n, cfg)
    sampler = FullPath(n)
    x = trainer.net.preprocess(sampler.obs)
    for _ in range(200):
        with torch.no_grad():
            raw = trainer.net(x)
        info = trainer.step(sampler)
        # the layer is exactly this batch's covariance, taken before the gradient step
        assert torch.allclose(trainer.chol.sigma, raw.T @ raw / n, atol=1e-6)
    assert np.isfinite(info["loss"]) and np.isfinite(trainer.evaluate_on(sampler.obs)).all()


def test_config_rejects_unknown_methods_and_bad_rates():
    with pytest.raises(ValueError, match="method must be one of"):
        SpectralConfig(method="sgd")
    with pytest.raises(ValueError, match="alpha"):
        SpectralConfig(alpha=0.0)
    with pytest.raises(ValueError, match="gn_subsample"):
        SpectralConfig(gn_subsample=0)
    with pytest.raises(ValueError, match="decay=1.5"):
        SpectralConfig(decay=1.5)
    with pytest.raises(ValueError, match="patience=0"):
        SpectralConfig(patience=0)
    with pytest.raises(ValueError, match="damping=0"):
        SpectralConfig(damping=0.0)


def test_independence_is_one_for_orthogonal_columns_and_zero_for_a_collapsed_one():
    y = torch.linalg.qr(torch.randn(64, 4, dtype=torch.float64))[0] * torch.tensor([1.0, 3.0, 0.1, 7.0])
    assert independence(y) == pytest.approx(1.0, abs=1e-9)  # scale-free
    y[:, 2] = 2.0 * y[:, 0] - y[:, 1]
    assert independence(y) < 1e-12


@pytest.mark.parametrize("guarded", [True, False])
@pytest.mark.slow
def test_thesis_step_refuses_to_collapse_a_column_onto_the_constant(guarded):
    """A quotient that rewards collapse, as the jittered sampled quotient does near it: the
    second output is w·1 + (1−w)·f and the objective 1 − w. Unguarded, the steps drive
    the column onto the constant; guarded, none that crosses the floor is accepted."""
    f = torch.linspace(-1, 1, 32).unsqueeze(1)
    theta = torch.nn.Parameter(torch.zeros(1))
    floor = 1e-6 if guarded else 0.0
    step = ThesisStep([theta], ThesisStepConfig(min_independence=floor, max_change=1.0))

    def outputs():
        w = torch.sigmoid(theta)
        return torch.cat([torch.ones(32, 1), w + (1 - w) * f], 1)

    def quotient():
        return 1 - torch.sigmoid(theta).sum()

    collapsed = 0
    for _ in range(300):
        collapsed += step.step(quotient, outputs).get("collapsed_trials", 0)
    if guarded:
        assert independence(outputs()) >= floor and collapsed > 0
    else:
        assert independence(outputs()) < 1e-6 and collapsed == 0


def test_batch_carries_edges_per_state():
    b = Batch(torch.zeros(2, 1), torch.zeros(1, 1), torch.zeros(1, 1), 1.5)
    assert b.edges_per_state == 1.5


@pytest.mark.parametrize("test", ["window", "reference"])
def test_rates_decay_when_the_chosen_improvement_test_fails(test):
    """Step 6 with a window of 2: improving batch quotients but a reference quotient
    that stops improving lower the rates only under the reference test."""
    net = torch.nn.Linear(4, 3)
    step = ThesisStep(list(net.parameters()))
    step.cfg.patience, step.cfg.decay = 2, 0.5
    reference = iter([1.0, 1.0, 1.0])
    ceiling, rate = step.ceiling, step.rate
    for value in [5.0, 5.0, 4.0, 4.0, 3.0, 3.0]:  # window means 5, 4, 3: improving
        info = step._after({}, value, (lambda: next(reference)) if test == "reference" else None)
    assert "decay_test" in info
    if test == "window":
        assert (step.ceiling, step.rate) == (ceiling, rate)
    else:  # the reference never beat its first value: two failed windows
        assert step.ceiling == pytest.approx(ceiling * 0.25) and step.rate == pytest.approx(rate * 0.25)


def test_thesis_method_keeps_its_first_batch_as_the_reference():
    torch.set_num_threads(1)
    n = 8
    trainer = SpectralTrainer("onehot", (n,), n, SpectralConfig(method="thesis", k=3, hidden=(16,), seed=2,
                                                                decay_test="reference", patience=2))
    infos = [trainer.step(FullPath(n))]
    first = trainer.method.reference
    assert first is not None
    infos += [trainer.step(FullPath(n)) for _ in range(3)]
    assert trainer.method.reference is first  # later batches do not replace it
    assert "decay_test" in infos[1] and "decay_test" in infos[3]
    with pytest.raises(ValueError, match="decay_test"):
        SpectralConfig(decay_test="noisy")


def test_shuffled_sampler_covers_every_state_and_edge_once_per_pass():
    from actors.fourrooms import make_layout
    from spectral_worker.train import ExactSampler

    room = make_layout("classic", None)
    iid, shuffled = ExactSampler(room, "onehot"), ExactSampler(room, "onehot", shuffled=True)
    rng = np.random.default_rng(0)
    n, e = len(shuffled.obs), shuffled.src.size
    states = shuffled.sample_states(3 * n, rng).reshape(3 * n, -1)
    _, counts = np.unique(states, axis=0, return_counts=True)
    assert counts.size == n and (counts == 3).all()  # three whole passes
    u, v = shuffled.sample_edges(2 * e + 5, rng)  # two passes and the start of a third
    assert len(u) == 2 * e + 5
    pairs = np.unique(np.stack([u.reshape(len(u), -1), v.reshape(len(v), -1)], 1).reshape(len(u), -1), axis=0)
    assert len(pairs) == e
    _, iid_counts = np.unique(iid.sample_states(3 * n, rng).reshape(3 * n, -1), axis=0, return_counts=True)
    assert not (iid_counts == 3).all()  # independent draws do not balance


def _repeating_batch(seed=0):
    """A batch of 64 states and 48 edges drawn with repeats from 6 states and their 5 path edges."""
    g = torch.Generator().manual_seed(seed)
    eye = torch.eye(6)
    s = torch.randint(0, 6, (64,), generator=g)
    e = torch.randint(0, 5, (48,), generator=g)
    return Batch(eye[s], eye[e], eye[e + 1], 5 / 6)


def test_a_distinct_batch_gives_the_full_batch_means_from_fewer_rows():
    from spectral_worker.baselines import distinct, edge_form, scaled

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(6, 16), torch.nn.Tanh(), torch.nn.Linear(16, 3))
    full = _repeating_batch()
    d = distinct(full)
    assert d.states.shape == (6, 6) and d.u.shape == (5, 6) and d.v.shape == (5, 6)
    assert d.edges_per_state == full.edges_per_state

    def means(b):
        y = scaled(net(b.states), b.state_scale)
        yu, yv = scaled(net(b.u), b.edge_scale), scaled(net(b.v), b.edge_scale)
        q = sequential_quotient(y, yu, yv, b.edges_per_state)[0]
        grad = torch.cat([p.reshape(-1) for p in torch.autograd.grad(q, list(net.parameters()))])
        return y.T @ y / y.shape[0], edge_form(yu, yv, b.edges_per_state), q, grad, grassmann_distance(y)

    for a, b in zip(means(full), means(d)):  # the same to float32 round-off, relative to each one's size
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(a.detach().abs().max()))
    # each distinct edge keeps its own orientation: (u, v) pairs, not states
    assert torch.equal(d.v.argmax(1), d.u.argmax(1) + 1)


def test_a_batch_without_repeats_is_kept_whole():
    from spectral_worker.baselines import distinct

    eye = torch.eye(8)
    b = Batch(eye, eye[:7], eye[1:], 7 / 8)
    d = distinct(b)
    assert d.states is b.states and d.u is b.u and d.state_scale is None and d.edge_scale is None


class _DrawnPath(FullPath):
    """Uniform draws, with repeats, from a path graph's states and edges."""

    def sample_states(self, m, rng):
        return self.obs[rng.integers(len(self.obs), size=m)]

    def sample_edges(self, m, rng):
        e = rng.integers(self.src.size, size=m)
        return self.obs[self.src[e]], self.obs[self.dst[e]]


@pytest.mark.parametrize("every_row", [True, False])
def test_the_thesis_method_runs_the_network_once_per_distinct_state_unless_told_otherwise(every_row):
    torch.set_num_threads(1)
    n = 8
    trainer = SpectralTrainer("onehot", (n,), n, SpectralConfig(method="thesis", k=3, hidden=(16,), seed=2,
                                                                state_batch=256, edge_batch=256,
                                                                distinct=not every_row))
    rows = []
    trainer.net.register_forward_pre_hook(lambda module, args: rows.append(args[0].shape[0]))
    infos = [trainer.step(_DrawnPath(n)) for _ in range(3)]
    assert all(np.isfinite(i["loss"]) for i in infos) and any(i["accepted"] for i in infos)
    assert max(rows) == (256 if every_row else n)
