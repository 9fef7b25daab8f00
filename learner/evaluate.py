"""Evaluation against the exact optimum: success rate and steps / optimal steps."""

from __future__ import annotations

import numpy as np
import torch

from actors.fourrooms import FourRoomsVectorEnv
from actors.rollout import HierarchicalActor


def _argmax_logp(logp: torch.Tensor) -> torch.Tensor:
    """log-probabilities of the one-hot distribution on each row's most likely entry (0 there, -inf elsewhere)."""
    best = torch.nn.functional.one_hot(logp.argmax(dim=-1), logp.shape[-1]).bool()
    return torch.zeros_like(logp).masked_fill(~best, float("-inf"))


class GreedyPolicy:
    """A view of a hierarchical policy that acts greedily: argmax of the gate, then of the option.

    It wraps the model for :class:`HierarchicalActor` (which samples from the
    returned log-probabilities; a one-hot distribution makes that the argmax).
    """

    def __init__(self, model):
        self.model = model

    def __getattr__(self, name):
        return getattr(self.model, name)

    def gate_logp(self, x: torch.Tensor) -> torch.Tensor:
        return _argmax_logp(self.model.gate_logp(x))

    def option_logp(self, x: torch.Tensor, option: int | None = None) -> torch.Tensor:
        return _argmax_logp(self.model.option_logp(x, option))


def evaluate(model, env_options: dict, episodes: int, option_duration: int, seed: int, greedy: bool = False) -> dict:
    """Run ``episodes`` episodes (one per env, all in one batch) with the policy as it acts.

    ``greedy``: act with the argmax of the gate and of the options instead
    (the usual deterministic evaluation; a greedy policy that loops never
    reaches the goal, so it can score worse than the stochastic one).

    ``ratio_to_optimal`` is mean steps / mean optimal steps, both over all
    episodes (an unfinished episode counts its step limit); the optimum is the
    BFS distance from each start to its nearest goal.
    """
    env = FourRoomsVectorEnv(num_envs=episodes, **env_options)
    actor = HierarchicalActor(env, GreedyPolicy(model) if greedy else model, option_duration, seed)
    first_opt = env._opt.copy()
    done = np.zeros(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    length = np.zeros(episodes, dtype=np.int64)
    for _ in range(env.config.step_limit):
        info = actor.step(active=~done)["info"]
        if "episode" in info:
            new = info["_episode"] & ~done
            success[new] = info["episode"]["r"][new] > 0
            length[new] = info["episode"]["l"][new]
            done |= new
            if done.all():
                break
    return {
        "success_rate": float(success.mean()),
        "mean_steps": float(length.mean()),
        "mean_optimal_steps": float(first_opt.mean()),
        "ratio_to_optimal": float(length.mean() / first_opt.mean()),
        "ratio_to_optimal_successes": float(length[success].mean() / first_opt[success].mean()) if success.any() else float("nan"),
    }
