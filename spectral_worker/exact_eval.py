"""Scoring the worker's network against the exact spectrum of the room it learns.

The worker only ever sees sampled edges; this side uses the environment's
exact graph, which it may since it only measures. The actors send edges
between agent cells with goal-free observations (actors/service.py), so the
graph the worker learns is the room's own graph in every mode, and its
functions are scored once, over all agent cells, against that graph's exact
spectrum.

Why not full states: in stochastic mode the goal is part of the state and
never changes within an episode, so the graph over (agent, goal) states is
one disconnected copy of the room per goal (177 of them for n=16), and its
lowest eigenspace is the per-goal constants. A worker deployed on such edges
learned only the constant (docs/results.md, "The spectral worker"). (That
is also why there is no per-goal averaging, nor an ``--eval-goals``, any
more.)
"""

from __future__ import annotations

import numpy as np

from actors.fourrooms import RoomConfig, laplacian

from .spectrum import exact_spectrum, score, whiten
from .train import ExactSampler

FIGURES = ("mean_score", "strict_score", "subspace_similarity", "orthonormality_error", "eigenvalue_error")


class ExactEvaluation:
    def __init__(self, room_cfg: RoomConfig):
        room = room_cfg.room()
        self.spectrum = exact_spectrum(room)
        self.lap = laplacian(room).toarray()
        self.obs = ExactSampler(room, room_cfg.obs, agent_only=True).obs  # (N, *agent view), cell-id order
        self.num_cells = room.num_free
        self.room = room
        self.outputs: np.ndarray | None = None  # the network's outputs at the last evaluation (N, k)

    def __call__(self, trainer, rotation: np.ndarray | None = None) -> dict:
        """The figures over the agent cells; ``whitened_mean_score`` scores the output after an exact
        whitening over all cells, which separates the representation's quality from the layer's lag.
        ``rotation`` (K × K, the Ritz step's: ritz.py): ``ritz_mean_score``, ``ritz_strict_score`` and
        ``ritz_strict_per_vector`` score the outputs times it, the functions the worker publishes."""
        f = self.outputs = trainer.evaluate_on(self.obs)
        if not np.isfinite(f).all():
            return {"mean_score": float("nan"), "finite": False}
        s = score(f, self.spectrum, self.lap)
        out = {name: float(s[name]) for name in FIGURES}
        if rotation is not None:
            r = score(f @ rotation, self.spectrum)
            out["ritz_mean_score"], out["ritz_strict_score"] = float(r["mean_score"]), float(r["strict_score"])
            out["ritz_strict_per_vector"] = [round(float(v), 4) for v in r["strict_per_vector"]]
        try:
            out["whitened_mean_score"] = float(score(whiten(f), self.spectrum)["mean_score"])
        except np.linalg.LinAlgError:  # rank-deficient outputs: nothing to whiten
            out["whitened_mean_score"] = float("nan")
        out["per_vector"] = [round(float(v), 4) for v in s["per_vector"]]
        out["strict_per_vector"] = [round(float(v), 4) for v in s["strict_per_vector"]]
        return out
