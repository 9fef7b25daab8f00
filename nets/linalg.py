"""Conjugate gradient for A x = b given only the product v ↦ A v.

Shared numerics, pure torch: the learner's trust-region step (Fisher-vector
products) and the spectral worker's step (Gauss-Newton products of the
covariance constraint) both solve their systems with it.
"""

from __future__ import annotations

from collections.abc import Callable

import torch


def conjugate_gradient(matvec: Callable[[torch.Tensor], torch.Tensor], b: torch.Tensor,
                       iters: int = 10, tol: float = 1e-10,
                       precondition: Callable[[torch.Tensor], torch.Tensor] | None = None) -> torch.Tensor:
    """Approximately solve A x = b for symmetric positive-definite A.

    Stops after ``iters`` iterations or when the squared residual drops below
    ``tol``. TRPO needs only a rough direction, so 10 iterations are usual.
    ``precondition`` applies an approximate A⁻¹ (symmetric positive
    definite); its first iterate is then along precondition(b) rather than b.
    """
    apply = precondition or (lambda r: r)
    x = torch.zeros_like(b)
    r = b.clone()
    z = apply(r)
    p = z.clone()
    rz = r.dot(z)
    for _ in range(iters):
        if r.dot(r) <= tol:
            break
        ap = matvec(p)
        alpha = rz / p.dot(ap).clamp_min(1e-30)
        x += alpha * p
        r -= alpha * ap
        z = apply(r)
        rz_new = r.dot(z)
        p = z + (rz_new / rz.clamp_min(1e-30)) * p
        rz = rz_new
    return x
