"""Acting with the hierarchical policy in a batched env (call-and-return options).

The gate picks an option at the first step of every episode and every τ-th
step after that (fixed termination; the model's eigen_duration τ_e for an
eigenoption); between decisions the chosen option acts. In a training
actor's explore envs (the model's eigen_explore) a uniform draw over the
eigenoptions stands in for the gate.
With the model's eigen_stop ``no-raise`` an eigenoption also ends after a step
that does not raise its φ, and with task_stop ``bump`` a task option after a
step that leaves the agent in its cell; the gate decides at the next step.
Every step records what the learner needs: the option, whether the step was a
decision, log π_g(o | s) at decisions and log π(a | s, o), all from the
behaviour policy. Used by the in-process trainer and by the actor process.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field, fields

import numpy as np
import torch

from protocol.messages import TrajectoryChunk

from .fourrooms import FourRoomsVectorEnv


@dataclass
class Rollout:
    """T steps of B envs; arrays are (T, B) unless noted (see TrajectoryChunk)."""

    obs: np.ndarray  # (T, B, *O)
    actions: np.ndarray
    options: np.ndarray
    decisions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    logp_action: np.ndarray
    logp_option: np.ndarray
    bootstrap_obs: np.ndarray  # (B, *O)
    bootstrap_option: np.ndarray  # (B,)
    bootstrap_decision: np.ndarray  # (B,)
    episodes: dict = field(default_factory=dict)  # finished episodes: "r", "l", "optimal_steps" arrays

    def to_chunk(self, actor_id: str, incarnation: int, seq: int, policy_version: int) -> TrajectoryChunk:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "episodes"}
        return TrajectoryChunk(actor_id=actor_id, incarnation=incarnation, seq=seq,
                               policy_version=policy_version, **arrays)

    @classmethod
    def from_chunk(cls, chunk: TrajectoryChunk) -> Rollout:
        # copies: decoded arrays are read-only views of the received frame
        return cls(**{f.name: np.array(getattr(chunk, f.name)) for f in fields(cls) if f.name != "episodes"})


def actor_seed(seed: int, actor_id: str) -> int:
    """The seed of the named actor's envs and sampler in a run seeded with ``seed``."""
    return seed * 1_000_003 + zlib.crc32(actor_id.encode())


def sample_categorical(rng: np.random.Generator, logp: torch.Tensor) -> np.ndarray:
    """One draw per row of (B, n) log-probabilities, by inverse CDF with numpy's RNG."""
    return sample_probs(rng, logp.exp().double().numpy())


def sample_probs(rng: np.random.Generator, probs: np.ndarray) -> np.ndarray:
    """One draw per row of (B, n) probabilities (float64), by inverse CDF with numpy's RNG."""
    cdf = np.cumsum(probs, axis=1)
    u = rng.random(probs.shape[0]) * cdf[:, -1]
    return np.minimum((cdf < u[:, None]).sum(axis=1), probs.shape[1] - 1)


class HierarchicalActor:
    """Steps ``env`` with ``model`` (a nets.policy.HierarchicalPolicy)."""

    def __init__(self, env: FourRoomsVectorEnv, model, option_duration: int, seed: int, explore: bool = False):
        """``explore``: a training actor, whose envs of the model's ``explore_envs`` draw eigenoptions uniformly
        instead of by the gate (the spec's eigen_explore; an evaluation acts with the gate everywhere)."""
        if option_duration < 1:
            raise ValueError(f"option_duration must be >= 1, got {option_duration}")
        self.env, self.model, self.tau = env, model, option_duration
        self.explore = model.explore_envs(env.num_envs) if explore else np.zeros(env.num_envs, dtype=bool)
        self.rng = np.random.default_rng(seed)
        b = env.num_envs
        self.obs, _ = env.reset(seed=seed)
        self.option = np.zeros(b, dtype=np.int64)
        self.age = np.zeros(b, dtype=np.int64)  # steps since the last decision
        self.fresh = np.ones(b, dtype=bool)  # next step starts an episode

    def next_is_decision(self) -> np.ndarray:
        return self.fresh | (self.age >= self.limits[self.option])

    @property
    def limits(self) -> np.ndarray:
        """(k,) each option's τ (the model's eigen_duration), read at every step: the rules that change it
        arrive with the weights."""
        return self.model.option_limits(self.tau)

    @torch.no_grad()
    def step(self, active: np.ndarray | None = None) -> dict:
        """One step of every env; returns that step's record and the env's info.

        ``active`` (B,) bool: only those envs consult the policy (the others step with action 0 and
        their records mean nothing); evaluation passes the envs whose episode is still running, so
        the tail of a few long episodes costs a few rows of network, not the whole batch."""
        b = self.env.num_envs
        live = np.arange(b) if active is None else np.flatnonzero(active)
        x = self.model.preprocess(self.obs if active is None else self.obs[live])
        decision = self.next_is_decision() if active is None else self.next_is_decision() & active
        logp_option = np.zeros(b, dtype=np.float32)
        if decision.any():
            picks = decision if active is None else decision[live]
            gate = self.model.gate_logp(x[torch.from_numpy(picks)])
            drawn = self.explore[decision]
            if drawn.any():
                gate[torch.from_numpy(drawn)] = self.model.explore_logp(gate[torch.from_numpy(drawn)])
            chosen = sample_categorical(self.rng, gate)
            self.option[decision] = chosen
            self.age[decision] = 0
            logp_option[decision] = gate[torch.arange(len(chosen)), torch.from_numpy(chosen)].numpy()
        act_logp = self.model.option_logp(x)[torch.arange(live.size), torch.from_numpy(self.option[live])]
        actions = np.zeros(b, dtype=np.int64)
        logp_action = np.zeros(b, dtype=np.float32)
        actions[live] = sample_categorical(self.rng, act_logp)
        logp_action[live] = act_logp[torch.arange(live.size), torch.from_numpy(actions[live])].numpy()
        record = {"obs": self.obs, "actions": actions, "options": self.option.copy(), "decisions": decision,
                  "logp_action": logp_action, "logp_option": logp_option}
        stops = self.model.ends_early
        cells = self.env.agent if stops else None
        self.obs, rewards, term, trunc, info = self.env.step(actions)
        self.age += 1
        if stops:  # an eigenoption that did not climb, or a task option that bumped, ends: the gate decides next
            self.age[self.model.stalled_cells(cells, self.env.agent, self.option)] = self.limits.max()
        self.fresh = term | trunc
        record.update(rewards=rewards, terminated=term, truncated=trunc, info=info)
        return record

    def collect(self, steps: int) -> Rollout:
        """``steps`` steps of every env as a Rollout."""
        return self.rollout_from([self.step() for _ in range(steps)])

    def rollout_from(self, records: list[dict]) -> Rollout:
        """A Rollout of consecutive step records, bootstrapped from the current state."""
        keys = ("obs", "actions", "options", "decisions", "rewards", "terminated", "truncated",
                "logp_action", "logp_option")
        arrays = {k: np.stack([r[k] for r in records]) for k in keys}
        episodes = {"r": [], "l": [], "optimal_steps": []}
        for r in records:
            if "episode" in r["info"]:
                done = r["info"]["_episode"]
                for k in episodes:
                    episodes[k].append(r["info"]["episode"][k][done])
        return Rollout(**arrays, bootstrap_obs=self.obs.copy(), bootstrap_option=self.option.copy(),
                       bootstrap_decision=self.next_is_decision(),
                       episodes={k: np.concatenate(v) if v else np.zeros(0) for k, v in episodes.items()})

    # checkpointing ----------------------------------------------------------
    def state(self) -> dict:
        env = self.env
        return {"rng": self.rng.bit_generator.state, "obs": self.obs, "option": self.option, "age": self.age,
                "fresh": self.fresh, "env_rng": env._np_random.bit_generator.state, "agent": env._agent,
                "goals": env._goals, "t": env._t, "opt": env._opt}

    def load_state(self, state: dict) -> None:
        env = self.env
        self.rng.bit_generator.state = state["rng"]
        env._np_random.bit_generator.state = state["env_rng"]
        self.obs, self.option, self.age, self.fresh = (np.array(state[k]) for k in ("obs", "option", "age", "fresh"))
        env._agent[:], env._goals[:], env._t[:], env._opt[:] = state["agent"], state["goals"], state["t"], state["opt"]
