"""The Rayleigh–Ritz step (spectral_worker/ritz.py): it undoes rotations inside the span, and folds into the net."""

import numpy as np
import pytest
import scipy.linalg
import torch

from actors.fourrooms import adjacency, laplacian, make_layout
from nets.spectral import CholeskyLayer, SpectralNetwork, build_spectral
from protocol.models import load_weights, spectral_spec, to_weights
from spectral_worker import ritz
from spectral_worker.spectrum import exact_spectrum, score

ROOM = make_layout("thesis", 16)


def edges(room):
    w = adjacency(room).tocoo()
    keep = w.row < w.col
    return w.row[keep], w.col[keep]


def mixed(vectors, groups, k, seed):
    """The first k columns, each near-degenerate block turned by a random rotation, then every column mixed
    with the ones before it and the constant (as a lagging whitening leaves them), the constant kept first."""
    rng = np.random.default_rng(seed)
    f = vectors[:, :k].copy()
    for g in groups:
        idx = [i for i in g if i < k]
        if len(idx) > 1:
            q, _ = np.linalg.qr(rng.standard_normal((len(idx), len(idx))))
            f[:, idx] = f[:, idx] @ q
    tri = np.triu(rng.normal(scale=0.3, size=(k, k)), 1) + np.diag(rng.uniform(0.5, 2, size=k))
    tri[1:, 0] = 0
    return f @ tri


def test_ritz_undoes_rotations_inside_near_degenerate_blocks():
    spec = exact_spectrum(ROOM)
    f = mixed(spec.vectors, spec.groups, 8, seed=0)
    before = score(f, spec)
    assert before["strict_score"] < 0.9 and before["subspace_similarity"] == pytest.approx(1.0)
    r = ritz.ritz(f, *edges(ROOM))
    y = f @ r.rotation
    after = score(y, spec)
    assert after["strict_score"] == pytest.approx(1.0, abs=1e-8)
    assert np.allclose(r.values, spec.values[:8], atol=1e-10)  # the Ritz values are the eigenvalues
    assert np.allclose(y.T @ y / y.shape[0], np.eye(8), atol=1e-10)  # identity covariance, as the network's
    assert np.ptp(y[:, 0]) < 1e-12 and y[0, 0] > 0  # the constant stays first


def test_ritz_with_degree_weights_finds_the_generalised_eigenvectors():
    lap = laplacian(ROOM).toarray()
    deg = np.diag(lap).copy()
    values, vectors = scipy.linalg.eigh(lap, np.diag(deg))
    groups = [range(0, 1), range(1, 3), range(3, 4), range(4, 8)]
    f = mixed(vectors, groups, 8, seed=1)
    r = ritz.ritz(f, *edges(ROOM), weights=deg)
    y = f @ r.rotation
    cos = np.abs(np.einsum("ij,ij->j", y * deg[:, None], vectors[:, :8])) / np.sqrt(
        np.einsum("ij,ij->j", y * deg[:, None], y) * np.einsum("ij,ij->j", vectors[:, :8] * deg[:, None],
                                                              vectors[:, :8]))
    assert cos == pytest.approx(np.ones(8), abs=1e-8)
    assert np.allclose(r.values, values[:8], atol=1e-10)


def test_exact_vectors_are_left_as_they_are():
    spec = exact_spectrum(ROOM)
    f = spec.vectors[:, :8] * np.sqrt(ROOM.num_free) * np.where(np.arange(8) % 2, -1, 1)
    r = ritz.ritz(f, *edges(ROOM))
    assert np.allclose(r.rotation, np.eye(8), atol=1e-8)  # signs kept too


def test_bad_input_is_named():
    spec = exact_spectrum(ROOM)
    src, dst = edges(ROOM)
    f = spec.vectors[:, :6].copy()
    bad = f.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        ritz.ritz(bad, src, dst)
    dependent = f.copy()
    dependent[:, 4] = dependent[:, 1] - 2 * dependent[:, 2]
    with pytest.raises(ValueError, match="rank 4 of 5"):
        ritz.ritz(dependent, src, dst)
    with pytest.raises(ValueError, match="rank 5 of 6"):
        ritz.ritz(dependent, src, dst, constant_first=False)
    with pytest.raises(ValueError, match="not constant"):
        ritz.ritz(f[:, 1:], src, dst)
    with pytest.raises(ValueError, match="edge ends"):
        ritz.ritz(f, src, dst + ROOM.num_free)
    with pytest.raises(ValueError, match="at least one edge"):
        ritz.ritz(f, src[:0], dst[:0])
    with pytest.raises(ValueError, match="state weights"):
        ritz.ritz(f, src, dst, weights=-np.ones(ROOM.num_free))


def network(k=6, seed=0):
    torch.manual_seed(seed)
    net = SpectralNetwork("coords", (2,), 16, k, (32, 32))
    chol = CholeskyLayer(k)
    x = net.preprocess(ROOM.free_cells)
    chol.update(net(x), alpha=1.0)  # a real, non-identity factor
    return net, chol, x


def test_folded_network_gives_the_rotated_outputs_in_the_same_spec():
    net, chol, x = network()
    with torch.no_grad():
        y = chol(net(x)).double().numpy()
    r = ritz.ritz(y, *edges(ROOM))
    net2, chol2 = ritz.fold(net, chol, r.rotation)
    with torch.no_grad():
        y2 = chol2(net2(x)).double().numpy()
        unchanged = chol(net(x)).double().numpy()
    assert np.allclose(y2, y @ r.rotation, atol=2e-4 * np.abs(y2).max())
    assert np.array_equal(unchanged, y)  # the original is not touched
    # through the wire: the same spec builds it, and the Ritz values come out in order
    spec = spectral_spec("coords", (2,), 16, 6, (32, 32))
    fresh = build_spectral(spec)
    load_weights(fresh, to_weights(torch.nn.ModuleDict({"net": net2, "chol": chol2}), spec, 1))
    with torch.no_grad():
        y3 = fresh["chol"](fresh["net"](x)).double().numpy()
    assert np.allclose(y3, y2, atol=1e-6)
    lap = laplacian(ROOM).toarray()
    quotients = np.einsum("ij,ij->j", y3, lap @ y3) / np.einsum("ij,ij->j", y3, y3)
    assert np.all(np.diff(quotients) > -1e-6) and quotients == pytest.approx(r.values, rel=1e-3, abs=1e-6)


def test_fold_without_whitening_and_bad_rotations():
    net, chol, x = network(seed=1)
    with torch.no_grad():
        y = net(x).double().numpy()
    r = ritz.ritz(y, *edges(ROOM))
    net2, chol2 = ritz.fold(net, chol, r.rotation, whitened=False)
    with torch.no_grad():
        y2 = chol2(net2(x)).double().numpy()
    assert np.allclose(y2, y @ r.rotation, atol=2e-4 * np.abs(y2).max())
    mixing = np.eye(6)
    mixing[2, 0] = 0.5  # would put a non-constant output into the constant column
    with pytest.raises(ValueError, match="constant"):
        ritz.fold(net, chol, mixing)
    with pytest.raises(ValueError, match=r"\(6, 6\)"):
        ritz.fold(net, chol, np.eye(5))
