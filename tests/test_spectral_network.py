import numpy as np
import pytest
import torch

from actors.fourrooms import make_layout
from nets.keypoints import KEYPOINTS, AxisSoftArgmax, profiles
from nets.spectral import CholeskyLayer, SpectralNetwork, eigenoption_reward, safe_cholesky, sequential_quotient
from spectral_worker.train import ExactSampler, SpectralConfig, SpectralTrainer
from tests.factories import FullPath


def test_cholesky_layer_orthonormalises():
    g = torch.Generator().manual_seed(0)
    raw = torch.cat([torch.ones(500, 1), torch.randn(500, 4, generator=g) @ torch.randn(4, 4, generator=g)], 1)
    layer = CholeskyLayer(5, alpha=1.0)
    layer.update(raw)
    y = layer(raw)
    assert torch.allclose(y.T @ y / 500, torch.eye(5), atol=1e-4)
    slow = CholeskyLayer(5, alpha=0.2)
    for _ in range(60):
        slow.update(raw)
    y = slow(raw)
    assert torch.allclose(y.T @ y / 500, torch.eye(5), atol=1e-3)
    assert torch.allclose(y[:, 0], y[0, 0].expand(500))  # the constant column stays constant


def test_rank_deficient_batches_give_no_nans():
    raw = torch.ones(64, 4)  # every column constant: covariance of rank 1
    layer = CholeskyLayer(4, alpha=1.0)
    layer.update(raw)
    assert torch.isfinite(layer.factor).all() and torch.isfinite(layer(raw)).all()
    assert torch.isfinite(safe_cholesky(torch.zeros(3, 3))).all()
    y = layer(raw)
    loss, diag = sequential_quotient(y, y[:10], y[10:20])
    assert torch.isfinite(loss) and torch.isfinite(diag).all()
    nan_batch = torch.full((8, 4), float("nan"))
    layer.update(nan_batch)  # ignored, not absorbed into the running covariance
    assert torch.isfinite(layer.sigma).all()


@pytest.mark.slow
def test_sequential_quotient_orders_the_eigenvectors_of_a_path():
    torch.set_num_threads(1)
    n, k = 8, 4
    lap = np.diag(np.r_[1, 2 * np.ones(n - 2), 1]) - np.eye(n, k=1) - np.eye(n, k=-1)
    values, vectors = np.linalg.eigh(lap)  # distinct eigenvalues: each vector is determined up to sign
    trainer = SpectralTrainer("onehot", (n,), n, SpectralConfig(method="adam", k=k, lr=3e-3, alpha=1.0, hidden=(32,),
                                                                objective="quotient", seed=1))
    for _ in range(800):
        stats = trainer.step(FullPath(n))
    f = trainer.evaluate_on(np.eye(n, dtype=np.uint8))
    cos = np.abs((f / np.linalg.norm(f, axis=0)).T @ vectors[:, :k]).diagonal()
    assert (cos > 0.99).all(), cos
    assert stats["loss"] == pytest.approx(np.cumsum(values[:k]).sum(), rel=0.02)
    assert np.allclose(stats["rayleigh"], values[:k], atol=0.02)


def test_network_shapes_and_constant_column():
    for obs, shape in [("coords", (4,)), ("onehot", (2, 8, 8)), ("rgb", (8, 8, 3))]:
        net = SpectralNetwork(obs, shape, 8, k=5, hidden=(16,))
        x = net.preprocess(np.zeros((3, *shape), np.uint8 if obs != "coords" else np.int64))
        out = net(x)
        assert out.shape == (3, 5) and torch.equal(out[:, 0], torch.ones(3))
    with pytest.raises(ValueError, match="k must be"):
        SpectralNetwork("coords", (4,), 8, k=1)


def test_eigenoption_reward():
    phi_s = torch.tensor([[1.0, 0.2, 0.0], [1.0, 0.5, 1.0]])
    phi_n = torch.tensor([[1.0, 0.7, 0.0], [1.0, 0.1, 3.0]])
    assert torch.allclose(eigenoption_reward(phi_s, phi_n, 1), torch.tensor([0.5, -0.4]))
    assert torch.allclose(eigenoption_reward(phi_s, phi_n, 2, sign=-1), torch.tensor([0.0, -2.0]))
    with pytest.raises(ValueError):
        eigenoption_reward(phi_s, phi_n, 1, sign=0)


def test_axis_soft_argmax_reports_where_a_colour_is():
    layer = AxisSoftArgmax(1, 5, 7)
    with torch.no_grad():
        layer.detect.weight.copy_(torch.tensor([[1.0, -1.0, 0.0]]))  # red minus green: zero on every grey
        layer.log_scale.fill_(4.0)  # sharp: the softmax is all but an argmax
    frames = torch.full((2, 5, 7, 3), 0.5)
    frames[:, 0] = 1.0  # a white row and a black column: background the detector must ignore
    frames[:, :, 2] = 0.0
    frames[0, 4, 1] = torch.tensor([1.0, 0.0, 0.0])  # row 4 of 0..4 (y = +1), column 1 of 0..6 (x = -2/3)
    frames[1, 0, 6] = torch.tensor([1.0, 0.0, 0.0])  # y = -1, x = +1
    xy = layer(profiles(frames))
    assert torch.allclose(xy, torch.tensor([[-2 / 3, 1.0], [1.0, -1.0]]), atol=1e-3)
    assert torch.allclose(layer(profiles(torch.full((1, 5, 7, 3), 0.5))), torch.zeros(1, 2), atol=1e-6)


def test_axis_soft_argmax_on_a_square_frame_gives_every_x_then_every_y():
    layer = AxisSoftArgmax(2, 6, 6)  # square frames take the one-softmax path
    with torch.no_grad():
        layer.detect.weight.copy_(torch.tensor([[1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]))  # red, green
        layer.log_scale.fill_(4.0)
    frames = torch.full((1, 6, 6, 3), 0.5)
    frames[0, 5, 0] = torch.tensor([1.0, 0.0, 0.0])  # red at x = -1, y = +1
    frames[0, 0, 5] = torch.tensor([0.0, 1.0, 0.0])  # green at x = +1, y = -1
    assert torch.allclose(layer(profiles(frames)), torch.tensor([[-1.0, 1.0, 1.0, -1.0]]), atol=1e-3)


def test_keypoints_encoder_tells_neighbouring_agent_cells_apart():
    net = SpectralNetwork("rgb", (8, 8, 3), 8, k=3, hidden=(16,), encoder="keypoints")
    frames = np.full((2, 8, 8, 3), 255, np.uint8)
    frames[0, 3, 3] = frames[1, 3, 4] = (255, 0, 0)  # the agent one cell apart
    feats = net.features(net.preprocess(frames))
    assert feats.shape == (2, 2 * KEYPOINTS)
    assert not torch.allclose(feats[0], feats[1])
    with pytest.raises(ValueError, match="rgb encoder"):
        SpectralNetwork("rgb", (8, 8, 3), 8, k=3, encoder="pooling")
    with pytest.raises(ValueError, match="encoder must be"):
        SpectralConfig(encoder="pooling")


def test_spectral_spec_names_its_encoder_and_old_specs_build_flatten():
    from nets.spectral import build_spectral
    from protocol.models import spectral_spec

    spec = spectral_spec("rgb", (8, 8, 3), 8, 3, hidden=(16,), encoder="keypoints")
    assert any(isinstance(m, AxisSoftArgmax) for m in build_spectral(spec)["net"].modules())
    del spec.params["encoder"]
    assert not any(isinstance(m, AxisSoftArgmax) for m in build_spectral(spec)["net"].modules())


def test_keypoints_centre_is_set_once_and_travels_with_the_weights():
    from nets.spectral import build_spectral
    from protocol.models import load_weights, spectral_spec, to_weights

    spec = spectral_spec("rgb", (6, 6, 3), 6, 3, hidden=(8,), encoder="keypoints")
    model = build_spectral(spec)
    net = model["net"]
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (10, 6, 6, 3), dtype=np.uint8)
    x = net.preprocess(frames)
    assert x.shape == (10, 12, 3)
    net.calibrate(x)
    net.calibrate(x + 1.0)  # the first batch's centre stays
    assert torch.allclose(net.features.centre, x.mean(0))
    fresh = build_spectral(spec)
    load_weights(fresh, to_weights(model, spec, version=1))
    assert fresh["net"].features.calibrated.item() == 1.0
    assert torch.allclose(fresh["net"](x), net(x))


def test_running_standardisation_of_the_positions():
    layer = AxisSoftArgmax(2, 6, 6, rate=0.5)
    rng = np.random.default_rng(0)
    x = profiles(torch.as_tensor(rng.random((40, 6, 6, 3)), dtype=torch.float32))
    layer.calibrate(x)  # the first call sets mean and spread from the batch
    out = layer(x).detach()
    assert torch.allclose(out.mean(0), torch.zeros(4), atol=1e-5)
    assert torch.allclose(out.std(0), torch.ones(4), atol=1e-4)
    raw = layer._positions(x * 3).detach()
    before = layer.mean.clone()
    layer.calibrate(x * 3)  # later calls move at the rate
    assert torch.allclose(layer.mean, 0.5 * before + 0.5 * raw.mean(0), atol=1e-6)
    assert torch.equal(AxisSoftArgmax(2, 6, 6).scale, torch.ones(4))  # rate 0: positions as they are


def test_onehot_planes_are_read_as_the_agents_cell():
    """keypoints on onehot planes gives the MLP the lit cell's (row, col), as coords would; flatten the raw plane."""
    from nets.spectral import PlanePositions

    n = 8
    planes = torch.zeros(3, 1, n, n)
    for b, (r, c) in enumerate([(1, 1), (3, 6), (6, 2)]):
        planes[b, 0, r, c] = 1.0
    pos = PlanePositions(n)(planes)
    assert torch.allclose(pos, torch.tensor([[1, 1], [3, 6], [6, 2]], dtype=torch.float32) / (n - 1))
    assert torch.equal(PlanePositions(n)(torch.zeros(1, 1, n, n)), torch.zeros(1, 2))  # empty: 0, not NaN
    keyed = SpectralNetwork("onehot", (1, n, n), n, 4, (16,), encoder="keypoints")
    flat = SpectralNetwork("onehot", (1, n, n), n, 4, (16,), encoder="flatten")
    assert keyed.body[0].in_features == 2 and flat.body[0].in_features == n * n


def _raw_rank_on_classic(encoder: str, k: int = 50) -> int:
    """Numerical rank of a fresh network's k raw outputs over the classic room's centred onehot states."""
    room = make_layout("classic", None)
    sampler = ExactSampler(room, "onehot")
    trainer = SpectralTrainer("onehot", sampler.obs.shape[1:], room.size, SpectralConfig(k=k, encoder=encoder))
    with torch.no_grad():
        y = trainer.net(trainer.net.preprocess(sampler.obs)).double().numpy()
    sv = np.linalg.svd(y - y.mean(0), compute_uv=False)
    return int((sv > 1e-3 * sv[0]).sum())


def test_fifty_outputs_need_flat_onehot_planes():
    # Why bench.spectral_accuracy reads the classic d=50 room flat: the keypoints encoder gives the MLP the
    # agent's two coordinates, and 50 outputs of two inputs start nearly degenerate
    assert _raw_rank_on_classic("flatten") >= 45
    assert _raw_rank_on_classic("keypoints") < 25
