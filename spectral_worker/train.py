"""Training the spectral network from samples: the step shared by every sampler.

A sampler gives uniform state batches and uniform edge batches (the graph
store, or the exact graph of a room for tests and benchmarks) and knows
|E|/|S|. One step hands a batch to the configured method: the thesis' update
(thesis_step.py) or a baseline (baselines.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from actors.fourrooms import Layout, adjacency
from plumbing.flags import setting
from actors.fourrooms.observe import Observer
from nets.spectral import RGB_ENCODERS, CholeskyLayer, SpectralNetwork, sequential_quotient

from .baselines import AdamStep, AlloStep, Batch, SpectralNetStep, distinct, edge_form, scaled
from .thesis_step import ThesisStep, ThesisStepConfig

METHODS = ("thesis", "spectralnet", "allo", "adam")


@dataclass
class SpectralConfig:
    """The spectral network and its optimiser. Why the defaults: docs/results.md, "Spectral defaults"."""

    method: str = setting("thesis", "thesis: CG + Armijo + Grassmann correction; or a baseline (baselines.py)",
                          choices=METHODS)
    k: int = setting(8, "eigenfunctions learned (the constant included)")
    alpha: float = setting(0.05, "rate of the running covariance (the Cholesky layer)")
    lr: float = setting(1e-3, "Adam's learning rate, for the baselines")
    state_batch: int = setting(1024, "states per iteration")
    edge_batch: int = setting(1024, "edges per iteration")
    hidden: tuple[int, ...] = setting((128, 128, 128), "tanh MLP widths (depth is what the walls need)")
    encoder: str = setting("keypoints", "rgb and onehot input: keypoints reads positions (rgb: colour detectors, "
                                        "onehot: each plane's centre); flatten the raw input", choices=RGB_ENCODERS)
    seed: int = setting(0, "seeds the network and the batch sampler")
    max_change: float = setting(1e-2, "thesis: delta on ||A_theta - A_t||^2_F per step")
    cg_iters: int = setting(10, "thesis: conjugate-gradient iterations per step")
    damping: float = setting(1e-3, "thesis: epsilon of the damping metric, relative to G's curvature along the "
                                   "gradient (thesis_step.py)")
    patience: int = setting(10, "thesis: iterations without improvement before the decay")
    decay: float = setting(0.8, "thesis: of delta's ceiling and the correction rate after a window without improvement")
    decay_test: str = setting("window", "thesis: window compares window means of the batch quotients; reference "
                                        "the quotient on one fixed batch (the first)", choices=("window", "reference"))
    gn_subsample: int = setting(1, "thesis: Gauss-Newton products on every n-th state of the batch (cheaper CG)")
    distinct: bool = setting(False, "thesis: run the network once per distinct state and edge of a batch, weighted "
                                    "by its count (the same batch means from fewer rows: several times faster on a "
                                    "small room; off by default, as n=36 runs stalled more often with it)")
    objective: str = setting("weighted", "adam: weighted = sum (k-i+1) M_ii + beta ||A - I||^2; quotient = "
                                         "sum_j Tr(A_j^-1 M_j)", choices=("weighted", "quotient"))
    beta: float = setting(1.0, "adam: weight of ||A - I||^2")
    barrier: float = setting(2.0, "allo: barrier coefficient")
    dual_lr: float = setting(0.01, "allo: learning rate of the duals")

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}; got {self.method!r}")
        if self.decay_test not in ("window", "reference"):
            raise ValueError(f"decay_test must be window or reference; got {self.decay_test!r}")
        if self.encoder not in RGB_ENCODERS:
            raise ValueError(f"encoder must be one of {', '.join(RGB_ENCODERS)}; got {self.encoder!r}")
        if self.objective not in ("weighted", "quotient"):
            raise ValueError(f"objective must be weighted or quotient; got {self.objective!r}")
        bad = [n for n, ok in {"k": self.k >= 2, "alpha": 0 < self.alpha <= 1, "lr": self.lr > 0,
                               "state_batch": self.state_batch >= 2, "edge_batch": self.edge_batch >= 1,
                               "max_change": self.max_change > 0, "damping": self.damping > 0,
                               "cg_iters": self.cg_iters >= 1,
                               "patience": self.patience >= 1, "decay": 0 < self.decay <= 1,
                               "gn_subsample": self.gn_subsample >= 1}.items() if not ok]
        if bad:
            raise ValueError(f"invalid spectral setting(s): {', '.join(f'{b}={getattr(self, b)!r}' for b in bad)}")


class _Shuffled:
    """Indices 0..n-1 in shuffled passes: every index once per pass, each batch uniform over them."""

    def __init__(self, n: int):
        self.n, self.order, self.at = n, np.empty(0, dtype=np.int64), 0

    def take(self, count: int, rng) -> np.ndarray:
        parts = []
        while count > 0:
            if self.at == self.order.size:
                self.order, self.at = rng.permutation(self.n), 0
            part = self.order[self.at:self.at + count]
            self.at += part.size
            count -= part.size
            parts.append(part)
        return np.concatenate(parts)


class ExactSampler:
    """Uniform batches from a room's exact graph, observations for one fixed goal.

    ``agent_only``: goal-free observations instead (``Observer.agent``: the agent's
    (row, col), its plane alone, or the frame without the goal), which is what the
    actors send the spectral worker and what its evaluation scores (exact_eval.py).

    ``shuffled``: draw states and edges in shuffled passes over all of them (each
    batch still uniform, but a state appears in a long batch in proportion to
    its share, not by chance). On a room much smaller than a batch, independent
    draws put a few percent of noise on every covariance and edge form, more
    than many of the eigenvalue gaps that the columns must be rotated by; yet
    on the classic room at d=50 it scored no better (docs/results.md,
    "Spectral defaults"), so the benchmark keeps independent draws.

    ``states="degree"``: state batches drawn in proportion to each state's degree (a random end of
    a uniform edge) instead of uniformly. The covariance is then FᵀDF, so the network learns the
    generalised eigenvectors L f = λ D f, which are D^-1/2 times L_sym's: scaled by √d they span
    L_sym's eigenvectors (what the proto-value functions of ``pvf.py`` use).
    """

    def __init__(self, room: Layout, obs: str = "coords", goal_flat: int | None = None, shuffled: bool = False,
                 agent_only: bool = False, states: str = "uniform"):
        if states not in ("uniform", "degree"):
            raise ValueError(f"states must be uniform or degree, got {states!r}")
        self.room = room
        cells = room.free_flat
        if agent_only:
            if goal_flat is not None:
                raise ValueError("agent_only observations have no goal; do not pass goal_flat")
            self.obs = Observer(obs, room).agent(cells)
        else:
            goal = int(room.free_flat[-1]) if goal_flat is None else goal_flat
            self.obs = Observer(obs, room)(cells, np.full((cells.size, 1), goal))
        w = adjacency(room).tocoo()
        keep = w.row < w.col
        self.src, self.dst = w.row[keep], w.col[keep]
        self.edges_per_state = self.src.size / cells.size
        # the states a batch draws from, uniformly: each cell once, or once per edge end (its degree)
        self._state_pool = np.arange(cells.size) if states == "uniform" else np.concatenate([self.src, self.dst])
        self._passes = (_Shuffled(self._state_pool.size), _Shuffled(self.src.size)) if shuffled else None

    @property
    def state_pool_size(self) -> int:
        """States in one shuffled pass: the cells, or with ``states="degree"`` twice the edges."""
        return self._state_pool.size

    def sample_states(self, n, rng):
        i = self._passes[0].take(n, rng) if self._passes else rng.integers(self._state_pool.size, size=n)
        return self.obs[self._state_pool[i]]

    def sample_edges(self, n, rng):
        e = self._passes[1].take(n, rng) if self._passes else rng.integers(self.src.size, size=n)
        return self.obs[self.src[e]], self.obs[self.dst[e]]


class ThesisMethod:
    """Cholesky layer at rate α, then one :class:`ThesisStep` on the batch."""

    whitens = True
    weighs_rows = True  # honours Batch.state_scale and edge_scale

    def __init__(self, net, chol, cfg: SpectralConfig):
        self.net, self.chol, self.first = net, chol, True
        self.gn_subsample = cfg.gn_subsample
        self.use_reference = cfg.decay_test == "reference"
        self.reference: Batch | None = None
        self.step = ThesisStep(list(net.parameters()), ThesisStepConfig(
            max_change=cfg.max_change, damping=cfg.damping, cg_iters=cfg.cg_iters, patience=cfg.patience,
            decay=cfg.decay))

    def __call__(self, b: Batch) -> dict:
        net, chol = self.net, self.chol

        def outputs(b=b):
            return scaled(net(b.states), b.state_scale)

        def ends(b=b):
            return chol(scaled(net(b.u), b.edge_scale)), chol(scaled(net(b.v), b.edge_scale))

        with torch.no_grad():
            chol.update(outputs(), alpha=1.0 if self.first else None)
        self.first = False
        if self.use_reference and self.reference is None:
            self.reference = b

        def quotient(b=b):
            return sequential_quotient(chol(outputs(b)), *ends(b), b.edges_per_state)[0]

        # The constraint and the Grassmann distance act on the network's own outputs Ŷ:
        # the quotient cannot see their scale, and without d_g(Ŷ) pulling them towards
        # orthonormal they drift to a badly conditioned covariance, where float32 round-off
        # is larger than the gains (docs/results.md, "The thesis step"). The layer then only
        # corrects what is left.
        reference = (lambda: quotient(self.reference)) if self.use_reference else None
        n = self.gn_subsample
        sub = Batch(b.states[::n], b.u, b.v, b.edges_per_state, None if b.state_scale is None else b.state_scale[::n])
        info = self.step.step(quotient, outputs, lambda: outputs(sub), reference)
        with torch.no_grad():
            m = edge_form(*ends(), b.edges_per_state)
        return {**info, "loss": info.get("quotient_after", info["quotient"]), "rayleigh": m.diagonal().numpy()}


def make_method(cfg: SpectralConfig, net: SpectralNetwork, chol: CholeskyLayer):
    if cfg.method == "thesis":
        return ThesisMethod(net, chol, cfg)
    if cfg.method == "spectralnet":
        return SpectralNetStep(net, chol, cfg.lr)
    if cfg.method == "allo":
        return AlloStep(net, cfg.k, cfg.lr, cfg.barrier, cfg.dual_lr)
    return AdamStep(net, chol, cfg.lr, cfg.objective, cfg.beta)


class SpectralTrainer:
    """Samples a batch, runs the configured method's step, counts samples."""

    def __init__(self, obs: str, obs_shape, size: int, cfg: SpectralConfig):
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        self.net = SpectralNetwork(obs, obs_shape, size, cfg.k, cfg.hidden, encoder=cfg.encoder)
        self.chol = CholeskyLayer(cfg.k, cfg.alpha)
        self.method = make_method(cfg, self.net, self.chol)
        self.rng = np.random.default_rng(cfg.seed)
        self.iterations = 0
        self.samples = 0  # states + edge ends seen: the budget the methods are compared at

    def outputs(self, obs) -> torch.Tensor:
        y = self.net(self.net.preprocess(obs))
        return self.chol(y) if self.method.whitens else y

    def step(self, sampler) -> dict:
        cfg, net = self.cfg, self.net
        u_obs, v_obs = sampler.sample_edges(cfg.edge_batch, self.rng)
        batch = Batch(net.preprocess(sampler.sample_states(cfg.state_batch, self.rng)),
                      net.preprocess(u_obs), net.preprocess(v_obs), float(sampler.edges_per_state))
        net.calibrate(batch.states)  # keypoints: centre from the first batch, running statistics of the positions
        if cfg.distinct and getattr(self.method, "weighs_rows", False):
            batch = distinct(batch)
        info = self.method(batch)
        self.iterations += 1
        self.samples += cfg.state_batch + 2 * cfg.edge_batch
        return info

    @torch.no_grad()
    def evaluate_on(self, obs) -> np.ndarray:
        """Learned functions at the given states, (N, k), as float64."""
        return self.outputs(obs).double().numpy()
