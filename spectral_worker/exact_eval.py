"""Scoring the worker's network against the exact spectrum of the room it learns.

The worker only ever sees sampled edges; this side uses the environment's
exact graph, which it may since it only measures. In deterministic mode the
states are the agent cells for the one fixed goal, so the learned functions
are scored over them directly. In stochastic mode the state graph has one
component per goal, each a copy of the room's graph, so the functions are
scored per fixed goal over the agent cells, for a few goals spread over the
room, and the figures averaged.
"""

from __future__ import annotations

import numpy as np

from actors.fourrooms import RoomConfig, laplacian

from .spectrum import exact_spectrum, score, whiten
from .train import ExactSampler

FIGURES = ("mean_score", "subspace_similarity", "orthonormality_error", "eigenvalue_error")


class ExactEvaluation:
    def __init__(self, room_cfg: RoomConfig, goals: int = 4):
        room = room_cfg.room()
        if room_cfg.mode == "deterministic":
            goal_flats = [room.flat(*room_cfg.fixed_cells()[1][0])]
        else:
            picks = np.unique(np.linspace(0, room.num_free - 1, max(1, goals)).round().astype(int))
            goal_flats = [int(room.free_flat[i]) for i in picks]
        self.goals = goal_flats
        self.spectrum = exact_spectrum(room)
        self.lap = laplacian(room).toarray()
        self.observations = [ExactSampler(room, room_cfg.obs, g).obs for g in goal_flats]
        self.num_cells = room.num_free

    def __call__(self, trainer) -> dict:
        """Figures averaged over the goals; ``whitened_mean_score`` scores the output after an exact
        whitening over all cells, which separates the representation's quality from the layer's lag."""
        rows, whitened = [], []
        for obs in self.observations:
            f = trainer.evaluate_on(obs)
            if not np.isfinite(f).all():
                return {"mean_score": float("nan"), "finite": False}
            rows.append(score(f, self.spectrum, self.lap))
            try:
                whitened.append(score(whiten(f), self.spectrum)["mean_score"])
            except np.linalg.LinAlgError:  # rank-deficient outputs: nothing to whiten
                whitened.append(float("nan"))
        out = {name: float(np.mean([r[name] for r in rows])) for name in FIGURES}
        out["whitened_mean_score"] = float(np.mean(whitened))
        out["per_vector"] = [round(float(v), 4) for v in np.mean([r["per_vector"] for r in rows], axis=0)]
        return out
