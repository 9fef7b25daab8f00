"""The learner: one object that both the in-process trainer and the learner service drive.

:class:`Learner` holds what learning needs and nothing about where the data
comes from: the model, the value optimiser, the RNG, the counters and the
learning curve. Its interface is small, after Acme's ``core.py``:

- ``prepare(rollout)``: a rollout's advantages under the current values
  (the service computes them as chunks arrive);
- ``update(parts, on_policy=None)``: one TRPO/TRHPO update on prepared parts;
  ``on_policy`` runs once the acting policy is final, before the values are
  fitted (the service broadcasts the weights there);
- ``after_update(stats)``: the run's bookkeeping, the same in both drivers:
  the evaluation when one is due (every ``eval_every`` updates, and at the
  end of the step budget), its row on the curve;
- ``finished(target)``, ``checkpoint_due()``: when to stop and when to save;
- ``evaluate()``, ``state_dict()``, ``load_state_dict()``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from actors.fourrooms import FourRoomsVectorEnv
from nets.adam import Adam
from nets.policy import build_model
from protocol.models import policy_spec

from .config import PREDATING, TrainConfig
from .eigenoptions import arrange, exact_table, follow, learned_table, optimum_reach, peaks
from .evaluate import eigenoption_quality, evaluate
from .stopping import Target
from .trhpo import advantage_part, fit_values, join_parts, policy_update

# per-update figures that each curve row carries beside its evaluation
CURVE_STATS = ("mi", "h_o", "h_o_given_x", "usage_entropy", "value_loss", "kl_hier", "kl_hier_bound", "train_success",
               "usage_over_task", "rules_in_force")
# usage_task_below frees the eigenoptions' share once an evaluation is this successful (and short enough)
USAGE_FREE_SUCCESS = 0.95
# settings a resumed run may change
RESUMABLE = ("total_steps", "eval_every", "eval_greedy", "threads", "checkpoint_every")
# settings read only once usage_task_below has switched: a run branched before the switch may change them
AFTER_SWITCH = ("usage_after", "mi_after", "gate_max_kl_after", "eigen_stop_after", "eigen_start_after",
                "entropy_weight_after", "eigen_learning_after", "eigen_entropy_weight_after")
# the model's buffers that eigen_stop_after and eigen_start_after add: a branch from a run without them has none
AFTER_SWITCH_BUFFERS = ("phi_options", "peak_cells", "rules_in_force")


def switching_updates(curve: list[dict], below: float, before: float = math.inf) -> list[int]:
    """The updates of the trained policy's evaluations in ``curve`` that switch ``usage_task_below``
    (= ``below``); the first of them is the switch. ``before``: only those before this update, so that an
    update after the switch has trained."""
    good = Target(success=USAGE_FREE_SUCCESS, ratio=below, hold=1)
    return [row["update"] for row in curve if 0 < row.get("update", 0) < before and good.met_by(row)]


def load_model_state(model, saved: dict, may_lack: tuple[str, ...] = ()) -> None:
    """A checkpoint's tensors into ``model``. Buffers the checkpoint's run had no use for keep the model's:
    ``rules_in_force`` (checkpoints from before it: every rule in force) and ``may_lack``."""
    mine = model.state_dict()
    lacking = sorted(set(mine) - set(saved))
    if any(name not in ("rules_in_force",) + may_lack for name in lacking):
        raise ValueError(f"checkpoint's model lacks {', '.join(lacking)}")
    model.load_state_dict({**{k: mine[k] for k in lacking}, **saved})


def spec_for(cfg: TrainConfig, obs_shape, size: int):
    """The policy's ModelSpec for a run's settings. Rules that come in at the switch are in the spec from the
    start, held back by the model's ``rules_in_force`` until then (``Learner.hold_rules``)."""
    return policy_spec(cfg.obs, obs_shape, size, cfg.options + cfg.num_eigenoptions, cfg.hidden, cfg.channels,
                       cfg.encoder, cfg.option_duration, cfg.num_eigenoptions, cfg.eigen_inputs,
                       cfg.eigen_stop_after or cfg.eigen_stop, cfg.eigen_start_after or cfg.eigen_start,
                       cfg.task_stop, cfg.eigen_duration or None, cfg.eigen_duration_after, cfg.eigen_view,
                       cfg.eigen_explore if cfg.num_eigenoptions else 0.0)


@dataclass
class Timers:
    acting: float = 0.0
    updating: float = 0.0
    evaluating: float = 0.0


class Learner:
    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        probe = FourRoomsVectorEnv(num_envs=1, **self.env_options)  # the shapes the model reads
        self.obs_shape = tuple(probe.single_observation_space.shape)
        self.model = build_model(spec_for(cfg, self.obs_shape, probe.room.size))
        # torch.optim.Adam's steps without its import of torch._dynamo, seconds of every (re)start (nets/adam.py)
        self.value_optimiser = Adam(self.model.values.parameters(), lr=cfg.value_lr)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.room = probe.room
        self.phi, self.phi_version, self.peaks = None, None, None
        self._reach: tuple[np.ndarray, np.ndarray] | None = None  # (φ, its optimum_reach), computed when evaluated
        if cfg.eigenoptions == "exact":
            self._use_phi(arrange(exact_table(probe.room, cfg.eigenfunctions), probe.room, cfg.eigen_rotation,
                                  cfg.eigen_directions))
        elif cfg.eigenoptions == "learned" and cfg.spectral_weights is not None:
            path = Path(cfg.spectral_weights)
            if not path.is_file():
                raise ValueError(f"spectral_weights: no weights file at {path}")
            self.set_phi(path.read_bytes())
        if cfg.num_eigenoptions:
            self.model.close_eigenoptions(self.phi is None)  # learned, live: closed until a φ arrives
        self.updates, self.env_steps = 0, 0
        self.curve: list[dict] = []
        self.timers = Timers()
        self.hold_rules()

    def hold_rules(self) -> None:
        """The model's eigen_stop and eigen_start rules in force, save those of ``eigen_stop_after`` and
        ``eigen_start_after`` until the first update after their switch (``rules_below``): the batches after
        that update are collected with them, in one process and in the service (whose broadcast follows the
        update). It reads the curve, as ``usage_freed`` does; the buffer travels to the actors with the
        weights."""
        if self.model.eigen_stop == "tau" and self.model.eigen_start == "anywhere":
            return
        below = self.cfg.rules_below
        after = below is not None and bool(switching_updates(self.curve, below, self.updates))
        self.model.set_rules_in_force(after or self.cfg.eigen_stop_after is None,
                                      after or self.cfg.eigen_start_after is None)

    @property
    def env_options(self) -> dict:
        return self.cfg.world.env_options

    def optimum_reach(self) -> np.ndarray:
        """How far the exact optimum of each eigenoption of the current φ climbs (``optimum_reach``, at the
        eigenoptions' discount): computed at the first evaluation of each φ, not when a frame arrives."""
        if self._reach is None or self._reach[0] is not self.phi:
            self._reach = (self.phi, optimum_reach(self.phi, self.room, self.cfg.eigenoption_gamma))
        return self._reach[1]

    def set_phi(self, frame: bytes) -> int:
        """Eigenfunctions from a spectral worker's weights frame (learner/eigenoptions.py); opens the
        eigenoptions. Returns the frame's version."""
        table, self.phi_version = learned_table(frame, self.room, self.cfg.obs, self.cfg.eigenfunctions)
        self._use_phi(follow(arrange(table, self.room, self.cfg.eigen_rotation, self.cfg.eigen_directions),
                             self.phi, self.room))
        if self.cfg.num_eigenoptions:
            self.model.close_eigenoptions(False)
        return self.phi_version

    def _use_phi(self, phi: np.ndarray) -> None:
        """φ (n*n, m), its peaks, and both into the model's buffers that read them (inputs; the eigenoptions'
        ends and starts), which travel to the actors."""
        self.phi, self.peaks = phi, peaks(phi, self.room)
        if self.cfg.eigen_inputs:
            self.model.set_phi_inputs(self.phi)
        if self.model.eigen_stop != "tau":
            self.model.set_phi_options(self.phi)
        if self.model.eigen_start != "anywhere":
            self.model.set_peak_cells(self.peaks)

    # learning ---------------------------------------------------------------------------
    def prepare(self, rollout) -> dict:
        """The rollout's advantages under the current values (trhpo.advantage_part)."""
        return advantage_part(self.model, rollout, self.cfg, self.phi, self.peaks)

    def update(self, parts: list[dict], on_policy=None) -> dict:
        """One update on prepared parts of the current policy's data; returns its figures."""
        t0, c0 = time.perf_counter(), time.thread_time()
        batch = join_parts(parts)
        freed = self.usage_freed
        cfg = self.switched_config() if freed else self.cfg
        stats = policy_update(self.model, batch, cfg)
        if self.cfg.usage_task_below is not None:
            stats["usage_over_task"] = float(freed)
        self.updates += 1
        self.hold_rules()
        if self.cfg.eigen_stop_after or self.cfg.eigen_start_after:  # the batches after this one collected under them
            stats["rules_in_force"] = float(self.model.rules_in_force.min())
        if on_policy is not None:
            on_policy()
        stats["value_loss"] = fit_values(self.model, self.value_optimiser, batch, self.cfg, self.generator)
        self.env_steps += int(batch.actions.numel())
        if self.phi_version is not None:
            stats["phi_version"] = self.phi_version  # the spectral network's version behind the intrinsic rewards
        stats["update_s"] = time.perf_counter() - t0
        # this thread's CPU time: beside update_s it tells work from waiting for a core or the GIL
        stats["update_cpu_s"] = time.thread_time() - c0
        self.timers.updating += stats["update_s"]
        return stats

    def switched_config(self) -> TrainConfig:
        """The settings after the switch of ``usage_task_below``: its ``*_after`` settings in force."""
        c = self.cfg
        return replace(c, usage_over=c.usage_after, mi_options=c.mi_after, usage_task_below=None, mi_after="all",
                       gate_max_kl=c.gate_max_kl if c.gate_max_kl_after is None else c.gate_max_kl_after,
                       gate_max_kl_after=None, eigen_stop=c.eigen_stop_after or c.eigen_stop,
                       eigen_start=c.eigen_start_after or c.eigen_start, eigen_stop_after=None,
                       eigen_start_after=None, eigen_rules_below=None, entropy_weight_after=None,
                       eigen_duration=c.eigen_duration_after or c.eigen_duration, eigen_duration_after=None,
                       eigen_learning=c.eigen_learning_after or c.eigen_learning, eigen_learning_after=None,
                       entropy_weight=c.entropy_weight if c.entropy_weight_after is None else c.entropy_weight_after,
                       eigen_entropy_weight=(c.eigen_entropy_weight if c.eigen_entropy_weight_after is None
                                             else c.eigen_entropy_weight_after), eigen_entropy_weight_after=None)

    @property
    def usage_freed(self) -> bool:
        """``usage_task_below``: some evaluation of the trained policy has reached it, so the usage term now
        covers the task options alone. It reads the curve, which checkpoints keep, so a resumed run switches
        where an uninterrupted one did."""
        if self.cfg.usage_task_below is None:
            return False
        return bool(switching_updates(self.curve, self.cfg.usage_task_below))

    # the run ------------------------------------------------------------------------------
    def start(self) -> dict:
        """The untrained policy's evaluation, as the curve's first row (update 0), unless resumed."""
        if not self.curve:
            self.curve.append({"update": 0, "env_steps": 0, **self.evaluate()})
        return self.curve[-1]

    @property
    def budget_spent(self) -> bool:
        """No room for another batch in the step budget."""
        return self.env_steps + self.cfg.batch_steps > self.cfg.total_steps

    def after_update(self, stats: dict) -> dict | None:
        """Evaluate when due (every ``eval_every`` updates, and once the budget is spent); returns the
        curve row it appended, or None."""
        if self.updates % self.cfg.eval_every and not self.budget_spent:
            return None
        row = {"update": self.updates, "env_steps": self.env_steps, **self.evaluate(),
               **{k: stats[k] for k in CURVE_STATS if k in stats}}
        self.curve.append(row)
        return row

    def finished(self, target: Target, max_updates: int | None = None) -> bool:
        """The target reached, the step budget spent, or ``max_updates`` done."""
        return (target.reached(self.curve) or self.budget_spent
                or (max_updates is not None and self.updates >= max_updates))

    def checkpoint_due(self) -> bool:
        return self.updates % self.cfg.checkpoint_every == 0

    def evaluate(self) -> dict:
        t0 = time.perf_counter()
        seed = self.cfg.seed * 1_000_003 + self.updates
        result = evaluate(self.model, self.env_options, self.cfg.eval_episodes, self.cfg.option_duration, seed=seed)
        if self.cfg.eval_greedy:
            greedy = evaluate(self.model, self.env_options, self.cfg.eval_episodes, self.cfg.option_duration,
                              seed=seed, greedy=True)
            result.update({f"greedy_{k}": v for k, v in greedy.items()})
        if self.phi is not None and self.cfg.num_eigenoptions:
            result.update(eigenoption_quality(self.model, self.env_options, self.phi, self.cfg.gamma))
            result.update({f"eigen{j}.optimum_reach": float(r) for j, r in enumerate(self.optimum_reach())})
        self.timers.evaluating += time.perf_counter() - t0
        return result

    # checkpoint state ----------------------------------------------------------
    def state_dict(self) -> dict:
        return {"config": self.cfg.to_dict(), "model": self.model.state_dict(),
                "value_optimiser": self.value_optimiser.state_dict(), "updates": self.updates,
                "env_steps": self.env_steps, "curve": self.curve, "generator": self.generator.get_state(),
                "torch_rng": torch.get_rng_state(),
                # the live φ, so that a restarted learner matches the worker's next version to it (``follow``)
                "phi": None if self.phi is None else torch.from_numpy(self.phi.copy()), "phi_version": self.phi_version}

    def load_state_dict(self, state: dict, branch: bool = False) -> None:
        """Restore a checkpoint made with the same settings (ValueError naming those that differ).

        ``branch``: the settings of ``AFTER_SWITCH`` may differ too, provided the checkpoint trained no
        update after its switch. Every update so far then read none of them, so the branched run goes
        on exactly as this config trained from the start would."""
        saved = {**PREDATING, **state["config"]}
        saved["hidden"] = tuple(saved["hidden"])
        mine = self.cfg.to_dict()
        mine["hidden"] = tuple(mine["hidden"])
        free = RESUMABLE + AFTER_SWITCH if branch else RESUMABLE
        if branch and self.cfg.eigen_rules_below is not None and switching_updates(
                state["curve"], self.cfg.eigen_rules_below, state["updates"]):
            free = tuple(k for k in free if k not in ("eigen_stop_after", "eigen_start_after"))  # already read
        differ = {k for k in saved if k not in free and saved[k] != mine.get(k)}
        if branch and self.cfg.usage_task_below is not None:
            switched = switching_updates(state["curve"], self.cfg.usage_task_below, state["updates"])
            if switched:
                raise ValueError(f"cannot branch: the checkpoint switched after update {switched[0]} and trained "
                                 f"on to update {state['updates']} under its own {', '.join(AFTER_SWITCH)}; "
                                 "branch from its switch.pt")
        if differ:
            raise ValueError("checkpoint was made with other settings: "
                             + ", ".join(f"{k}={saved[k]!r} (now {mine.get(k)!r})" for k in sorted(differ)))
        # a branch may also lack the buffers that eigen_stop_after and eigen_start_after add (φ's, which
        # _use_phi has filled, and the rules')
        load_model_state(self.model, state["model"], AFTER_SWITCH_BUFFERS if branch else ())
        if self.phi is None and state.get("phi") is not None:  # live φ (checkpoints before stop 40 have none)
            self._use_phi(state["phi"].numpy())
            self.phi_version = state["phi_version"]
        if self.cfg.num_eigenoptions:  # without a φ (none saved, none read yet): closed until one arrives
            self.model.close_eigenoptions(self.phi is None)
        self.value_optimiser.load_state_dict(state["value_optimiser"])
        self.updates, self.env_steps, self.curve = state["updates"], state["env_steps"], list(state["curve"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self.hold_rules()
