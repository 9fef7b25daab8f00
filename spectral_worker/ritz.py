"""The Rayleigh–Ritz step: the best eigenvector estimates inside the span of the network's outputs.

A network whose K outputs span the right space can still hand out the wrong vectors one by one:
inside a cluster of near-equal eigenvalues (n=16: λ2, λ3 = 0.02314, 0.02355; λ5..λ8 =
0.2051..0.2160) the objective barely tells the columns apart, and the thesis step turns them
slowly (docs/results.md, "Spectral accuracy"). An eigenoption follows one φ_i, and a proto-value
basis of size s takes the first s columns, so both need the columns themselves right.

Given the outputs F (states × K) on a set of states and the edges between them, with state
weights w (uniform for L, the degree for L f = λ D f, as the network's covariance weighs its
states), the step forms

    G = Fᵀ diag(w) F / Σw,   A = Σ_edges (F(u) − F(v))(F(u) − F(v))ᵀ / Σw

and solves the K × K generalised eigenproblem A c = λ G c. F C, with C the eigenvectors ordered
by λ, are the Ritz vectors: G-orthonormal (the covariance the network's Cholesky layer aims at)
and, for each λ, the vector of the span whose Rayleigh quotient is stationary. Where the span is
right, they are the eigenvectors, whatever rotation the columns had.

The network's first output is constant (the eigenvector of λ = 0, exactly); the step keeps it
first and solves the rest on the outputs made w-orthogonal to it, so the rotation's first column
is the constant alone and ``fold`` can write the rotation into the network's last linear layer
without changing its architecture (the published weights keep their model spec).

Signs: each Ritz vector is turned to have a positive G-inner product with the output of the same
index, so a network that is already right is left almost as it is, and the published functions
do not flip from one version to the next.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

RANK_TOL = 1e-10  # smallest eigenvalue of G, relative to its largest (unit-diagonal scaling), that counts
CONSTANT_TOL = 1e-5  # relative spread of a column that is still the constant


@dataclass(frozen=True)
class Ritz:
    rotation: np.ndarray  # (K, K): F @ rotation are the Ritz vectors, ordered by value
    values: np.ndarray  # (K,) their Rayleigh quotients (Ritz values), the constant's first


def _check(f: np.ndarray, src: np.ndarray, dst: np.ndarray, weights, edge_weights):
    f = np.asarray(f, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] < 1 or f.shape[0] < f.shape[1]:
        raise ValueError(f"Ritz step: outputs must be (states, K) with states >= K, got shape {f.shape}")
    if not np.isfinite(f).all():
        raise ValueError(f"Ritz step: the outputs have {int((~np.isfinite(f)).sum())} non-finite values")
    src, dst = np.asarray(src, dtype=np.int64), np.asarray(dst, dtype=np.int64)
    if src.shape != dst.shape or src.ndim != 1 or src.size == 0:
        raise ValueError(f"Ritz step: needs at least one edge, src and dst of one length (got {src.shape}, "
                         f"{dst.shape})")
    if min(src.min(), dst.min()) < 0 or max(src.max(), dst.max()) >= f.shape[0]:
        raise ValueError(f"Ritz step: edge ends must be state indices in [0, {f.shape[0]})")
    w = np.ones(f.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (f.shape[0],) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise ValueError(f"Ritz step: state weights must be {f.shape[0]} finite non-negative numbers, not all 0")
    e = np.ones(src.size) if edge_weights is None else np.asarray(edge_weights, dtype=np.float64)
    if e.shape != src.shape or not np.isfinite(e).all() or (e < 0).any():
        raise ValueError(f"Ritz step: edge weights must be {src.size} finite non-negative numbers")
    return f, src, dst, w, e


def forms(f, src, dst, weights=None, edge_weights=None) -> tuple[np.ndarray, np.ndarray]:
    """(G, A): the weighted covariance of the outputs and their edge form, both over Σw (module doc)."""
    f, src, dst, w, e = _check(f, src, dst, weights, edge_weights)
    total = w.sum()
    g = (f * w[:, None]).T @ f / total
    d = f[src] - f[dst]
    a = (d * e[:, None]).T @ d / total
    return (g + g.T) / 2, (a + a.T) / 2


def _require_full_rank(g: np.ndarray, what: str) -> None:
    scale = np.sqrt(np.clip(np.diag(g), 0, None))
    if (scale <= 0).any():
        raise ValueError(f"Ritz step: {what} has a column that is zero on every state (rank-deficient G)")
    eig = np.linalg.eigvalsh(g / np.outer(scale, scale))
    rank = int((eig > RANK_TOL * eig.max()).sum())
    if rank < g.shape[0]:
        raise ValueError(f"Ritz step: {what} are linearly dependent on these states: G has rank {rank} of "
                         f"{g.shape[0]} (smallest relative eigenvalue {eig.min():.3g})")


def ritz(f, src, dst, weights=None, edge_weights=None, constant_first: bool = True) -> Ritz:
    """The Ritz rotation of outputs ``f`` (states × K) on the graph of edges (``src``, ``dst``, state indices).

    ``weights``: per state (None: uniform, the combinatorial L; the degree: L f = λ D f);
    ``edge_weights``: per edge (None: 1). ``constant_first``: column 0 is the network's constant,
    kept first (module doc). ValueError on non-finite outputs, bad edges or weights, a column 0
    that is not constant, or outputs that are linearly dependent on these states."""
    from scipy.linalg import eigh

    g, a = forms(f, src, dst, weights, edge_weights)
    k = g.shape[0]
    if not constant_first:
        _require_full_rank(g, "the outputs")
        values, c = eigh(a, g)
        return Ritz(_signed(c, g), values)
    col = np.asarray(f, dtype=np.float64)[:, 0]
    if not np.abs(col).max() > 0 or np.ptp(col) > CONSTANT_TOL * np.abs(col).max():
        raise ValueError("Ritz step: the first output is not constant (constant_first needs the network's "
                         f"constant there; its values span {np.ptp(col):.3g})")
    # the other outputs made w-orthogonal to the constant, as coefficients: F P
    p = np.vstack([-g[:1, 1:] / g[0, 0], np.eye(k - 1)])
    g_rest, a_rest = p.T @ g @ p, p.T @ a @ p
    rotation = np.zeros((k, k))
    rotation[0, 0] = 1 / np.sqrt(g[0, 0])
    values = np.zeros(k)
    values[0] = a[0, 0] / g[0, 0]
    if k > 1:
        _require_full_rank(g_rest, "the outputs beside the constant")
        values[1:], c = eigh((a_rest + a_rest.T) / 2, (g_rest + g_rest.T) / 2)
        rotation[:, 1:] = p @ c
        rotation = _signed(rotation, g)
    return Ritz(rotation, values)


def _signed(rotation: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Columns turned so that each Ritz vector has a positive G-inner product with the output of its index."""
    signs = np.sign(np.einsum("ij,ij->j", g, rotation))
    return rotation * np.where(signs == 0, 1.0, signs)


def outputs(trainer, obs, chunk: int = 8192) -> np.ndarray:
    """(N, K) float64 outputs of a trainer's network at observations, ``chunk`` states at a time."""
    obs = np.asarray(obs)
    return np.concatenate([trainer.evaluate_on(obs[i:i + chunk]) for i in range(0, len(obs), chunk)])


def of_store(trainer, store) -> Ritz:
    """The Ritz rotation of a trainer's outputs on the graph a ``GraphStore`` (or an ``ExactSampler``) holds:
    its states uniformly weighted, as the worker draws them, its edges once each."""
    n = store.num_states if hasattr(store, "num_states") else len(store.obs)
    m = store.num_edges if hasattr(store, "num_edges") else store.src.size
    return ritz(outputs(trainer, store.obs[:n]), store.src[:m], store.dst[:m])


def fold(net, chol, rotation: np.ndarray, whitened: bool = True):
    """Copies of a spectral ``net`` and its Cholesky layer ``chol`` whose outputs are the old ones times
    ``rotation``: chol(net(x)) becomes chol(net(x)) @ rotation (``whitened``; else net(x) @ rotation).

    The outputs are Ŷ C⁻ᵀ with Ŷ = [1, body(x)]; so the new ones are Ŷ T with T = C⁻ᵀ R. T's first
    column must be the constant alone (``ritz`` with ``constant_first`` gives that); the rest goes into
    the body's last linear layer (W' = T₁ᵀ W, b' = T₁ᵀ b + t₀, T₁ = T[1:, 1:], t₀ = T[0, 1:]) and the
    Cholesky factor becomes diag(1 / T₀₀, 1, ..., 1), which scales the constant and nothing else."""
    import torch

    r = np.asarray(rotation, dtype=np.float64)
    k = net.k
    if r.shape != (k, k) or not np.isfinite(r).all():
        raise ValueError(f"fold: the rotation must be a finite ({k}, {k}) matrix, got shape {r.shape}")
    if whitened:
        factor = chol.factor.detach().double().numpy()
        t = np.linalg.solve(factor.T, r)  # C⁻ᵀ R
    else:
        t = r
    if np.abs(t[1:, 0]).max(initial=0.0) > 1e-9 * abs(t[0, 0]) or t[0, 0] == 0:
        raise ValueError("fold: the rotation's first column must keep the constant output alone")
    net2, chol2 = copy.deepcopy(net), copy.deepcopy(chol)
    last = net2.body[-1]
    w = last.weight.detach().double().numpy()
    b = last.bias.detach().double().numpy()
    t1, t0 = t[1:, 1:], t[0, 1:]
    with torch.no_grad():
        last.weight.copy_(torch.from_numpy(t1.T @ w))
        last.bias.copy_(torch.from_numpy(t1.T @ b + t0))
        new_factor = np.eye(k)
        new_factor[0, 0] = 1 / t[0, 0]
        chol2.factor.copy_(torch.from_numpy(new_factor))
        chol2.sigma.copy_(torch.from_numpy(new_factor @ new_factor.T))
    return net2, chol2
