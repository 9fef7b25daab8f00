"""Evaluation against the exact optimum: success rate and steps / optimal steps."""

from __future__ import annotations

import numpy as np

from actors.fourrooms import FourRoomsVectorEnv
from actors.rollout import HierarchicalActor


def evaluate(model, env_options: dict, episodes: int, option_duration: int, seed: int) -> dict:
    """Run ``episodes`` episodes (one per env, all in one batch) with the policy as it acts.

    ``ratio_to_optimal`` is mean steps / mean optimal steps, both over all
    episodes (an unfinished episode counts its step limit); the optimum is the
    BFS distance from each start to its nearest goal.
    """
    env = FourRoomsVectorEnv(num_envs=episodes, **env_options)
    actor = HierarchicalActor(env, model, option_duration, seed)
    first_opt = env._opt.copy()
    done = np.zeros(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    length = np.zeros(episodes, dtype=np.int64)
    for _ in range(env.config.step_limit):
        info = actor.step()["info"]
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
