"""The in-process trainer: one batched env, one model, TRPO or TRHPO updates.

It is also the performance baseline of the distributed service: the same
rollout and update code, with no transport in between.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch

from actors.fourrooms import FourRoomsVectorEnv
from actors.rollout import HierarchicalActor
from nets.policy import build_model
from protocol.models import policy_spec

from .config import PREDATING, TrainConfig
from .evaluate import evaluate
from .trhpo import update


def spec_for(cfg: TrainConfig, obs_shape, size: int):
    """The policy's ModelSpec for a run's settings."""
    return policy_spec(cfg.obs, obs_shape, size, cfg.options, cfg.hidden, cfg.channels, cfg.encoder)


@dataclass
class Timers:
    acting: float = 0.0
    updating: float = 0.0
    evaluating: float = 0.0


@dataclass
class Trainer:
    cfg: TrainConfig
    updates: int = 0
    env_steps: int = 0
    curve: list = field(default_factory=list)
    timers: Timers = field(default_factory=Timers)

    def __post_init__(self) -> None:
        cfg = self.cfg
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.env = FourRoomsVectorEnv(num_envs=cfg.num_envs, **self.env_options)
        self.model = build_model(spec_for(cfg, self.env.single_observation_space.shape, self.env.room.size))
        self.value_optimiser = torch.optim.Adam(self.model.values.parameters(), lr=cfg.value_lr)
        self.actor = HierarchicalActor(self.env, self.model, cfg.option_duration, cfg.seed)
        self.generator = torch.Generator().manual_seed(cfg.seed)

    @property
    def env_options(self) -> dict:
        c = self.cfg
        return {"size": c.size, "mode": c.mode, "obs": c.obs, "layout": c.layout, "max_steps": c.max_steps}

    def train_update(self) -> dict:
        """Collect one batch and update on it; returns the update's figures."""
        t0 = time.perf_counter()
        rollout = self.actor.collect(self.cfg.rollout_length)
        t1 = time.perf_counter()
        stats = update(self.model, self.value_optimiser, rollout, self.cfg, self.generator)
        t2 = time.perf_counter()
        self.timers.acting += t1 - t0
        self.timers.updating += t2 - t1
        self.updates += 1
        self.env_steps += rollout.actions.size
        eps = rollout.episodes
        stats.update(update_index=self.updates, env_steps=self.env_steps, episodes=int(eps["r"].size),
                     train_success=float(eps["r"].mean()) if eps["r"].size else float("nan"),
                     acting_s=t1 - t0, update_s=t2 - t1)
        return stats

    def evaluate(self) -> dict:
        t0 = time.perf_counter()
        seed = self.cfg.seed * 1_000_003 + self.updates
        result = evaluate(self.model, self.env_options, self.cfg.eval_episodes, self.cfg.option_duration, seed=seed)
        if self.cfg.eval_greedy:
            greedy = evaluate(self.model, self.env_options, self.cfg.eval_episodes, self.cfg.option_duration,
                              seed=seed, greedy=True)
            result.update({f"greedy_{k}": v for k, v in greedy.items()})
        self.timers.evaluating += time.perf_counter() - t0
        return result

    # checkpoint state ----------------------------------------------------------
    def state_dict(self) -> dict:
        return {"config": self.cfg.to_dict(), "model": self.model.state_dict(),
                "value_optimiser": self.value_optimiser.state_dict(), "updates": self.updates,
                "env_steps": self.env_steps, "curve": self.curve, "actor": self.actor.state(),
                "generator": self.generator.get_state(), "torch_rng": torch.get_rng_state()}

    def load_state_dict(self, state: dict) -> None:
        saved = {**PREDATING, **state["config"]}
        saved["hidden"] = tuple(saved["hidden"])
        mine = self.cfg.to_dict()
        mine["hidden"] = tuple(mine["hidden"])
        free = ("total_steps", "eval_every", "eval_greedy", "threads")  # may change on resume
        differ = {k for k in saved if k not in free and saved[k] != mine.get(k)}
        if differ:
            raise ValueError("checkpoint was made with other settings: "
                             + ", ".join(f"{k}={saved[k]!r} (now {mine.get(k)!r})" for k in sorted(differ)))
        self.model.load_state_dict(state["model"])
        self.value_optimiser.load_state_dict(state["value_optimiser"])
        self.updates, self.env_steps, self.curve = state["updates"], state["env_steps"], list(state["curve"])
        self.actor.load_state(state["actor"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])

