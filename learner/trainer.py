"""The in-process trainer: a :class:`~learner.core.Learner` fed by batched envs in the same process.

It is also the performance baseline of the distributed service: the same
rollout and update code, with no transport in between. With ``actors`` = N > 1
it splits its envs into N groups seeded as the service's actor-0 .. actor-<N-1>
(actors.rollout.actor_seed) and updates on their rollouts in that order, as
the learner service does on its actors' chunks: the service started with the
same seed then learns from the same data.
"""

from __future__ import annotations

import time

import numpy as np

from actors.fourrooms import FourRoomsVectorEnv
from actors.rollout import HierarchicalActor, actor_seed

from .config import TrainConfig
from .core import Learner


class Trainer:
    """A Learner and the actors that collect its batches; the learner's state is reachable as attributes."""

    def __init__(self, cfg: TrainConfig):
        self.learner = Learner(cfg)
        seeds = [cfg.seed] if cfg.actors == 1 else [actor_seed(cfg.seed, f"actor-{i}") for i in range(cfg.actors)]
        self.actors = [HierarchicalActor(FourRoomsVectorEnv(num_envs=cfg.num_envs // cfg.actors,
                                                            **self.cfg.world.train_env_options),
                                         self.learner.model, cfg.option_duration, seed, explore=True)
                       for seed in seeds]
        self.env = self.actors[0].env  # the room, spaces and options of every group

    @property
    def actor(self) -> HierarchicalActor:
        """The one actor of a single-group trainer."""
        if len(self.actors) != 1:
            raise RuntimeError(f"this trainer has {len(self.actors)} actors: use .actors")
        return self.actors[0]

    @property
    def cfg(self) -> TrainConfig:
        return self.learner.cfg

    @cfg.setter
    def cfg(self, cfg: TrainConfig) -> None:
        self.learner.cfg = cfg

    def __getattr__(self, name):  # model, updates, env_steps, curve, timers, evaluate, ...
        if name == "learner":
            raise AttributeError(name)
        return getattr(self.learner, name)

    def train_update(self) -> dict:
        """Collect one batch and update on it; returns the update's figures."""
        t0 = time.perf_counter()
        rollouts = [actor.collect(self.cfg.rollout_length) for actor in self.actors]
        acting = time.perf_counter() - t0
        self.learner.timers.acting += acting
        stats = self.learner.update([self.learner.prepare(r) for r in rollouts])
        stats["learner_update_s"] = stats["update_s"]  # Learner.update alone, as the service times it
        stats["update_s"] = time.perf_counter() - t0 - acting  # advantages included, as before
        r = np.concatenate([rollout.episodes["r"] for rollout in rollouts])
        stats.update(update_index=self.updates, env_steps=self.env_steps, episodes=int(r.size),
                     train_success=float(r.mean()) if r.size else float("nan"), acting_s=acting)
        return stats

    # checkpoint state: the learner's and the actor's (env and sampler) ------------------
    def state_dict(self) -> dict:
        return {**self.learner.state_dict(), "actors": [actor.state() for actor in self.actors]}

    def load_state_dict(self, state: dict, branch: bool = False) -> None:
        self.learner.load_state_dict(state, branch)
        for actor, saved in zip(self.actors, state.get("actors") or [state["actor"]], strict=True):
            actor.load_state(saved)
