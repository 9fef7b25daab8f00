"""Training the spectral network from samples: the step shared by every sampler.

A sampler gives uniform state batches and uniform edge batches (the graph
store, or the exact graph of a room for tests and benchmarks). One step:
update the Cholesky layer on a state batch, then lower the sequential
Rayleigh quotient by one optimiser step on the network.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from actors.fourrooms import Layout, adjacency
from actors.fourrooms.observe import Observer

from .network import CholeskyLayer, SpectralNetwork, sequential_quotient


@dataclass
class SpectralConfig:
    k: int = 8
    alpha: float = 0.05  # rate of the running covariance
    lr: float = 1e-3
    state_batch: int = 1024
    edge_batch: int = 1024
    hidden: tuple[int, ...] = (256, 256, 256)
    seed: int = 0
    objective: str = "weighted"  # weighted: Σ (k−i+1) M_ii + β‖A − I‖² (C fixed); quotient: Σ_j Tr(A_j⁻¹ M_j)
    beta: float = 1.0


class ExactSampler:
    """Uniform batches from a room's exact graph, observations for one fixed goal."""

    def __init__(self, room: Layout, obs: str = "coords", goal_flat: int | None = None):
        self.room = room
        goal = int(room.free_flat[-1]) if goal_flat is None else goal_flat
        cells = room.free_flat
        self.obs = Observer(obs, room)(cells, np.full((cells.size, 1), goal))
        w = adjacency(room).tocoo()
        keep = w.row < w.col
        self.src, self.dst = w.row[keep], w.col[keep]
        self.edges_per_state = self.src.size / cells.size

    def sample_states(self, n, rng):
        return self.obs[rng.integers(len(self.obs), size=n)]

    def sample_edges(self, n, rng):
        e = rng.integers(self.src.size, size=n)
        return self.obs[self.src[e]], self.obs[self.dst[e]]


class SpectralTrainer:
    def __init__(self, obs: str, obs_shape, size: int, cfg: SpectralConfig):
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        self.net = SpectralNetwork(obs, obs_shape, size, cfg.k, cfg.hidden)
        self.chol = CholeskyLayer(cfg.k, cfg.alpha)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        self.rng = np.random.default_rng(cfg.seed)
        self.iterations = 0

    def outputs(self, obs) -> torch.Tensor:
        return self.chol(self.net(self.net.preprocess(obs)))

    def step(self, sampler) -> dict:
        cfg, net = self.cfg, self.net
        states = net.preprocess(sampler.sample_states(cfg.state_batch, self.rng))
        u_obs, v_obs = sampler.sample_edges(cfg.edge_batch, self.rng)
        raw_states = net(states)
        self.chol.update(raw_states.detach(), alpha=1.0 if self.iterations == 0 else None)
        y_states = self.chol(raw_states)
        y_u, y_v = self.chol(net(net.preprocess(u_obs))), self.chol(net(net.preprocess(v_obs)))
        if cfg.objective == "quotient":
            loss, rayleigh = sequential_quotient(y_states, y_u, y_v, sampler.edges_per_state)
        else:
            d = y_u - y_v
            m = sampler.edges_per_state * d.T @ d / d.shape[0]
            a = y_states.T @ y_states / y_states.shape[0]
            w = torch.arange(cfg.k, 0, -1, dtype=m.dtype)
            loss = (w * m.diagonal()).sum() + cfg.beta * ((a - torch.eye(cfg.k)) ** 2).sum()
            rayleigh = m.diagonal().detach()
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
        self.opt.step()
        self.iterations += 1
        return {"loss": float(loss.detach()), "rayleigh": rayleigh.numpy()}

    @torch.no_grad()
    def evaluate_on(self, obs) -> np.ndarray:
        """Learned functions at the given states, (N, k), as float64."""
        return self.outputs(obs).double().numpy()
