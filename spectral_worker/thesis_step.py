"""The thesis' update of the spectral network (chapter 3, algorithm "Spectral Network").

One iteration, on a state batch and an edge batch:

1. the caller has moved the Cholesky layer towards the batch covariance at rate α;
2. g₀ = ∇_θ of the sequential Rayleigh quotient Σ_j R_j;
3. the step keeps the output covariance close to this iteration's: the
   constraint c(θ) = ‖A_θ − A_t‖²_F (A = ŶᵀŶ/m over the state batch) is
   quadratic near θ_t with Gauss-Newton matrix G = ∇²c(θ_t) = 2JᵀJ. Conjugate
   gradient on products v ↦ (G + εD) v (D diagonal, below) solves for the
   step s, and it is scaled onto the bound, β = sqrt(2δ / sᵀ(G + εD)s), as
   TRPO scales its step;
4. Armijo backtracking along βs on the quotient (sufficient decrease
   c₁·t·g₀ᵀβs); if no trial passes, θ stays at θ_t. A trial whose outputs
   have collapsed (``independence`` below ``min_independence``) fails too:
   with its relative jitter the sampled quotient of columns that are
   combinations of the others is about 0, below the true optimum, so Armijo
   alone would take the collapse as the best step there is;
5. Grassmann correction: the distance d_g(Ŷ) = Σ_i (σ_i − 1)² of Ŷ/√m to the
   Grassmann manifold, its gradient p made orthogonal to s, and a short
   backtracking search along −p that must lower d_g and keep at least
   ``keep`` of the gain of step 4;
6. if the mean quotient of the last ``patience`` iterations is no better
   than the best such window, δ's ceiling and the correction rate are lowered
   by ``decay``. Inside that ceiling δ moves as a classic trust-region radius:
   up after a full step is accepted, down after a rejection.

Two choices the thesis leaves open, with what decided them (measured on the
n=16 room: docs/results.md, "The thesis step"):

- the outputs Y of steps 3 and 5 are the network's own Ŷ, before the
  Cholesky layer. With the layer's output instead, the raw covariance drifted
  until it was badly conditioned, float32 round-off in the quotient exceeded
  the gains, and the quotient stalled far above its optimum, which it
  approached with Ŷ;
- G has rank at most k(k+1)/2, so the damping term alone sets the step in
  every direction that keeps the covariance. The damping uses a diagonal
  metric (a running RMS of g₀, as in Adam), and that metric is also CG's
  preconditioner. The right-hand side is a running mean of g₀ (momentum).
  With the identity and plain CG, progress was several times slower than
  Adam's per iteration.

Why a covariance constraint rather than a penalty: the quotient is invariant
to rescaling each column, so what makes a step dangerous is how much it
changes the outputs' covariance, which is exactly what the Cholesky layer
has to track; bounding that change lets the layer keep up at rate α.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable

import torch

from nets.linalg import conjugate_gradient


@dataclass
class ThesisStepConfig:
    max_change: float = 1e-2  # δ: bound on ‖A_θ − A_t‖²_F, the covariance change of one step
    damping: float = 1e-3  # ε, relative to G's curvature along g₀ over the diagonal metric's
    cg_iters: int = 10
    momentum: float = 0.9
    grow: float = 1.5  # δ grows by this after a full step is accepted, shrinks by 1/grow² after a rejection
    max_growth: float = 100.0  # δ stays below max_change × this
    armijo_c: float = 1e-4
    backtracks: int = 10
    correction_rate: float = 1.0  # scales the Polyak step d_g / ‖p‖² of the Grassmann correction
    correction_backtracks: int = 5
    keep: float = 0.9  # the correction must keep this fraction of the gain of the main step
    patience: int = 10  # iterations without improvement before the rates are lowered
    decay: float = 0.8
    min_change: float = 1e-6
    # smallest eigenvalue of the outputs' correlation matrix a trial may reach (unless θ_t is lower
    # already). The quotient's jitter (1e-9 of the mean variance) makes a collapsed column score 0
    # below about 1e-9; healthy outputs, held near orthonormal by step 5, sit near 1
    min_independence: float = 1e-6


def grassmann_distance(y: torch.Tensor) -> torch.Tensor:
    """d_g(Y) = Σ_i (σ_i − 1)² over the singular values σ of Y/√m (0 iff YᵀY/m = I)."""
    eig = torch.linalg.eigvalsh(y.T @ y / y.shape[0])
    return ((eig.clamp_min(0) + 1e-12).sqrt() - 1).pow(2).sum()


@torch.no_grad()
def independence(y: torch.Tensor) -> float:
    """Smallest eigenvalue of the (uncentred) correlation matrix of the columns of ``y``.

    1 for orthogonal columns, 0 when one is a combination of the others, such as
    a column that has collapsed onto the constant one. Scale-free, as the
    quotient is.
    """
    y = y.double()
    a = y.T @ y / y.shape[0]
    inv = a.diagonal().clamp_min(1e-300).rsqrt()
    return float(torch.linalg.eigvalsh(a * inv[:, None] * inv[None, :])[0].clamp_min(0))


class _Flat:
    """A network's parameters as one vector: read, write, gradient."""

    def __init__(self, params: list[torch.nn.Parameter]):
        self.params = params

    def get(self) -> torch.Tensor:
        return torch.cat([p.detach().reshape(-1) for p in self.params])

    def set(self, vector: torch.Tensor) -> None:
        with torch.no_grad():
            i = 0
            for p in self.params:
                p.copy_(vector[i:i + p.numel()].view_as(p))
                i += p.numel()

    def grad(self, value: torch.Tensor, **kw) -> torch.Tensor:
        gs = torch.autograd.grad(value, self.params, allow_unused=True, **kw)
        return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for p, g in zip(self.params, gs)])


class ThesisStep:
    """The update above, over the parameters of one network.

    ``step`` takes three closures over the current batch: the quotient f(θ),
    the network's state outputs Ŷ(θ) (for d_g and, unless ``constraint_outputs``
    gives a cheaper subset, the constraint), so that the
    same code runs on any sampler and any encoder.
    """

    def __init__(self, params: list[torch.nn.Parameter], cfg: ThesisStepConfig | None = None):
        self.cfg = cfg or ThesisStepConfig()
        self.flat = _Flat(list(params))
        self.max_change = self.cfg.max_change
        self.ceiling = self.cfg.max_change * self.cfg.max_growth
        self.rate = self.cfg.correction_rate
        self.best = float("inf")
        self.window: list[float] = []
        self.sq: torch.Tensor | None = None  # running mean of g₀², the diagonal metric
        self.mom: torch.Tensor | None = None

    def _gn_product(self, outputs: Callable[[], torch.Tensor]) -> Callable[[torch.Tensor], torch.Tensor]:
        """v ↦ G v with G the Hessian of ‖A_θ − A_t‖²_F at θ_t (Gauss-Newton: the residual is 0 there)."""
        with torch.no_grad():
            y = outputs()
            a_t = y.T @ y / y.shape[0]

        def product(v: torch.Tensor) -> torch.Tensor:
            y = outputs()
            c = ((y.T @ y / y.shape[0] - a_t) ** 2).sum()
            g = self.flat.grad(c, create_graph=True)
            return self.flat.grad(g.dot(v))
        return product

    def _direction(self, g0: torch.Tensor, outputs) -> tuple[torch.Tensor, float]:
        gv = self._gn_product(outputs)
        # G has rank ≤ k(k+1)/2, far below the parameter count, so the damping term
        # decides the step in every direction that leaves the covariance alone. A
        # diagonal RMS metric there (Adam's second moment) rather than the identity,
        # scaled to G's curvature along g₀, gives each layer a step of its own size.
        self.sq = g0 ** 2 if self.sq is None else 0.99 * self.sq + 0.01 * g0 ** 2
        diag = self.sq.sqrt() + 1e-8 * float(self.sq.sqrt().mean())
        scale = float(g0.dot(gv(g0)) / g0.dot(diag * g0).clamp_min(1e-30))
        metric = self.cfg.damping * max(scale, 1e-12) * diag
        # heavy-ball: the right-hand side is the running mean of the gradients
        self.mom = g0.clone() if self.mom is None else self.cfg.momentum * self.mom + (1 - self.cfg.momentum) * g0
        s = conjugate_gradient(lambda v: gv(v) + metric * v, -self.mom, iters=self.cfg.cg_iters,
                               precondition=lambda r: r / metric)
        if float(g0.dot(s)) >= 0:  # momentum points uphill on this batch: fall back to the gradient
            s = conjugate_gradient(lambda v: gv(v) + metric * v, -g0, iters=self.cfg.cg_iters,
                                   precondition=lambda r: r / metric)
        sgs = float(s.dot(gv(s) + metric * s))
        return s, sgs

    def step(self, quotient: Callable[[], torch.Tensor], outputs: Callable[[], torch.Tensor],
             constraint_outputs: Callable[[], torch.Tensor] | None = None,
             reference: Callable[[], float] | None = None) -> dict:
        """``reference``: the quotient on a fixed batch; when given, step 6 compares it
        (one value per window, free of batch noise) instead of the window's mean."""
        cfg, flat = self.cfg, self.flat
        theta = flat.get()
        f0 = quotient()
        g0 = flat.grad(f0)
        f0 = float(f0.detach())
        info = {"quotient": f0, "accepted": False, "backtracks": 0, "corrected": False,
                "max_change": self.max_change, "correction_rate": self.rate}
        if not torch.isfinite(g0).all() or float(g0.norm()) == 0.0:
            return self._after(info, f0, reference)
        s, sgs = self._direction(g0, constraint_outputs or outputs)
        if not (sgs > 0 and torch.isfinite(s).all()):
            return self._after(info, f0, reference)
        full = s * (2 * self.max_change / sgs) ** 0.5
        slope = float(g0.dot(full))
        f1 = f0
        with torch.no_grad():
            floor = min(cfg.min_independence, independence(outputs()))
            for i in range(cfg.backtracks):
                t = 0.5 ** i
                flat.set(theta + t * full)
                trial = float(quotient())
                if trial <= f0 + cfg.armijo_c * t * slope and trial == trial:
                    if independence(outputs()) < floor:
                        info["collapsed_trials"] = info.get("collapsed_trials", 0) + 1
                        continue
                    info.update(accepted=True, backtracks=i, step_fraction=t)
                    f1 = trial
                    break
            else:
                flat.set(theta)
        # a classic trust-region radius update, inside the thesis' decay of step 6
        if info["accepted"] and info["backtracks"] == 0:
            self.max_change = min(self.max_change * cfg.grow, self.ceiling)
        elif not info["accepted"] or info["backtracks"] > 2:
            self.max_change = max(self.max_change / cfg.grow ** 2, cfg.min_change)
        if info["accepted"]:
            f1 = self._correct(quotient, outputs, full, f0, f1, info)
        info["quotient_after"] = f1
        return self._after(info, f1, reference)

    def _correct(self, quotient, outputs, s: torch.Tensor, f0: float, f1: float, info: dict) -> float:
        """Step 5: move towards the Grassmann manifold, normal to s, keeping most of the gain."""
        cfg, flat = self.cfg, self.flat
        d = grassmann_distance(outputs())
        p = flat.grad(d)
        p = p - (p.dot(s) / s.dot(s).clamp_min(1e-30)) * s
        pp = float(p.dot(p))
        d = float(d.detach())
        info["grassmann"] = d
        if pp <= 0 or d <= 0 or not torch.isfinite(p).all():
            return f1
        theta = flat.get()
        allowed = f1 + (1 - cfg.keep) * (f0 - f1)
        eta = self.rate * d / pp
        with torch.no_grad():
            for i in range(cfg.correction_backtracks):
                flat.set(theta - eta * 0.5 ** i * p)
                d_new, f_new = float(grassmann_distance(outputs())), float(quotient())
                if d_new < d and f_new <= allowed:
                    info.update(corrected=True, grassmann_after=d_new)
                    return f_new
            flat.set(theta)
        return f1

    def _after(self, info: dict, value: float, reference: Callable[[], float] | None = None) -> dict:
        """Step 6: lower the rates when a window of ``patience`` iterations has not improved.

        Batches are noisy, so a window's mean quotient is compared with the best
        window mean so far, not single values; or, with a ``reference`` batch,
        the quotient on that fixed batch at the window's end.
        """
        cfg = self.cfg
        self.window.append(value)
        if len(self.window) >= cfg.patience:
            with torch.no_grad():
                mean = float(reference()) if reference is not None else sum(self.window) / len(self.window)
            info["decay_test"] = mean
            self.window = []
            if mean < self.best:
                self.best = mean
            else:
                self.ceiling = max(self.ceiling * cfg.decay, cfg.min_change)
                self.max_change = min(self.max_change, self.ceiling)
                self.rate *= cfg.decay
        return info
