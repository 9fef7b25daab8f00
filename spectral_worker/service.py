"""``python -m spectral_worker``: learns Laplacian eigenfunctions from the actors' state-graph edges.

Subscribes to every actor's ``edges/<actor>`` stream, keeps the distinct
states and edges in a bounded graph store (``--max-states``, ``--max-edges``;
oldest evicted first, counted), and once ``--min-states`` states are in,
trains the spectral network continuously on uniform state and edge batches
(SpectralTrainer: every SpectralConfig field is a flag). Every
``--publish-every`` iterations it broadcasts versioned weights (version = the
iteration count; network and Cholesky factor, described by a ``spectral``
ModelSpec) on ``weights/spectral`` and serves the latest on
``weights/spectral/now``. What it publishes is a Ritz-rotated copy (``--ritz``,
on by default; ritz.py): the network's outputs on the store's states and edges
give the Rayleigh–Ritz rotation, folded into a copy's last linear layer, so the
published functions come ordered by Ritz value and unmixed inside clusters of
near-equal eigenvalues, in the same model spec; training goes on with the
unrotated network. A rotation that cannot be formed (outputs linearly dependent
on the stored states, non-finite) is logged and counted (``ritz_refused``) and
the unrotated weights go out. Every ``--eval-every`` iterations it scores the
network against the exact spectrum of the room named by the env flags
(``--size``, ``--layout``, ``--mode``, ``--obs``: the same as the actors'),
the raw outputs and (``ritz_*``) the Ritz-rotated ones it publishes.

The states are agent cells, whatever the mode: the actors hash the agent's
cell alone (``actors.fourrooms.agent_hash``) and send its goal-free view
(``Observer.agent``), so the store and the network take
``agent_observation_space(obs, room)`` (coords (2,), onehot (1, n, n), rgb
(n, n, 3)), and a message of any other shape is refused and counted
(``dropped_wrong_shape``). With the goal in the state, the stochastic room's
graph is one disconnected copy of the room per goal, whose lowest
eigenspace is the per-goal constants: a worker deployed on full-state edges
learned only the constant (docs/results.md, "The spectral worker").

What arrives on ``edges/*`` is decoded before it takes queue space
(plumbing/intake.py): malformed frames, and messages whose actor id is not
their key's, are counted by reason and never queued, and the queue
(``--queue-size``) is shared fairly between the actors.

Checkpoints are atomic, under ``<run-dir>/spectral/``, every
``--checkpoint-every`` iterations: the trainer and the graph store's states
and edges (a few MB at most: the states are agent cells). A restart resumes
both from there, publishes the resumed weights at once and trains on at
once; with the store refilling from the stream alone, the network would
train on the part of the room the actors still visit, bend towards that
part's eigenfunctions, and score below its checkpoint. Versions are the iteration count,
plus what a restart skipped: as the learner's, each is recorded before it is
published (``<run-dir>/spectral/version``, plumbing/versions.py) and a
restarted worker never publishes an earlier one again. It announces
itself with a liveliness token, answers ``health/spectral`` (``python -m
plumbing.probe spectral``), logs to Rerun under ``spectral`` and stops
cleanly on SIGTERM/SIGINT with a final ``stopped`` event.

With ``--settle-score S``, a worker whose last exact evaluation scored at
least S trains only ``--settled-duty`` of the wall time, ingesting and
serving in between, and goes back to training all the time as soon as an
evaluation scores below S (new states, say). A representation that has
converged then leaves the host's cores to the learner and the actors, whose
updates a busy neighbour slows down (docs/results.md, "Update time and threads").
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from actors.fourrooms import WorldConfig
from plumbing.flags import add_config_arguments, config_of, setting
from plumbing.intake import Intake
from plumbing.responder import Latest, Responder, close_service, health_responder
from plumbing.runtime import EventLog, StopSignal, add_process_arguments, incarnation, lower_priority, run_service
from plumbing.versions import VersionMark
from protocol import ProtocolError, StateEdges, encode
from protocol.keys import Keys
from protocol.session import run_id_from, settings_from

NAME = "spectral"


@dataclass
class WorkerConfig:
    """The spectral worker process' own settings beside the network's (SpectralConfig) and the world's."""

    max_states: int = setting(200_000, "graph store bound, in distinct states")
    max_edges: int | None = setting(None, "graph store bound, in distinct edges (default 3x states)")
    min_states: int = setting(500, "states to collect before training (capped at half the states the world has)")
    publish_every: int = setting(50, "iterations between weight broadcasts")
    eval_every: int = setting(200, "iterations between exact evaluations (0: never)")
    checkpoint_every: int = setting(500, "iterations between checkpoints")
    total_iterations: int = setting(0, "stop training after this many (0: never); it keeps ingesting and "
                                       "serving until stopped")
    queue_size: int = setting(256, "bounded input queue, in edge messages, shared fairly by the actors")
    metrics_every: float = setting(2.0, "seconds between telemetry points")
    settle_score: float = setting(0.0, "once an exact evaluation scores at least this (mean_score), train only "
                                       "--settled-duty of the time, until one scores below it again; 0: never settle")
    settled_duty: float = setting(0.1, "share of the wall time a settled worker trains (it ingests and serves "
                                       "the rest)")
    ritz: bool = setting(True, "publish the Ritz-rotated network (the rotation from the stored graph, folded into "
                               "the last layer; ritz.py) and score it beside the raw one (--no-ritz: raw only)")
    threads: int = setting(1, "torch threads; 1, so the learner and actors keep their cores")
    nice: int = setting(10, "added to the process' niceness (and its autogroup's when it leads its own session): "
                            "it trains all the time, so it yields the CPU to the learner and actors whenever they "
                            "want it; 0: leave it")

    def __post_init__(self) -> None:
        for name in ("max_states", "min_states", "publish_every", "checkpoint_every", "queue_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        for name in ("eval_every", "total_iterations", "nice"):
            if getattr(self, name) < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        if self.max_edges is not None and self.max_edges < 1:
            raise ValueError(f"--max-edges must be >= 1, got {self.max_edges}")
        if not 0 <= self.settle_score <= 1:
            raise ValueError(f"--settle-score must lie in [0, 1], got {self.settle_score}")
        if not 0 < self.settled_duty <= 1:
            raise ValueError(f"--settled-duty must lie in (0, 1], got {self.settled_duty}")
        if self.settle_score and not self.eval_every:
            raise ValueError("--settle-score needs the exact evaluations (--eval-every > 0) to tell when to settle")


def build_parser() -> argparse.ArgumentParser:
    from .train import SpectralConfig

    p = argparse.ArgumentParser(prog="python -m spectral_worker", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                epilog="Every flag can also be set in the environment: the world's and the run's "
                                       "as EIGENHRL_<FLAG> (EIGENHRL_SIZE), the worker's own as "
                                       "EIGENHRL_SPECTRAL_<FLAG> (EIGENHRL_SPECTRAL_MIN_STATES=64).")
    add_config_arguments(p, WorldConfig, "the world the actors run (the network's input; the exact spectrum "
                                         "for evaluation; the graph is over agent cells in either mode)")
    add_config_arguments(p, WorkerConfig, "worker")
    add_config_arguments(p, SpectralConfig, "spectral network and optimiser (SpectralConfig)")
    add_process_arguments(p, scope="spectral")
    return p


def config_from(args: argparse.Namespace):
    """(RoomConfig, SpectralConfig) from parsed flags; ValueError naming any bad setting."""
    from .train import SpectralConfig

    config_of(WorkerConfig, args)
    return config_of(WorldConfig, args).room_config(), config_of(SpectralConfig, args)


class SpectralService:
    def __init__(self, args, log: EventLog, stop: StopSignal):
        import torch

        from actors.fourrooms.observe import agent_observation_space
        from protocol.models import spectral_spec

        from .exact_eval import ExactEvaluation
        from .graph_store import GraphStore
        from .train import SpectralTrainer

        self.args, self.log, self.stop = args, log, stop
        self.room_cfg, self.cfg = config_from(args)
        torch.set_num_threads(args.threads)
        self.niceness = lower_priority(args.nice)
        self.keys = Keys(run_id_from(args))
        self.run_dir = args.run_dir or Path("runs") / self.keys.run_id
        self.ckpt = self.run_dir / NAME / "checkpoint.pt"
        self.weights_file = self.run_dir / NAME / "weights.bin"  # the latest published frame
        room = self.room_cfg.room()
        space = agent_observation_space(args.obs, room)  # the actors send agent cells (module doc)
        self.obs_shape = tuple(space.shape)
        self.store = GraphStore(self.obs_shape, space.dtype, args.max_states, args.max_edges)
        world = room.num_free
        # half the world at most: a policy need not visit every state, and then training would never begin
        self.min_states = max(1, min(args.min_states, world // 2, args.max_states))
        self.trainer = SpectralTrainer(args.obs, self.obs_shape, room.size, self.cfg)
        self.counts: Counter = Counter()
        self.by_actor: Counter = Counter()  # edges received per actor id
        self.evaluation = ExactEvaluation(self.room_cfg) if args.eval_every else None
        self.evals: list[dict] = []
        whitens = getattr(getattr(self.trainer, "method", None), "whitens", True)
        self.spec = spectral_spec(args.obs, self.obs_shape, room.size, self.cfg.k, self.cfg.hidden,
                                  whiten=bool(whitens), encoder=self.cfg.encoder)
        self.latest = Latest()  # the weights frame the now-queryable serves
        self.timers = {"ingest_s": 0.0, "train_s": 0.0, "eval_s": 0.0, "waiting_s": 0.0, "settled_s": 0.0,
                       "pictures_s": 0.0}
        self.intake = Intake(StateEdges, args.queue_size)
        self.mark = VersionMark(self.run_dir / NAME / "version")
        self.version_offset = 0  # version - iterations: above 0 once a restart skipped versions (module doc)
        self._ritz: tuple[int, object] | None = None  # (iteration, Ritz or None): one rotation per iteration
        self.resume()

    @property
    def iterations(self) -> int:
        return self.trainer.iterations

    @property
    def version(self) -> int:
        return self.iterations + self.version_offset

    @property
    def settled(self) -> bool:
        """The last exact evaluation reached ``--settle-score`` (module doc)."""
        return bool(self.args.settle_score) and bool(self.evals) and \
            self.evals[-1].get("mean_score", 0.0) >= self.args.settle_score

    @property
    def finished(self) -> bool:
        return bool(self.args.total_iterations) and self.iterations >= self.args.total_iterations

    # lifecycle ------------------------------------------------------------------
    def open(self) -> None:
        import zenoh

        from plumbing.telemetry import Telemetry

        keys = self.keys
        self.session = settings_from(self.args).open()
        self.edges_sub = self.session.declare_subscriber(keys.all("edges"), self.intake.callback)
        self.weights_pub = self.session.declare_publisher(
            keys.weights(NAME), congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE)
        self.now = Responder(self.session, keys.weights_now(NAME), self.latest.peek)
        self.health = health_responder(self.session, keys, NAME, "spectral", incarnation())
        self.token = self.session.liveliness().declare_token(keys.alive("spectral", NAME))
        self.tele = Telemetry(keys.run_id, NAME, NAME, self.args.rerun, self.run_dir, events=self.log)

    def close(self) -> None:
        close_service(self, declared=("edges_sub", "weights_pub", "token"))

    # input ------------------------------------------------------------------------
    def receive(self, frame: bytes, source: str | None = None) -> None:
        """One frame as a sample under ``edges/<source>`` brings it (None: the message's own actor id), through
        the intake; then whatever is queued."""
        self.intake.offer(source, frame)
        while (msg := self.intake.get(timeout=0)) is not None:
            self.accept(msg)
        self.intake.tally.drain(self.counts, self.log, "bad_edges")

    def accept(self, msg: StateEdges) -> None:
        try:
            added = self.store.add(msg)
        except ProtocolError as exc:  # a well-formed message of another world (obs shape or dtype)
            self.counts["dropped_wrong_shape"] += 1
            self.log("bad_edges", error=str(exc), error_type=type(exc).__name__, actor=msg.actor_id)
            return
        self.counts["accepted"] += 1
        self.by_actor[msg.actor_id] += int(msg.hash_s.size)
        self.counts["self_loops"] += added.self_loops

    def ingest(self, timeout: float = 0.0) -> int:
        """Take what is queued (waiting up to ``timeout`` for the first message); returns how many."""
        t0 = time.perf_counter()
        msg = self.intake.get(timeout=timeout if timeout > 0 else 0)
        self.intake.tally.drain(self.counts, self.log, "bad_edges")
        t1 = time.perf_counter()
        self.timers["waiting_s"] += t1 - t0
        taken = 0
        while msg is not None:
            self.accept(msg)
            taken += 1
            if taken >= self.args.queue_size:  # bounded, so a flood cannot starve training
                break
            msg = self.intake.get(timeout=0)
        self.timers["ingest_s"] += time.perf_counter() - t1
        return taken

    def ready_to_train(self) -> bool:
        return not self.finished and self.store.num_states >= self.min_states and self.store.num_edges > 0

    # weights, evaluation, checkpoints ---------------------------------------------------
    def published_modules(self):
        """The modules a weights frame carries: a Ritz-rotated copy of the network (``--ritz``), else the
        network itself."""
        from torch import nn

        from . import ritz

        net, chol = self.trainer.net, self.trainer.chol
        rotation = self.ritz_now()
        if rotation is not None:
            net, chol = ritz.fold(net, chol, rotation.rotation, whitened=self.trainer.method.whitens)
        return nn.ModuleDict({"net": net, "chol": chol})

    def ritz_now(self):
        """The Ritz rotation (ritz.Ritz) of the network as it is now on the stored graph; None without
        ``--ritz``, before any edge, or where it cannot be formed (logged and counted)."""
        from . import ritz

        if not self.args.ritz or self.store.num_edges == 0:
            return None
        if self._ritz is not None and self._ritz[0] == self.iterations:
            return self._ritz[1]
        try:
            found = ritz.of_store(self.trainer, self.store)
        except ValueError as exc:
            self.counts["ritz_refused"] += 1
            self.log("ritz_refused", iteration=self.iterations, error=str(exc))
            found = None
        self._ritz = (self.iterations, found)
        return found

    def published_spec(self):
        """The spec, with the last exact evaluation's mean_score as ``score`` (a learner opens its learned
        eigenoptions on it)."""
        from protocol import ModelSpec

        last = self.evals[-1].get("mean_score") if self.evals else None
        if last is None or not np.isfinite(last):
            return self.spec
        return ModelSpec(arch=self.spec.arch, params={**self.spec.params, "score": float(last)})

    def publish(self) -> None:
        from plumbing import checkpoint
        from protocol.models import to_weights

        try:
            frame = encode(to_weights(self.published_modules(), self.published_spec(), self.version))
        except ProtocolError as exc:  # e.g. a diverged network: non-finite weights never go on the wire
            self.counts["publish_refused"] += 1
            self.log("bad_weights", version=self.version, error=str(exc))
            return
        self.mark.claim(self.version)  # before it leaves: a restart never reuses it (module doc)
        self.latest.put(frame)
        self.weights_pub.put(frame)
        checkpoint.write_bytes(self.weights_file, frame)  # for a learner outside the run (--spectral-weights)
        self.counts["published"] += 1
        self.log("weights", version=self.version, iteration=self.iterations, bytes=len(frame),
                 ritz=self._ritz is not None and self._ritz[0] == self.iterations and self._ritz[1] is not None)

    def evaluate(self) -> dict | None:
        if self.evaluation is None:
            return None
        t0 = time.perf_counter()
        ev = self.evaluation(self.trainer, getattr(self.ritz_now(), "rotation", None))
        self.timers["eval_s"] += time.perf_counter() - t0
        ev = {k: round(v, 5) if isinstance(v, float) else v for k, v in ev.items()}
        self.evals.append({"iteration": self.iterations, **ev})
        self.log("eval", iteration=self.iterations, states=self.store.num_states, edges=self.store.num_edges,
                 by_actor=dict(self.by_actor), **ev)
        self.tele.scalars({k: v for k, v in ev.items() if isinstance(v, float)}, iteration=self.iterations)
        from .heatmaps import log_eigenfunctions

        self.timers["pictures_s"] += log_eigenfunctions(self.tele, self.evaluation, iteration=self.iterations)
        return ev

    def save(self) -> None:
        from plumbing import checkpoint

        # the trainer whole: each method keeps its own optimiser state (Adam moments, duals, step sizes)
        checkpoint.save(self.ckpt, {"spec": self.spec.params, "trainer": self.trainer, "counts": dict(self.counts),
                                    "by_actor": dict(self.by_actor), "evals": self.evals, "version": self.version,
                                    "store": self.store.snapshot()})

    def resume(self) -> None:
        from plumbing import checkpoint

        if not self.ckpt.exists():
            return
        try:
            state = checkpoint.load(self.ckpt)
        except Exception as exc:  # e.g. written by a version whose trainer classes have changed since
            raise ValueError(f"cannot load checkpoint {self.ckpt}: {type(exc).__name__}: {exc}; "
                             "use another --run-id or remove it") from exc
        if state["spec"] != self.spec.params:
            raise ValueError(f"checkpoint {self.ckpt} holds a spectral network {state['spec']}, but these flags "
                             f"build {self.spec.params}; use another --run-id or remove the checkpoint")
        wanted = dataclasses.asdict(self.trainer.cfg)
        self.trainer = state["trainer"]
        changed = sorted(k for k, v in dataclasses.asdict(self.trainer.cfg).items() if wanted.get(k) != v)
        self.counts.update(state["counts"])
        self.by_actor.update(state.get("by_actor", {}))
        self.evals = state.get("evals", [])
        saved = state.get("version", self.iterations)
        self.version_offset = self.mark.resume(saved) - self.iterations
        if "store" in state:
            self.store.restore(state["store"])
        self.log("resumed", path=str(self.ckpt), iteration=self.iterations, version=self.version, saved_version=saved,
                 last_score=self.evals[-1].get("mean_score") if self.evals else None, states=self.store.num_states,
                 edges=self.store.num_edges,
                 **({"kept_checkpoint_settings": changed} if changed else {}))

    # the loop -----------------------------------------------------------------------------
    def run(self) -> None:
        a = self.args
        if self.iterations:
            self.publish()  # late joiners get the resumed weights at once
        self.log("ready", iteration=self.iterations, min_states=self.min_states, obs=a.obs, obs_shape=self.obs_shape,
                 k=self.cfg.k, method=getattr(self.cfg, "method", None), key=self.keys.all("edges"),
                 niceness=self.niceness)
        last_metrics, last_iter, idle_since = time.monotonic(), self.iterations, time.monotonic()
        began = False
        while not self.stop.is_set():
            if not self.ready_to_train():
                if self.ingest(timeout=0.5) == 0 and time.monotonic() - idle_since > 5:
                    self.log("waiting", states=self.store.num_states, edges=self.store.num_edges,
                             min_states=self.min_states, finished=self.finished)
                    idle_since = time.monotonic()
                continue
            idle_since = time.monotonic()
            self.ingest()
            if not began and (not self.evals or self.evals[-1]["iteration"] != self.iterations):
                self.evaluate()  # the starting point of the curve
            began = True
            self.step()
            now = time.monotonic()
            if now - last_metrics >= a.metrics_every:
                self.telemetry(self.last_stats, (self.iterations - last_iter) / (now - last_metrics))
                last_metrics, last_iter = now, self.iterations
        self.ingest()  # count what arrived before the stop
        self.save()
        counts = {"received": 0, "dropped_malformed": 0, "published": 0, **self.counts}
        self.log("stopped", signal=self.stop.received, iterations=self.iterations, states=self.store.num_states,
                 edges=self.store.num_edges, evicted_states=self.store.evicted_states,
                 evicted_edges=self.store.evicted_edges, by_actor=dict(self.by_actor), **counts,
                 **{k: round(v, 3) for k, v in self.timers.items()})

    def step(self) -> None:
        a = self.args
        t0 = time.perf_counter()
        self.last_stats = self.trainer.step(self.store)
        took = time.perf_counter() - t0
        self.timers["train_s"] += took
        if self.settled:
            self.rest(took * (1 / a.settled_duty - 1))
        it = self.iterations
        if not np.isfinite(self.last_stats["loss"]):
            self.counts["nonfinite_loss"] += 1
        # line-search trials refused because the outputs would have collapsed (thesis_step.py)
        self.counts["collapsed_trials"] += self.last_stats.get("collapsed_trials", 0)
        if a.eval_every and it % a.eval_every == 0:
            was = self.settled
            self.evaluate()
            if self.settled != was:
                self.log("settled" if self.settled else "unsettled", iteration=it,
                         mean_score=self.evals[-1].get("mean_score"), duty=a.settled_duty if self.settled else 1.0)
        if it % a.publish_every == 0 or self.finished:
            self.publish()
        if it % a.checkpoint_every == 0 or self.finished:
            self.save()
        if self.finished:
            if not self.evals or self.evals[-1]["iteration"] != it:
                self.evaluate()
            self.log("finished", iteration=it, eval=self.evals[-1] if self.evals else None)

    def rest(self, seconds: float) -> None:
        """Ingest and serve, without training, for ``seconds`` (or until stopped)."""
        t0 = time.perf_counter()
        end = time.monotonic() + seconds
        while not self.stop.is_set() and (left := end - time.monotonic()) > 0:
            self.ingest(timeout=min(left, 0.5))
        self.timers["settled_s"] += time.perf_counter() - t0

    def telemetry(self, stats: dict, iterations_per_s: float) -> None:
        s = self.store
        values = {"loss": stats["loss"], "states": s.num_states, "edges": s.num_edges,
                  "evicted_states": s.evicted_states, "evicted_edges": s.evicted_edges,
                  "iterations_per_s": iterations_per_s, "dropped_malformed": 0, "dropped_queue_full": 0,
                  "dropped_wrong_shape": 0, **self.counts, "queue_depth": len(self.intake)}
        for j, r in enumerate(np.asarray(stats.get("rayleigh", []), dtype=float).ravel()):
            values[f"rayleigh/{j}"] = r
            if self.evaluation is not None:  # beside each quotient, the eigenvalue it should reach
                values[f"exact/{j}"] = float(self.evaluation.spectrum.values[j])
        self.tele.scalars(values, iteration=self.iterations)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_service(lambda: SpectralService(args, EventLog(NAME), StopSignal()))
