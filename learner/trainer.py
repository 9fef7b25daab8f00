"""The in-process trainer: a :class:`~learner.core.Learner` fed by one batched env in the same process.

It is also the performance baseline of the distributed service: the same
rollout and update code, with no transport in between.
"""

from __future__ import annotations

import time

from actors.fourrooms import FourRoomsVectorEnv
from actors.rollout import HierarchicalActor

from .config import TrainConfig
from .core import Learner


class Trainer:
    """A Learner and the actor that collects its batches; the learner's state is reachable as attributes."""

    def __init__(self, cfg: TrainConfig):
        self.learner = Learner(cfg)
        self.env = FourRoomsVectorEnv(num_envs=cfg.num_envs, **self.learner.env_options)
        self.actor = HierarchicalActor(self.env, self.learner.model, cfg.option_duration, cfg.seed)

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
        rollout = self.actor.collect(self.cfg.rollout_length)
        acting = time.perf_counter() - t0
        self.learner.timers.acting += acting
        stats = self.learner.update([self.learner.prepare(rollout)])
        stats["learner_update_s"] = stats["update_s"]  # Learner.update alone, as the service times it
        stats["update_s"] = time.perf_counter() - t0 - acting  # advantages included, as before
        eps = rollout.episodes
        stats.update(update_index=self.updates, env_steps=self.env_steps, episodes=int(eps["r"].size),
                     train_success=float(eps["r"].mean()) if eps["r"].size else float("nan"), acting_s=acting)
        return stats

    # checkpoint state: the learner's and the actor's (env and sampler) ------------------
    def state_dict(self) -> dict:
        return {**self.learner.state_dict(), "actor": self.actor.state()}

    def load_state_dict(self, state: dict) -> None:
        self.learner.load_state_dict(state)
        self.actor.load_state(state["actor"])
