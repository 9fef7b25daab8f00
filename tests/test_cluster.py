import json

import numpy as np
import pytest

from spectral_worker.cluster import (
    GraphSampler,
    combinatorial_laplacian,
    exact_embedding,
    hungarian_accuracy,
    kmeans_accuracy,
    knn_graph,
)
from tests.conftest import run_python


def test_hungarian_accuracy_permuted_labelling_is_perfect():
    rng = np.random.default_rng(0)
    labels = rng.integers(10, size=500)
    perm = rng.permutation(10)
    assert hungarian_accuracy(labels, perm[labels]) == 1.0
    # cluster ids need not be 0..c-1
    assert hungarian_accuracy(labels, 100 + 7 * perm[labels]) == 1.0


def test_hungarian_accuracy_known_confusion():
    # confusion (rows clusters, cols labels): [[3, 1], [2, 4]]; best matching 3 + 4 = 7 of 10
    labels = np.array([0, 0, 0, 1, 0, 0, 1, 1, 1, 1])
    clusters = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    assert hungarian_accuracy(labels, clusters) == pytest.approx(0.7)
    # swapping cluster names changes nothing
    assert hungarian_accuracy(labels, 1 - clusters) == pytest.approx(0.7)
    # three clusters for two labels: one cluster stays unmatched
    assert hungarian_accuracy([0, 0, 1, 1, 1, 1], [0, 1, 2, 2, 2, 2]) == pytest.approx(5 / 6)


def test_hungarian_accuracy_rejects_mismatched_lengths():
    with pytest.raises(ValueError):
        hungarian_accuracy([0, 1], [0])


@pytest.mark.slow
def test_exact_spectral_clustering_separates_blobs():
    from sklearn.datasets import make_blobs

    x, y = make_blobs(n_samples=400, centers=4, cluster_std=0.6, center_box=(-20, 20), random_state=1)
    w = knn_graph(x, 5)
    assert (w != w.T).nnz == 0 and w.diagonal().sum() == 0
    values, vectors = exact_embedding(combinatorial_laplacian(w), 4)
    assert values[0] == pytest.approx(0.0, abs=1e-8)
    assert kmeans_accuracy(vectors, y, 4, seed=0) >= 0.98


def test_graph_sampler_counts_each_edge_once():
    x = np.arange(12, dtype=np.float64).reshape(6, 2)
    w = knn_graph(x, 1)  # a path 0-1-2-3-4-5
    s = GraphSampler(x, w)
    assert s.src.size == 5 and s.edges_per_state == pytest.approx(5 / 6)
    u, v = s.sample_edges(50, np.random.default_rng(0))
    assert np.all(np.abs(u - v).sum(axis=1) == 4)  # neighbours on the path differ by 2 in both features
    assert s.sample_states(7, np.random.default_rng(0)).shape == (7, 2)


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_cli_runs_end_to_end(tmp_path):
    out = tmp_path / "digits.json"
    proc = run_python("-m", "spectral_worker.cluster", "--iterations", "3", "--batch", "64", "--hidden", "16",
                      "--out", str(out), timeout=170)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert [r["method"] for r in result["rows"]] == ["exact", "thesis", "spectralnet"]
    assert result["samples"] == 1797 and result["k"] == 10
    exact = result["rows"][0]
    assert exact["accuracy"] > 0.6  # 77.7% at seed 0
    for row in result["rows"]:
        assert 0.0 < row["accuracy"] <= 1.0
    assert "69.27%" in proc.stdout and "62.30%" in proc.stdout
