"""One trust-region step over a slice of parameters (TRPO's inner loop).

The step maximises a surrogate L(θ) subject to a mean KL ≤ δ: the direction
is the natural gradient s = A⁻¹ g from conjugate gradient on Fisher-vector
products (A = F + damping·I, F the Hessian of the KL at the old parameters),
the maximal step is β = sqrt(2δ / sᵀAs), and a backtracking line search accepts
the first shrunken step that improves the surrogate and keeps KL ≤ δ. If none
does, the parameters are left exactly as they were.

By default (``damped_step=True``, as OpenAI baselines' TRPO) the step
length comes from the damped curvature sᵀAs, so the full step's KL is only
sᵀFs / sᵀAs of δ: with one-hot inputs many of F's eigenvalues are below a
damping of 0.1, so the full steps measured on the n=16 onehot task used only
a small part of δ. ``damped_step=False`` scales by the undamped sᵀFs, the
quadratic model of the KL itself, and so uses the whole trust region (the
line search still enforces KL ≤ δ); on that task it did not learn faster,
and it makes the gate collapse sooner in tests/test_trainer.py's small room,
so it is not the default (docs/results.md, "Training defaults").

Parameters are given as :class:`ParamSlice`, so the same code updates a
whole network or one member of an ensemble (one option's weights).
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable, Sequence

import torch

from nets.linalg import conjugate_gradient


@dataclass
class ParamSlice:
    """``tensor[index]`` (or the whole tensor when index is None)."""

    tensor: torch.nn.Parameter
    index: int | slice | None = None

    def view(self, t: torch.Tensor) -> torch.Tensor:
        return t if self.index is None else t[self.index]


def slices_of(pairs) -> list[ParamSlice]:
    """ParamSlices from parameters or (parameter, index) pairs."""
    return [ParamSlice(*p) if isinstance(p, tuple) else ParamSlice(p) for p in pairs]


def flat(slices: Sequence[ParamSlice], tensors: Sequence[torch.Tensor | None] | None = None) -> torch.Tensor:
    """Concatenate the slices of ``tensors`` (default: the parameters themselves)."""
    src = [s.tensor for s in slices] if tensors is None else tensors
    out = []
    for s, t in zip(slices, src):
        part = s.view(t) if t is not None else torch.zeros_like(s.view(s.tensor))
        out.append(part.reshape(-1))
    return torch.cat(out)


def assign(slices: Sequence[ParamSlice], vector: torch.Tensor) -> None:
    with torch.no_grad():
        i = 0
        for s in slices:
            dst = s.view(s.tensor)
            dst.copy_(vector[i:i + dst.numel()].view_as(dst))
            i += dst.numel()


def flat_grad(value: torch.Tensor, slices: Sequence[ParamSlice], grad_outputs: torch.Tensor | None = None,
              **kw) -> torch.Tensor:
    """∇ of a scalar ``value``, or Jᵀ ``grad_outputs`` of a tensor one, flat over ``slices``."""
    if grad_outputs is not None:
        # as the gradient of the scalar (value · grad_outputs).sum(): the same numbers (the sum's backward seeds
        # ones, and 1·w = w exactly), while a tensor grad_outputs makes torch.autograd.grad import sympy (for a
        # shape check) on its first call, seconds of a (re)started learner's first update
        value = (value * grad_outputs).sum()
    tensors = list(dict.fromkeys(s.tensor for s in slices))  # unique, in order
    grads = torch.autograd.grad(value, tensors, allow_unused=True, **kw)
    by_tensor = dict(zip(map(id, tensors), grads))
    return flat(slices, [by_tensor[id(s.tensor)] for s in slices])


def fisher_vector_product(kl_fn: Callable[[], torch.Tensor], slices: Sequence[ParamSlice],
                          damping: float) -> Callable[[torch.Tensor], torch.Tensor]:
    """v ↦ (∇² KL + damping I) v, by double back-propagation."""
    def fvp(v: torch.Tensor) -> torch.Tensor:
        g = flat_grad(kl_fn(), slices, create_graph=True)
        return flat_grad(g.dot(v), slices) + damping * v
    return fvp


def categorical_fvp(logp_fn: Callable[[], tuple[torch.Tensor, torch.Tensor | None]], slices: Sequence[ParamSlice],
                    damping: float) -> Callable[[torch.Tensor], torch.Tensor]:
    """v ↦ (F + damping I) v for the mean KL(old ‖ new) of categorical distributions, at new = old.

    ``logp_fn`` gives the log-probabilities (N, A) at the current parameters,
    with their graph, and optional per-sample weights (N,) of the mean. There
    the KL's Hessian is the Fisher matrix F = mean_i w_i J_iᵀ diag(p_i) J_i,
    J_i the Jacobian of sample i's log-probabilities, so a product needs one
    Jacobian-vector and one vector-Jacobian product over a graph built once,
    where :func:`fisher_vector_product` runs the network again on every call.
    """
    logp, weight = logp_fn()
    p = logp.detach().exp()
    scale = (weight if weight is not None else torch.ones(len(p))).to(p.dtype)[:, None] / len(p)
    u = torch.zeros_like(logp, requires_grad=True)
    jt_u = flat_grad(logp, slices, grad_outputs=u, create_graph=True)  # Jᵀu, linear in u

    def fvp(v: torch.Tensor) -> torch.Tensor:
        jv, = torch.autograd.grad(jt_u.dot(v), u, retain_graph=True)  # J v, (N, A)
        return flat_grad(logp, slices, grad_outputs=scale * p * jv, retain_graph=True) + damping * v
    return fvp


@dataclass
class StepResult:
    accepted: bool
    surrogate_gain: float  # surrogate after - before (0 if reverted)
    kl: float  # KL reached by the accepted step (0 if reverted)
    expected_gain: float  # first-order prediction for the full step
    backtracks: int
    step_norm: float


@dataclass
class TrustRegionConfig:
    """max_kl: δ; damping: added to the Fisher diagonal; cg_iters: CG iterations;
    backtrack_ratio and max_backtracks: the line search's shrink factor and tries;
    damped_step: scale the step by the damped curvature sᵀ(F + damping·I)s instead of sᵀFs."""

    max_kl: float = 0.01
    damping: float = 0.1
    cg_iters: int = 10
    backtrack_ratio: float = 0.5
    max_backtracks: int = 10
    damped_step: bool = True


def trust_region_step(slices: Sequence[ParamSlice], surrogate_fn: Callable[[], torch.Tensor],
                      kl_fn: Callable[[], torch.Tensor], cfg: TrustRegionConfig,
                      fisher_kl_fn: Callable[[], torch.Tensor] | None = None,
                      fisher_logp_fn: Callable[[], tuple[torch.Tensor, torch.Tensor | None]] | None = None
                      ) -> StepResult:
    """Maximise ``surrogate_fn`` over ``slices`` within ``kl_fn() <= cfg.max_kl``.

    ``kl_fn`` must be the mean KL(old ‖ new), zero with zero gradient at the
    current parameters, which are taken as the old ones. ``fisher_kl_fn``, if
    given, is the same KL on a subsample, used only for the Fisher-vector
    products (the line search always checks ``kl_fn`` on all the data).
    ``fisher_logp_fn``, if given instead, gives the categorical log-probabilities
    (and weights) of that KL, for the cheaper products of :func:`categorical_fvp`.
    """
    old = flat(slices).detach().clone()
    surrogate = surrogate_fn()
    g = flat_grad(surrogate, slices)
    base = surrogate.item()
    if not torch.isfinite(g).all() or g.abs().max() == 0:
        return StepResult(False, 0.0, 0.0, 0.0, 0, 0.0)
    fvp = (categorical_fvp(fisher_logp_fn, slices, cfg.damping) if fisher_logp_fn is not None
           else fisher_vector_product(fisher_kl_fn or kl_fn, slices, cfg.damping))
    direction = conjugate_gradient(fvp, g, iters=cfg.cg_iters)
    shs = direction.dot(fvp(direction)).item()
    if not cfg.damped_step:
        undamped = shs - cfg.damping * direction.dot(direction).item()
        shs = undamped if undamped > 1e-12 * shs else shs  # F can be numerically flat along s: keep the damped length
    if not (shs > 0 and torch.isfinite(direction).all()):
        return StepResult(False, 0.0, 0.0, 0.0, 0, 0.0)
    full = direction * (2 * cfg.max_kl / shs) ** 0.5
    expected = g.dot(full).item()
    frac = 1.0
    for tries in range(cfg.max_backtracks):
        assign(slices, old + frac * full)
        with torch.no_grad():
            gain = surrogate_fn().item() - base
            kl = kl_fn().item()
        if gain > 0 and kl <= cfg.max_kl and torch.isfinite(torch.tensor([gain, kl])).all():
            return StepResult(True, gain, kl, expected, tries, (frac * full).norm().item())
        frac *= cfg.backtrack_ratio
    assign(slices, old)
    return StepResult(False, 0.0, 0.0, expected, cfg.max_backtracks, 0.0)
