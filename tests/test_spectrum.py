import numpy as np
import pytest

from actors.fourrooms import laplacian, make_layout
from spectral_worker.spectrum import exact_spectrum, group_eigenvalues, score


def test_thesis_rooms_group_as_documented():
    s16 = exact_spectrum(make_layout("thesis", 16))
    assert [list(g) for g in s16.groups[:4]] == [[0], [1, 2], [3], [4, 5, 6, 7]]
    s36 = exact_spectrum(make_layout("thesis", 36))
    assert [list(g) for g in s36.groups[:4]] == [[0], [1, 2], [3], [4, 5, 6, 7]]
    assert group_eigenvalues(np.array([1.0, 1.01, 2.0]), 0.05) == [range(0, 2), range(2, 3)]


def _rotated(spec, d, seed):
    """Exact vectors, each degenerate block turned by a random rotation, signs flipped."""
    rng = np.random.default_rng(seed)
    f = spec.vectors[:, :d].copy()
    for g in spec.groups:
        idx = [i for i in g if i < d]
        if len(idx) > 1:
            q, _ = np.linalg.qr(rng.standard_normal((len(idx), len(idx))))
            f[:, idx] = f[:, idx] @ q
    return f * rng.choice([-1, 1], size=d) * np.sqrt(f.shape[0])


@pytest.mark.parametrize("size", [16, 36])
def test_exact_vectors_rotated_within_blocks_score_perfectly(size):
    room = make_layout("thesis", size)
    spec = exact_spectrum(room)
    f = _rotated(spec, 8, seed=size)
    s = score(f, spec, laplacian(room).toarray())
    assert s["mean_score"] == pytest.approx(1.0, abs=1e-9)
    assert s["subspace_similarity"] == pytest.approx(1.0, abs=1e-9)
    assert all(v == pytest.approx(1.0, abs=1e-9) for v in s["nested"].values())
    assert s["orthonormality_error"] == pytest.approx(0.0, abs=1e-6)
    assert s["eigenvalue_error"] < 5e-3  # rotations inside a near-degenerate block mix close eigenvalues


def test_scores_fall_for_wrong_or_disordered_vectors():
    room = make_layout("thesis", 16)
    spec = exact_spectrum(room)
    good = spec.vectors[:, :8]
    swapped = good[:, [0, 3, 1, 2, 4, 5, 6, 7]]  # λ4 placed before the λ2/λ3 pair
    s = score(swapped, spec)
    assert s["mean_score"] == pytest.approx(0.75) and s["subspace_similarity"] == pytest.approx(1.0)
    assert s["nested"][3] < 0.9  # the ordering is caught at the group boundary
    noise = np.random.default_rng(0).standard_normal(good.shape)
    assert score(noise, spec)["mean_score"] < 0.3


def test_the_strict_score_counts_a_rotation_inside_a_near_degenerate_block_as_wrong():
    room = make_layout("thesis", 16)
    spec = exact_spectrum(room)
    exact = spec.vectors[:, :8] * np.sqrt(spec.vectors.shape[0])
    s = score(exact, spec)
    assert s["strict_score"] == pytest.approx(1.0, abs=1e-9) and s["mean_score"] == pytest.approx(1.0, abs=1e-9)
    mixed = exact.copy()
    c = np.cos(np.pi / 4)
    mixed[:, 1], mixed[:, 2] = c * (exact[:, 1] + exact[:, 2]), c * (exact[:, 1] - exact[:, 2])  # λ2, λ3 mixed
    s = score(mixed, spec)
    assert s["mean_score"] == pytest.approx(1.0, abs=1e-9)  # the grouped score allows it
    assert s["strict_per_vector"][1:3] == pytest.approx([c, c], abs=1e-9)
    assert s["strict_score"] == pytest.approx((6 + 2 * c) / 8, abs=1e-9)
