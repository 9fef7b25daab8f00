"""Baseline objectives for the same network, data and budget, trained with Adam.

- SpectralNet (Shaham et al., 2018): the spectral loss Tr(YᵀLY) with an
  orthonormalisation layer recomputed from every batch and frozen during the
  gradient step. It learns the span of the first k eigenvectors but not the
  vectors themselves: nothing orders or separates the columns.
- ALLO (Gomez, Bowling and Machado, 2024, "Proper Laplacian representation
  learning"): raw outputs, Σ_i ⟨f_i, L f_i⟩ + Σ_{l≤j} β_jl h_jl + b Σ_{l≤j} h_jl²
  with h_jl = ⟨f_j, sg(f_l)⟩ − δ_jl. The stop-gradient on the earlier column
  makes column j answer only to columns before it, which orders them; the
  multipliers β ascend their constraints.
- Adam on the sequential objective itself (``adam``), the thesis' objective
  without its optimiser: the weighted diagonal Σ (k − i + 1) M_ii with a
  covariance penalty, or the exact sequential quotient.

Inner products are over states, E_s[f(s) g(s)], from the uniform state
batch; ⟨f, L f⟩ is |E|/|S| times the mean over the edge batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nets.spectral import sequential_quotient


@dataclass
class Batch:
    """Preprocessed inputs of one iteration and the graph's |E|/|S|.

    ``state_scale`` and ``edge_scale`` (column vectors, or None) are set when the
    batch holds each distinct state or edge once (:func:`distinct`): a method that
    multiplies its outputs' rows by them gets every batch mean of products, YᵀY/m
    and the edge form, exactly as from the full batch.
    """

    states: torch.Tensor
    u: torch.Tensor
    v: torch.Tensor
    edges_per_state: float
    state_scale: torch.Tensor | None = None
    edge_scale: torch.Tensor | None = None


def _distinct_rows(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The distinct rows of x (sorted) and the scale of each: sqrt(count · distinct / rows)."""
    rows, counts = torch.unique(x.reshape(x.shape[0], -1), dim=0, return_counts=True)
    scale = (counts.to(x.dtype) * rows.shape[0] / x.shape[0]).sqrt()[:, None]
    return rows.reshape(rows.shape[0], *x.shape[1:]), scale


def distinct(b: Batch, below: float = 0.9) -> Batch:
    """``b`` with each distinct state and each distinct edge once, weighted by its count.

    On a room much smaller than a batch (the classic room's 104 states against
    2,048 draws) most rows repeat, and the network's cost is per row. A part is
    kept as it is unless it shrinks below ``below`` of its rows.
    """
    states, state_scale = _distinct_rows(b.states)
    if states.shape[0] >= below * b.states.shape[0]:
        states, state_scale = b.states, None
    n, width = b.u.shape[0], b.u[0].numel()
    pairs, edge_scale = _distinct_rows(torch.cat([b.u.reshape(n, -1), b.v.reshape(n, -1)], dim=1))
    if pairs.shape[0] >= below * n:
        return Batch(states, b.u, b.v, b.edges_per_state, state_scale, None)
    u = pairs[:, :width].reshape(-1, *b.u.shape[1:])
    v = pairs[:, width:].reshape(-1, *b.v.shape[1:])
    return Batch(states, u, v, b.edges_per_state, state_scale, edge_scale)


def scaled(y: torch.Tensor, scale: torch.Tensor | None) -> torch.Tensor:
    """Outputs at a batch's rows, times their scale (see :class:`Batch`)."""
    return y if scale is None else y * scale


def edge_form(y_u: torch.Tensor, y_v: torch.Tensor, edges_per_state: float) -> torch.Tensor:
    """M = YᵀLY / |S| estimated from the two ends of uniform edges."""
    d = y_u - y_v
    return edges_per_state * d.T @ d / d.shape[0]


def _adam_step(opt: torch.optim.Optimizer, params, loss: torch.Tensor, clip: float = 10.0) -> None:
    opt.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(params, clip)
    opt.step()


class SpectralNetStep:
    whitens = True

    def __init__(self, net, chol, lr: float):
        self.net, self.chol = net, chol
        self.opt = torch.optim.Adam(net.parameters(), lr=lr)

    def __call__(self, b: Batch) -> dict:
        with torch.no_grad():  # the layer is frozen for the gradient step: no graph through it
            self.chol.update(self.net(b.states), alpha=1.0)  # brutal: this batch's covariance
        m = edge_form(self.chol(self.net(b.u)), self.chol(self.net(b.v)), b.edges_per_state)
        loss = m.trace()
        _adam_step(self.opt, list(self.net.parameters()), loss)
        return {"loss": float(loss.detach()), "rayleigh": m.diagonal().detach().numpy()}


class AlloStep:
    """ALLO with a fixed barrier b and multipliers β on the lower triangle (l ≤ j)."""

    whitens = False

    def __init__(self, net, k: int, lr: float, barrier: float = 2.0, dual_lr: float = 0.01):
        self.net, self.barrier, self.dual_lr = net, barrier, dual_lr
        self.opt = torch.optim.Adam(net.parameters(), lr=lr)
        self.duals = torch.zeros(k, k)
        self.lower = torch.tril(torch.ones(k, k))

    def __call__(self, b: Batch) -> dict:
        f = self.net(b.states)
        m = edge_form(self.net(b.u), self.net(b.v), b.edges_per_state)
        inner = f.T @ f.detach() / f.shape[0]  # inner[j, l] = ⟨f_j, sg(f_l)⟩: the gradient reaches f_j only
        h = (inner - torch.eye(f.shape[1])) * self.lower
        loss = m.trace() + (self.duals * h).sum() + self.barrier * (h ** 2).sum()
        _adam_step(self.opt, list(self.net.parameters()), loss)
        self.duals += self.dual_lr * h.detach()
        f_norm = f.detach().pow(2).mean(0).clamp_min(1e-12)
        return {"loss": float(loss.detach()), "rayleigh": (m.diagonal().detach() / f_norm).numpy()}


class AdamStep:
    """The thesis objective under Adam: ``weighted`` (penalised diagonal) or ``quotient``."""

    whitens = True

    def __init__(self, net, chol, lr: float, objective: str, beta: float):
        self.net, self.chol, self.objective, self.beta = net, chol, objective, beta
        self.opt = torch.optim.Adam(net.parameters(), lr=lr)
        self.first = True

    def __call__(self, b: Batch) -> dict:
        raw = self.net(b.states)
        self.chol.update(raw.detach(), alpha=1.0 if self.first else None)
        self.first = False
        y_s = self.chol(raw)
        y_u, y_v = self.chol(self.net(b.u)), self.chol(self.net(b.v))
        if self.objective == "quotient":
            loss, rayleigh = sequential_quotient(y_s, y_u, y_v, b.edges_per_state)
        else:
            m = edge_form(y_u, y_v, b.edges_per_state)
            a = y_s.T @ y_s / y_s.shape[0]
            k = m.shape[0]
            loss = ((torch.arange(k, 0, -1, dtype=m.dtype) * m.diagonal()).sum()
                    + self.beta * ((a - torch.eye(k)) ** 2).sum())
            rayleigh = m.diagonal().detach()
        _adam_step(self.opt, list(self.net.parameters()), loss)
        return {"loss": float(loss.detach()), "rayleigh": rayleigh.numpy()}
