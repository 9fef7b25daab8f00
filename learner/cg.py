"""Conjugate gradient for A x = b given only the product v ↦ A v."""

from __future__ import annotations

from typing import Callable

import torch


def conjugate_gradient(matvec: Callable[[torch.Tensor], torch.Tensor], b: torch.Tensor,
                       iters: int = 10, tol: float = 1e-10) -> torch.Tensor:
    """Approximately solve A x = b for symmetric positive-definite A.

    Stops after ``iters`` iterations or when the squared residual drops below
    ``tol``. TRPO needs only a rough direction, so 10 iterations are usual.
    """
    x = torch.zeros_like(b)
    r = b.clone()
    p = r.clone()
    rr = r.dot(r)
    for _ in range(iters):
        if rr <= tol:
            break
        ap = matvec(p)
        alpha = rr / p.dot(ap).clamp_min(1e-30)
        x += alpha * p
        r -= alpha * ap
        rr_new = r.dot(r)
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x
