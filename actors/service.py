"""``python -m actors``: a rollout actor process.

Steps B batched four-room envs with the hierarchical policy (one torch
thread) and publishes, over Zenoh:

- trajectory chunks of T steps on ``traj/<actor>``, tagged with actor id,
  incarnation (new at every start), sequence number and the policy version
  that produced every step of them;
- the state-graph edges it saw between the agent's own cells (agent-cell hash of
  s and s', and the agent's goal-free view of both: the goal is fixed within an
  episode, so with it the graph would split into one room per goal),
  deduplicated within each chunk, on ``edges/<actor>``.

At start it asks the learner for the current weights (``weights/policy/now``)
and then follows the broadcast on ``weights/policy``. New weights are applied
between two env steps, never during one; the chunk in progress is then closed
and sent with the version that produced it, so a chunk never mixes versions.
Only a valid weights frame newer than the one waiting to be applied takes
the mailbox (plumbing/intake.py: garbage is counted by reason,
``weights_malformed.<error>``, and cannot push the newest out), and only a
version above the one it acts with is applied: versions never go back,
whatever restarts (plumbing/versions.py). It asks ``weights/policy/now``
again whenever a learner (re)appears (its liveliness token: a restarted
learner, or everyone reconnecting to a restarted router) and whenever
``--version-wait`` passes without a new version, so a broadcast lost in a
fault costs at most that wait; then, with no newer version, it sends another
``--chunks-per-version`` chunks of the current one.
It announces itself with a liveliness token, answers ``health/<actor>``, logs
to Rerun under ``actors/<actor>`` and stops cleanly on SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import os
import threading
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from plumbing.flags import add_config_arguments, config_of, require, setting
from plumbing.intake import Newest, Tally
from plumbing.responder import ask_latest, health_responder
from plumbing.runtime import EventLog, StopSignal, add_process_arguments, incarnation, run_service
from plumbing.telemetry import Telemetry
from protocol import StateEdges, Weights, encode
from protocol.keys import Keys
from protocol.session import run_id_from, settings_from

from .fourrooms import FourRoomsVectorEnv, WorldConfig


@dataclass
class ActorConfig:
    """The actor process' own settings (the world is the shared WorldConfig; τ comes with the weights)."""

    actor_id: str | None = setting(None, "default actor-<PC_REPLICA_NUM or pid>")
    # the in-process trainer's batch (TrainConfig: 64 envs x 64 steps) split over the deploy file's 2 actors,
    # so that the service and learner.local learn from batches of one shape
    num_envs: int = setting(32, "B, batched environments")
    chunk_steps: int = setting(64, "T, steps per trajectory chunk")
    seed: int = setting(0, "combined with the actor id")
    chunks_per_version: int = setting(1, "chunks to send per policy version before waiting for the next one "
                                         "(0: never wait); on-policy learning drops chunks of superseded versions, "
                                         "so producing more only burns CPU")
    version_wait: float = setting(5.0, "seconds to wait for a new version before asking the learner for its "
                                       "current one and, if it is not newer, sending more chunks of it")
    edges: bool = setting(True, "publish the state-graph edges (--no-edges: do not)")
    metrics_every: float = setting(2.0, "seconds between metrics")

    def __post_init__(self) -> None:
        checks = {"num_envs": self.num_envs >= 1, "chunk_steps": self.chunk_steps >= 1,
                  "chunks_per_version": self.chunks_per_version >= 0, "version_wait": self.version_wait > 0,
                  "metrics_every": self.metrics_every > 0}
        require(self, checks, "actor")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m actors", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                epilog="Every flag can also be set in the environment: the world's and the run's "
                                       "as EIGENHRL_<FLAG> (EIGENHRL_SIZE), the actor's own as EIGENHRL_ACTOR_<FLAG> "
                                       "(EIGENHRL_ACTOR_NUM_ENVS=64).")
    add_config_arguments(p, WorldConfig, "the world (shared by every process of a run)")
    add_config_arguments(p, ActorConfig, "actor")
    add_process_arguments(p, scope="actor")
    return p


class ActorService:
    def __init__(self, args, log: EventLog, stop: StopSignal):
        import torch

        from .rollout import HierarchicalActor, actor_seed  # torch behind it: only the process needs it

        torch.set_num_threads(1)
        self.args, self.log, self.stop = args, log, stop
        self.world, self.cfg = config_of(WorldConfig, args), config_of(ActorConfig, args)
        self._last_metrics, self._steps_since = time.monotonic(), 0  # the span of the next metrics (_metrics)
        self.actor_id = self.cfg.actor_id or f"actor-{os.environ.get('PC_REPLICA_NUM', os.getpid())}"
        self.incarnation = incarnation()
        self.keys = Keys(run_id_from(args))
        self.env = FourRoomsVectorEnv(num_envs=self.cfg.num_envs, **self.world.train_env_options)
        self.seed = actor_seed(self.cfg.seed, self.actor_id)
        self._actor_cls = HierarchicalActor
        self.actor = None
        self.version = -1
        self.policy_lag_ms = 0.0
        self.counts = Counter({"chunks_sent": 0, "steps_sent": 0, "edges_sent": 0, "weights_applied": 0,
                               "weights_rejected": 0, "traj_bytes": 0, "edges_bytes": 0})
        self.inbox = Newest(Weights, Tally("weights_"))
        self.learner_seen = threading.Event()  # a learner's liveliness token appeared: ask for its weights
        self.timers = {"acting_s": 0.0, "publish_s": 0.0, "waiting_s": 0.0}

    def open(self) -> None:
        import zenoh

        a, keys = self.args, self.keys
        self.session = settings_from(a).open()
        qos = {"congestion_control": zenoh.CongestionControl.BLOCK, "reliability": zenoh.Reliability.RELIABLE}
        self.traj_pub = self.session.declare_publisher(keys.traj(self.actor_id), **qos)
        self.edge_pub = self.session.declare_publisher(keys.edges(self.actor_id), **qos)
        self.weights_sub = self.session.declare_subscriber(keys.weights(),
                                                           lambda s: self.inbox.put(s.payload.to_bytes()))
        self.learner_sub = self.session.liveliness().declare_subscriber(
            keys.alive_all("learner"), lambda s: self.learner_seen.set() if str(s.kind).upper().endswith("PUT")
            else None)
        self.token = self.session.liveliness().declare_token(keys.alive("actor", self.actor_id))
        self.health = health_responder(self.session, keys, self.actor_id, "actor", self.incarnation)
        self.tele = Telemetry(keys.run_id, self.actor_id, f"actors/{self.actor_id}", a.rerun, a.run_dir,
                              events=self.log)

    def close(self) -> None:
        for thing in ("health", "weights_sub", "learner_sub", "traj_pub", "edge_pub", "token"):
            obj = getattr(self, thing, None)
            if obj is not None:
                (obj.close if thing == "health" else obj.undeclare)()
        if getattr(self, "session", None) is not None:
            self.session.close()
        if getattr(self, "tele", None) is not None:
            self.tele.close()

    # weights ------------------------------------------------------------------
    def _ask_for_weights(self) -> None:
        ask_latest(self.session, self.keys.weights_now(), self.inbox)

    def apply_new_weights(self) -> bool:
        """Load the newest weights if any arrived; True if the policy changed."""
        held, waited = self.inbox.take_timed()
        self.inbox.tally.drain(self.counts, self.log, "bad_weights")
        if held is None:
            return False
        w, _ = held
        if w.version <= self.version:
            return False
        try:
            self._load(w)
        except ValueError as exc:
            self.counts["weights_rejected"] += 1
            self.log("bad_weights", version=w.version, error=str(exc))
            return False
        self.version = w.version
        self.policy_lag_ms = 1e3 * waited  # from arrival to the first step with them
        self.counts["weights_applied"] += 1
        self.log("applied", version=w.version)
        return True

    def _load(self, w: Weights) -> None:
        from nets.policy import build_model
        from protocol.models import load_weights

        p = w.model.params
        if p.get("obs") != self.world.obs or p.get("size") != self.env.room.size:
            raise ValueError(f"weights are for obs={p.get('obs')} size={p.get('size')}, this actor runs "
                             f"obs={self.world.obs} size={self.env.room.size}")
        if "option_duration" not in p:
            raise ValueError("weights' model spec has no option_duration (the gate's tau): a learner older than "
                             "this actor sent them")
        if self.actor is None or self.actor.model.spec.params != p:
            model = build_model(w.model)
            load_weights(model, w)
            self.actor = self._actor_cls(self.env, model, int(p["option_duration"]), self.seed, explore=True)
        else:
            load_weights(self.actor.model, w)

    # acting -------------------------------------------------------------------
    def run(self) -> None:
        self.log("ready", actor=self.actor_id, incarnation=self.incarnation, num_envs=self.cfg.num_envs)
        while self.version < 0 and not self.stop.is_set():
            self._ask_for_weights()
            if not self.apply_new_weights():
                self.log("waiting_for_weights", key=self.keys.weights_now())
                self.stop.wait(1.0)
        records, edges = [], []
        self._last_metrics, self._steps_since = time.monotonic(), 0
        sent_this_version = 0
        while not self.stop.is_set():
            self._metrics()
            if self.learner_seen.is_set():  # a new learner, or a new router: a broadcast may have been missed
                self.learner_seen.clear()
                self._ask_for_weights()
                sent_this_version = 0
            if self.apply_new_weights():
                sent_this_version = 0
                if records:
                    self.publish(records, edges, self.version_of_records)
                    records, edges = [], []
            quota = self.cfg.chunks_per_version
            if not records and quota and sent_this_version >= quota:
                # enough for this version: wait for the next one (or go on after version_wait)
                t0 = time.perf_counter()
                if not self._wait_for_weights(self.cfg.version_wait):
                    self._ask_for_weights()  # the broadcast may have been lost; else more of this version
                    sent_this_version = 0
                self.timers["waiting_s"] += time.perf_counter() - t0
                continue
            if not records:
                self.version_of_records = self.version
            t0 = time.perf_counter()
            records.append(self._step(edges))
            self.timers["acting_s"] += time.perf_counter() - t0
            self._steps_since += self.cfg.num_envs
            if len(records) == self.cfg.chunk_steps:
                self.publish(records, edges, self.version_of_records)
                records, edges = [], []
                sent_this_version += 1
        if records:
            self.publish(records, edges, self.version_of_records)
        self.inbox.tally.drain(self.counts)  # what arrived since the last look
        self.log("stopped", signal=self.stop.received, **self.counts,
                 **{k: round(v, 3) for k, v in self.timers.items()})

    def _metrics(self) -> None:
        """The actor's scalars, once ``metrics_every`` seconds have passed since the last: the env steps per
        second over that span (0 while it waited for weights), its policy version and lag, and its counts."""
        now = time.monotonic()
        if now - self._last_metrics >= self.cfg.metrics_every:
            self.tele.scalars({"env_steps_per_s": self._steps_since / (now - self._last_metrics),
                               "policy_version": self.version, "policy_lag_ms": self.policy_lag_ms,
                               **self.counts}, update=self.version)
            self._last_metrics, self._steps_since = now, 0

    def _wait_for_weights(self, seconds: float) -> bool:
        """Block until new weights arrive (True), ``seconds`` pass or we are stopped (False); the metrics go on
        meanwhile, so that a waiting actor still reports."""
        end = time.monotonic() + seconds
        while not self.stop.is_set() and (left := end - time.monotonic()) > 0:
            if self.inbox.event.wait(min(left, 0.25)) or self.learner_seen.is_set():
                return True
            self._metrics()
        return False

    def _step(self, edges: list) -> dict:
        # Edges between agent cells, not full states (module docstring; docs/results.md, "The spectral worker").
        # Hashes and observations are built for the distinct edges only, at publish time.
        env = self.env
        a0 = env.agent
        rec = self.actor.step()
        if self.cfg.edges:
            a1, info = env.agent, rec["info"]
            if "final_agent" in info:  # a finished env has already reset: its last cell is in the info
                done = info["_final_agent"]
                a1[done] = info["final_agent"][done]
            edges.append((a0, a1))
        return rec

    def publish(self, records: list, edges: list, version: int) -> None:
        t0 = time.perf_counter()
        self._publish(records, edges, version)
        self.timers["publish_s"] += time.perf_counter() - t0

    def _publish(self, records: list, edges: list, version: int) -> None:
        rollout = self.actor.rollout_from(records)
        chunk = rollout.to_chunk(self.actor_id, self.incarnation, self.counts["chunks_sent"], version)
        frame = encode(chunk)
        self.traj_pub.put(frame)
        self.counts["chunks_sent"] += 1
        self.counts["traj_bytes"] += len(frame)  # what crosses to another host per step (docs/scaling.md)
        self.counts["steps_sent"] += chunk.num_steps
        if edges:
            a0, a1 = (np.concatenate(parts) for parts in zip(*edges))
            h0, h1, o0, o1 = self.env.agent_edges(a0, a1)  # distinct within the chunk
            msg = StateEdges(actor_id=self.actor_id, seq=self.counts["chunks_sent"] - 1, hash_s=h0,
                             hash_next=h1, obs=o0, next_obs=o1)
            frame = encode(msg)
            self.edge_pub.put(frame)
            self.counts["edges_sent"] += int(h0.size)
            self.counts["edges_bytes"] += len(frame)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def make() -> ActorService:
        service = ActorService(args, EventLog(args.actor_id or "actor"), StopSignal())
        service.log = EventLog(service.actor_id)  # the id may be derived at construction
        return service
    return run_service(make)
