"""Clustering check: spectral clustering of handwritten digits with the spectral network.

The thesis checks the spectral network outside reinforcement learning by
spectral clustering (MNIST, 10 eigenvectors; the accuracies it reports are
``THESIS_MNIST``). This check does the same on scikit-learn's 8×8
digits (1,797 samples, 10 classes, ships offline), so it runs in minutes on
one core:

1. **Features.** The 64 pixel values, standardised per feature
   (``StandardScaler``; constant pixels stay 0). The network sees these rows
   as ``obs="vector"``.
2. **Graph.** ``kneighbors_graph`` with ``--neighbors`` (5) neighbours on the
   standardised features, connectivity weights, symmetrised by
   W = max(A, Aᵀ) (i is joined to j when either is among the other's
   neighbours). On the digits this graph is connected.
3. **Laplacian.** The combinatorial L = D − W, for two reasons: the network's
   sampler, like the graph store's, draws states uniformly and edges
   uniformly, which estimates exactly the combinatorial quotient fᵀLf / fᵀf;
   and on this graph it clusters as well as the normalised ones
   (docs/results.md, "Clustering").
4. **Embedding.** The first ``--k`` (10) eigenvectors, the constant one
   included (it does not move k-means). The exact ones come from a dense
   ``numpy.linalg.eigh``. Learned ones are the trained network's outputs at
   every sample, whitened over all samples (``spectrum.whiten``: Gram-Schmidt
   in column order, what the Cholesky layer converges to), so that the
   layer's lag does not count against the representation; the accuracy of
   the raw layer outputs is reported too. Rows are *not* normalised to unit
   length by default: on this graph row normalisation (Ng-Jordan-Weiss) lowers
   the exact accuracy a little (docs/results.md, "Clustering");
   ``--row-normalize`` turns it on.
5. **k-means** (``KMeans``, 10 clusters, ``n_init=10``, ``random_state`` =
   ``--seed``) and the accuracy after the best one-to-one matching of
   clusters to labels (Hungarian algorithm, ``linear_sum_assignment``).

Rows: ``exact`` (dense eigenvectors), ``thesis`` (the thesis' update) and
``spectralnet`` (a Cholesky factor recomputed from every batch); ``allo``
and ``adam`` are accepted too.

    python -m spectral_worker.cluster --iterations 600 --out runs/cluster/digits.json

The figures measured with that command: docs/results.md, "Clustering".
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment

THESIS_MNIST = {"thesis": 0.6927, "spectralnet": 0.623}  # the thesis' MNIST accuracies, 10 eigenvectors
METHODS = ("exact", "thesis", "spectralnet", "allo", "adam")


# --------------------------------------------------------------------------- metrics

def hungarian_accuracy(labels, clusters) -> float:
    """Accuracy of ``clusters`` against ``labels`` under the best one-to-one matching of their values."""
    labels, clusters = np.asarray(labels).ravel(), np.asarray(clusters).ravel()
    if labels.shape != clusters.shape:
        raise ValueError(f"labels and clusters differ in length: {labels.size} vs {clusters.size}")
    if labels.size == 0:
        raise ValueError("no samples")
    lv, li = np.unique(labels, return_inverse=True)
    cv, ci = np.unique(clusters, return_inverse=True)
    confusion = np.zeros((cv.size, lv.size), dtype=np.int64)
    np.add.at(confusion, (ci, li), 1)
    rows, cols = linear_sum_assignment(confusion, maximize=True)
    return float(confusion[rows, cols].sum() / labels.size)


# --------------------------------------------------------------------------- graph

def knn_graph(x: np.ndarray, neighbors: int = 5) -> sp.csr_matrix:
    """Symmetric 0/1 kNN adjacency, W = max(A, Aᵀ), no self-loops."""
    from sklearn.neighbors import kneighbors_graph

    a = kneighbors_graph(x, neighbors, mode="connectivity", include_self=False)
    w = a.maximum(a.T).tocsr()
    w.setdiag(0)
    w.eliminate_zeros()
    w.data[:] = 1.0
    return w


def combinatorial_laplacian(w: sp.spmatrix) -> sp.csr_matrix:
    deg = np.asarray(w.sum(axis=1)).ravel()
    return (sp.diags(deg) - w).tocsr()


class GraphSampler:
    """Uniform states (rows of ``features``) and uniform undirected edges of ``w``.

    The same interface as ``train.ExactSampler``: ``edges_per_state`` = |E|/|S|
    scales the edge mean to fᵀLf / |S|.
    """

    def __init__(self, features: np.ndarray, w: sp.spmatrix):
        self.obs = np.ascontiguousarray(features, dtype=np.float32)
        coo = sp.triu(w, k=1).tocoo()
        self.src, self.dst = coo.row.astype(np.int64), coo.col.astype(np.int64)
        if self.src.size == 0:
            raise ValueError("the graph has no edges")
        self.edges_per_state = self.src.size / self.obs.shape[0]

    def sample_states(self, n, rng):
        return self.obs[rng.integers(self.obs.shape[0], size=n)]

    def sample_edges(self, n, rng):
        e = rng.integers(self.src.size, size=n)
        return self.obs[self.src[e]], self.obs[self.dst[e]]


def load_digits_standardised() -> tuple[np.ndarray, np.ndarray]:
    from sklearn.datasets import load_digits
    from sklearn.preprocessing import StandardScaler

    x, y = load_digits(return_X_y=True)
    return StandardScaler().fit_transform(x), y


# --------------------------------------------------------------------------- embeddings

def exact_embedding(lap: sp.spmatrix, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The first k eigenvalues and eigenvectors of a (small) Laplacian, dense."""
    values, vectors = np.linalg.eigh(lap.toarray())
    return values[:k], vectors[:, :k]


def kmeans_accuracy(embedding: np.ndarray, labels: np.ndarray, clusters: int, seed: int,
                    row_normalize: bool = False) -> float:
    from sklearn.cluster import KMeans

    e = np.asarray(embedding, dtype=np.float64)
    if row_normalize:
        e = e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
    pred = KMeans(n_clusters=clusters, n_init=10, random_state=seed).fit_predict(e)
    return hungarian_accuracy(labels, pred)


def spectral_config(method: str, **overrides):
    """A ``SpectralConfig`` for ``method``; overrides that are None keep the config's defaults."""
    from .train import SpectralConfig

    return SpectralConfig(method=method, **{key: value for key, value in overrides.items() if value is not None})


def train_network(method: str, sampler: GraphSampler, k: int, iterations: int, seed: int,
                  batch: int | None = None, lr: float | None = None, hidden=None,
                  log_every: int = 0) -> tuple[np.ndarray, dict]:
    """Train one network on ``sampler``; return its outputs at every state and a summary."""
    from .train import SpectralTrainer

    cfg = spectral_config(method, k=k, seed=seed, state_batch=batch, edge_batch=batch, lr=lr,
                          hidden=tuple(hidden) if hidden else None)
    trainer = SpectralTrainer("vector", (sampler.obs.shape[1],), 1, cfg)
    t0, last = time.perf_counter(), {}
    for i in range(iterations):
        last = trainer.step(sampler)
        if log_every and (i + 1) % log_every == 0:
            print(f"  [{method}] {i + 1}/{iterations} loss {last['loss']:.4f}", flush=True)
    seconds = time.perf_counter() - t0
    return trainer.evaluate_on(sampler.obs), {"seconds": seconds, "final_loss": last.get("loss")}


# --------------------------------------------------------------------------- the check

def run(methods=("exact", "thesis", "spectralnet"), iterations: int = 600, k: int = 10,
        neighbors: int = 5, seed: int = 0, batch: int | None = None, lr: float | None = None,
        hidden=None, row_normalize: bool = False, log_every: int = 0) -> dict:
    x, y = load_digits_standardised()
    clusters = int(np.unique(y).size)
    w = knn_graph(x, neighbors)
    lap = combinatorial_laplacian(w)
    from scipy.sparse import csgraph

    components = int(csgraph.connected_components(w, directed=False)[0])
    values, exact = exact_embedding(lap, k)
    n = x.shape[0]
    lap_dense = lap.toarray()
    rows = []
    for method in methods:
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; expected some of {', '.join(METHODS)}")
        if method == "exact":
            t0 = time.perf_counter()
            acc = kmeans_accuracy(exact, y, clusters, seed, row_normalize)
            rows.append({"method": "exact", "accuracy": acc, "accuracy_raw": acc, "subspace_similarity": 1.0,
                         "rayleigh": [float(v) for v in values], "seconds": time.perf_counter() - t0})
            continue
        sampler = GraphSampler(x, w)
        f, info = train_network(method, sampler, k, iterations, seed, batch, lr, hidden, log_every)
        if not np.isfinite(f).all():
            rows.append({"method": method, "accuracy": float("nan"), "accuracy_raw": float("nan"),
                         "subspace_similarity": float("nan"), "rayleigh": [], **info, "error": "non-finite outputs"})
            continue
        from .spectrum import subspace_similarity, whiten

        fw = whiten(f)
        u = fw / np.maximum(np.linalg.norm(fw, axis=0, keepdims=True), 1e-12)
        rayleigh = np.einsum("ij,ij->j", u, lap_dense @ u)
        rows.append({
            "method": method,
            "accuracy": kmeans_accuracy(fw, y, clusters, seed, row_normalize),
            "accuracy_raw": kmeans_accuracy(f, y, clusters, seed, row_normalize),
            "subspace_similarity": subspace_similarity(fw, exact),
            "rayleigh": [float(v) for v in rayleigh],
            **info,
        })
    return {
        "dataset": "sklearn digits", "samples": n, "features": int(x.shape[1]), "classes": clusters,
        "neighbors": neighbors, "edges": int(w.nnz // 2), "components": components,
        "laplacian": "combinatorial", "k": k, "iterations": iterations, "seed": seed,
        "row_normalize": row_normalize, "exact_eigenvalues": [float(v) for v in values],
        "rows": rows, "thesis_mnist_reference": THESIS_MNIST,
    }


def format_table(result: dict) -> str:
    lines = [f"spectral clustering, {result['dataset']} ({result['samples']} samples, {result['classes']} classes), "
             f"{result['neighbors']}-NN graph ({result['edges']} edges, {result['components']} component(s)), "
             f"{result['laplacian']} Laplacian, {result['k']} eigenvectors, {result['iterations']} iterations, "
             f"seed {result['seed']}",
             f"{'method':<12} {'accuracy':>9} {'raw':>9} {'subspace':>9} {'seconds':>8}   thesis (MNIST)"]
    for row in result["rows"]:
        ref = result["thesis_mnist_reference"].get(row["method"])
        lines.append(f"{row['method']:<12} {row['accuracy']:>9.2%} {row['accuracy_raw']:>9.2%} "
                     f"{row['subspace_similarity']:>9.3f} {row['seconds']:>8.1f}   "
                     + (f"{ref:.2%}" if ref is not None else "-"))
    lines.append("accuracy: k-means on the whitened embedding; raw: on the layer's outputs as they are; "
                 "subspace: mean cos² of the principal angles to the exact first k eigenvectors")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m spectral_worker.cluster", description=__doc__.split("\n\n")[0])
    p.add_argument("--iterations", type=int, default=600, help="training steps per network")
    p.add_argument("--k", type=int, default=10, help="eigenvectors in the embedding (the constant included)")
    p.add_argument("--neighbors", type=int, default=5, help="k of the kNN graph")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default="exact,thesis,spectralnet",
                   help=f"comma-separated, from {', '.join(METHODS)}")
    p.add_argument("--batch", type=int, default=512, help="state and edge batch")
    p.add_argument("--lr", type=float, default=None, help="learning rate (default: the config's)")
    p.add_argument("--hidden", default="128,128", help="hidden widths (tanh MLP)")
    p.add_argument("--row-normalize", action="store_true", help="unit-length rows before k-means")
    p.add_argument("--threads", type=int, default=1, help="torch and BLAS/OpenMP threads")
    p.add_argument("--log-every", type=int, default=0, help="print the loss every so many steps")
    p.add_argument("--out", default="runs/cluster/digits.json", help="JSON file for the result")
    args = p.parse_args(argv)
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(args.threads)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    hidden = [int(h) for h in args.hidden.split(",")] if args.hidden else None
    with threadpool_limits(args.threads):
        result = run(methods, args.iterations, args.k, args.neighbors, args.seed, args.batch, args.lr,
                     hidden, args.row_normalize, args.log_every)
    print(format_table(result))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
