"""Exact Laplacian spectra and the scores of learned eigenfunctions against them.

Eigenvalues of the thesis rooms come in near-repeated groups (n=16: λ2, λ3 =
0.02314, 0.02355 and λ5..λ8 within 0.205-0.216; n=36: λ2 = λ3 = 0.00288),
inside which any rotation of the eigenvectors is as good as the exact ones.
So consecutive eigenvalues are grouped when their gap is below ``rel_tol``
(default 5%) of the larger, and a learned vector is scored by the norm of its
projection onto the exact eigenspace of the group it falls in: |cos| for a
distinct eigenvalue, and 1 for any unit vector of the right degenerate space.

An eigenoption follows one eigenfunction, so a vector that mixes λ2 and λ3
(or λ5..λ8) is another option even though the grouped score counts it as
right. ``strict_score`` therefore groups only eigenvalues that are equal to
round-off (``STRICT_TOL``, relative: none of the thesis rooms' first nine,
whose closest pairs differ by 0.25%), and reports the same mean beside the
grouped one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from actors.fourrooms import Layout, laplacian

REL_TOL = 0.05
STRICT_TOL = 1e-6


@dataclass(frozen=True)
class Spectrum:
    values: np.ndarray  # (N,) ascending
    vectors: np.ndarray  # (N, N) orthonormal columns
    groups: list[range]  # consecutive index ranges of near-equal eigenvalues

    def group_of(self, j: int) -> range:
        return next(g for g in self.groups if j in g)


def group_eigenvalues(values: np.ndarray, rel_tol: float = REL_TOL) -> list[range]:
    groups, start = [], 0
    for i in range(1, len(values) + 1):
        if i == len(values) or values[i] - values[i - 1] > rel_tol * max(abs(values[i]), 1e-12):
            groups.append(range(start, i))
            start = i
    return groups


def exact_spectrum(room: Layout, normalized: bool = False, rel_tol: float = REL_TOL) -> Spectrum:
    values, vectors = np.linalg.eigh(laplacian(room, normalized).toarray())
    values[0] = max(values[0], 0.0)
    return Spectrum(values, vectors, group_eigenvalues(values, rel_tol))


def _unit_columns(f: np.ndarray) -> np.ndarray:
    return f / np.maximum(np.linalg.norm(f, axis=0, keepdims=True), 1e-12)


def subspace_similarity(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared cosine of the principal angles between span a and span b (1 = same span)."""
    qa, _ = np.linalg.qr(a)
    qb, _ = np.linalg.qr(b)
    s = np.linalg.svd(qa.T @ qb, compute_uv=False)
    return float(np.mean(np.clip(s, 0, 1) ** 2))


def whiten(f: np.ndarray) -> np.ndarray:
    """Gram-Schmidt of the columns in order, under the covariance over all N states.

    This is what the Cholesky layer converges to once its running covariance
    has caught up; scoring both tells the representation's quality apart
    from the layer's lag.
    """
    c = np.linalg.cholesky(f.T @ f / f.shape[0] + 1e-12 * np.eye(f.shape[1]))
    return np.linalg.solve(c, f.T).T


def _projections(u: np.ndarray, vectors: np.ndarray, groups: list[range]) -> np.ndarray:
    """Each unit column's norm of projection onto the exact eigenspace of its index's group."""
    group_of = {j: g for g in groups for j in g}
    return np.array([np.linalg.norm(vectors[:, list(group_of[j])].T @ u[:, j]) for j in range(u.shape[1])])


def score(f: np.ndarray, spectrum: Spectrum, lap: np.ndarray | None = None) -> dict:
    """Scores of learned vectors ``f`` (N × d, columns in order) against the exact spectrum."""
    n, d = f.shape
    u = _unit_columns(f)
    per_vector = _projections(u, spectrum.vectors, spectrum.groups)
    strict = _projections(u, spectrum.vectors, group_eigenvalues(spectrum.values, STRICT_TOL))
    boundaries = [g.stop for g in spectrum.groups if g.stop <= d]
    nested = {b: subspace_similarity(f[:, :b], spectrum.vectors[:, :b]) for b in boundaries}
    cov = f.T @ f / n
    out = {
        "per_vector": per_vector,
        "mean_score": float(per_vector.mean()),
        "strict_per_vector": strict,
        "strict_score": float(strict.mean()),
        "subspace_similarity": subspace_similarity(f, spectrum.vectors[:, :d]),
        "nested": nested,
        "orthonormality_error": float(np.linalg.norm(cov - np.eye(d))),
    }
    if lap is not None:
        rayleigh = np.einsum("ij,ij->j", u, lap @ u)
        out["eigenvalues"] = rayleigh
        out["eigenvalue_error"] = float(np.abs(rayleigh - spectrum.values[:d]).mean())
    return out
