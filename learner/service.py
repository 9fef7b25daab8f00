"""``python -m learner``: the learner process of the distributed service.

Collects trajectory chunks from the actors into batches, runs the TRHPO (or
TRPO) update on them, and broadcasts the new weights with a version number
(latest wins; ``weights/policy/now`` serves the current version to late
joiners). TRPO is on-policy: a chunk is used only if its policy version is
within ``--max-lag`` of the current one (default 0, the current version
only); any other chunk is dropped and counted, with its reason. A batch's
chunks go into the update in actor order (then incarnation, sequence
number), whatever order they arrived in, so with no chunk lost or stale
the service learns what ``learner.local --actors N`` learns with the same
seed, bit for bit (learner/trainer.py). Missing
sequence numbers are counted per actor incarnation. Actors joining and
leaving are noticed through their liveliness tokens; the learner never waits
for a particular actor.

With ``--eigenoptions learned`` and no ``--spectral-weights`` file it
follows the spectral worker live: it asks ``weights/spectral/now`` at start,
subscribes to ``weights/spectral``, and between two batches takes the newest
weights whose own score (the worker's last exact evaluation, in the spec)
reaches ``--eigen-score``. Until then the gate keeps the eigenoptions
closed (``eigenoptions_closed`` events say so), and every update logs the φ
version behind its intrinsic rewards (``phi_version``).

What arrives on ``traj/*`` is decoded before it takes queue space
(plumbing/intake.py): a malformed frame, or a chunk whose actor id is not
its key's, is counted by reason (``dropped_malformed`` with
``malformed.<error>``, ``dropped_wrong_source``) and never queued, and the
queue (``--queue-size``) is shared fairly between the actors, so a flood
from one key only pushes out its own chunks (``dropped_queue_full``).

Checkpoints are atomic (model, values, optimiser, version, RNG, counters,
the sequence numbers seen) under ``<run-dir>/learner/``, every
``--checkpoint-every`` updates; on restart it resumes from the newest one,
so a crash loses at most that many updates. Each version it publishes is
recorded first (``<run-dir>/learner/version``, plumbing/versions.py), and a
restarted learner publishes its resumed weights under a version above every
one published before: the actors' versions only rise, they apply the new
learner's weights at once, and the chunks they acted on lost versions are
dropped as stale. The chunks the lost incarnation received after its last
checkpoint, and those sent while no learner ran, count as ``missing_seq``.
"""

from __future__ import annotations

import argparse
import queue
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plumbing.flags import add_config_arguments, config_of, require, setting
from plumbing.intake import Intake, Newest, Tally
from plumbing.memory import release_freed
from plumbing.responder import Latest, Responder, ask_latest, close_service, health_responder
from plumbing.runtime import EventLog, StopSignal, add_process_arguments, fit_threads, incarnation, run_service
from plumbing.telemetry import Telemetry
from plumbing.versions import VersionMark
from protocol import ProtocolError, TrajectoryChunk, Weights, encode
from protocol.keys import Keys
from protocol.session import run_id_from, settings_from
from protocol.stamps import send_stamp

from .cli import IN_PROCESS, add_train_arguments, config_from, target_from
from .stopping import report

LOGGED = ("mi", "h_o", "h_o_given_x", "usage_entropy", "value_loss", "gate.kl", "gate.gain", "kl_hier",
          "kl_hier_bound", "entropy_option", "usage_over_task", "rules_in_force")


@dataclass
class ServiceConfig:
    """The learner process' own settings beside training's (TrainConfig) and the world's."""

    host_busy: int = setting(0, "threads other processes keep busy on this host while the learner updates (the "
                                "deploy file sets it: the spectral worker's); --threads 0 leaves them their cores")
    max_lag: int = setting(0, "accept chunks this many versions behind")
    total_updates: int | None = setting(None, "stop after this many updates (default: --total-steps / --batch-steps)")
    exit_when_done: bool = setting(False, "exit when done (else keep serving, counting late chunks, until SIGTERM)")
    queue_size: int = setting(256, "bounded input queue, in chunks, shared fairly by the actors")
    eigen_score: float = setting(0.9, "eigenoptions=learned, live: the spectral worker's own score (mean_score of "
                                      "its last exact evaluation) from which its eigenfunctions are used")
    episode_every: int = setting(5, "evaluations between two evaluation-episode strips in the telemetry (0: never; "
                                    "the option map is logged at every evaluation)")

    def __post_init__(self) -> None:
        checks = {"host_busy": self.host_busy >= 0, "max_lag": self.max_lag >= 0, "queue_size": self.queue_size >= 1,
                  "total_updates": self.total_updates is None or self.total_updates >= 1,
                  "eigen_score": 0 <= self.eigen_score <= 1, "episode_every": self.episode_every >= 0}
        require(self, checks, "service")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m learner", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                epilog="Every flag can also be set in the environment: the world's and the run's "
                                       "as EIGENHRL_<FLAG> (EIGENHRL_SIZE), the learner's own as "
                                       "EIGENHRL_LEARNER_<FLAG> (EIGENHRL_LEARNER_MAX_LAG=1).")
    add_train_arguments(p, defaults={"threads": 0}, skip=IN_PROCESS)
    add_config_arguments(p, ServiceConfig, "service")
    add_process_arguments(p, scope="learner")
    return p


class LearnerService:
    def __init__(self, args, log: EventLog, stop: StopSignal):
        from .core import Learner

        self.args, self.log, self.stop = args, log, stop
        self.svc = config_of(ServiceConfig, args)
        self.keys = Keys(run_id_from(args))
        self.run_dir = args.run_dir or Path("runs") / self.keys.run_id
        self.cfg = config_from(args, threads=fit_threads(args.threads, self.svc.host_busy))
        self.target = target_from(args)
        self.total_updates = self.svc.total_updates or self.cfg.total_steps // self.cfg.batch_steps
        self.learner = Learner(self.cfg)
        self.started = (time.monotonic(), 0)  # (time, env steps) when this process first broadcast
        self.counts: Counter = Counter()
        self.seq_seen: dict[tuple[str, int], int] = {}
        self.actors: set[str] = set()
        self.pending: list = []
        self.pending_steps = 0
        self.done = False
        self.latest = Latest()  # the weights frame the now-queryable serves
        self.ckpt = self.run_dir / "learner" / "checkpoint.pt"
        self.mark = VersionMark(self.run_dir / "learner" / "version")
        self.version_offset = 0  # version - updates: above 0 once a restart skipped the versions a crash lost
        self.timers = {"accept_s": 0.0, "waiting_s": 0.0, "updating_s": 0.0, "evaluating_s": 0.0, "pictures_s": 0.0,
                       "release_s": 0.0}
        self.intake = Intake(TrajectoryChunk, self.svc.queue_size)
        self.spectral_in = Newest(Weights, Tally("spectral_"))  # spectral weights, newest wins (follows_spectral)

    @property
    def version(self) -> int:
        """The version of the current weights: the update count, plus what restarts skipped (module doc)."""
        return self.learner.updates + self.version_offset

    # lifecycle ------------------------------------------------------------------
    def open(self) -> None:
        import zenoh

        self.presence: queue.Queue = queue.Queue()
        self.session = settings_from(self.args).open()
        keys = self.keys
        self.traj_sub = self.session.declare_subscriber(keys.all("traj"), self.intake.callback)
        self.alive_sub = self.session.liveliness().declare_subscriber(
            keys.alive_all("actor"), lambda s: self.presence.put((str(s.kind), Keys.last_chunk(s.key_expr))),
            history=True)
        self.weights_pub = self.session.declare_publisher(
            keys.weights(), congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
        self.now = Responder(self.session, keys.weights_now(), self.latest.peek)
        self.health = health_responder(self.session, keys, "learner", "learner", incarnation())
        self.token = self.session.liveliness().declare_token(keys.alive("learner", "learner"))
        self.tele = Telemetry(keys.run_id, "learner", "learner", self.args.rerun, self.run_dir, events=self.log,
                              blueprint="file")
        if self.follows_spectral:
            self.spectral_sub = self.session.declare_subscriber(
                keys.weights("spectral"), lambda s: self.spectral_in.put(s.payload.to_bytes()))
            ask_latest(self.session, keys.weights_now("spectral"), self.spectral_in)

    def close(self) -> None:
        close_service(self, declared=("traj_sub", "alive_sub", "weights_pub", "token", "spectral_sub"))

    # eigenfunctions -------------------------------------------------------------------------
    @property
    def follows_spectral(self) -> bool:
        """Learned eigenoptions without a weights file: φ comes live from the spectral worker."""
        return self.cfg.eigenoptions == "learned" and self.cfg.spectral_weights is None

    def take_spectral(self) -> None:
        """Use the newest spectral weights, if any arrived and the worker scores them at least --eigen-score.
        Called between batches only, so that one batch's intrinsic rewards come from one φ version."""
        held = self.spectral_in.take() if self.follows_spectral else None
        self.spectral_in.tally.drain(self.counts, self.log, "bad_spectral_weights")
        if held is None:
            return
        w, frame = held
        try:
            score = float(w.model.params.get("score", float("nan")))
            if not score >= self.svc.eigen_score:  # nan: a worker that has not evaluated yet
                self.log("eigenoptions_closed", phi_version=w.version, score=score, needs=self.svc.eigen_score,
                         uses=self.cfg.eigen_uses)
                return
            version = self.learner.set_phi(frame)
        except (ProtocolError, ValueError) as exc:
            self.counts["spectral_rejected"] += 1
            self.log("bad_spectral_weights", error=str(exc))
            return
        self.log("eigenoptions_open", phi_version=version, score=score, uses=self.cfg.eigen_uses)

    # weights and checkpoints ------------------------------------------------------------
    def broadcast(self) -> None:
        from protocol.models import to_weights

        frame = encode(to_weights(self.learner.model, self.learner.model.spec, self.version))
        self.mark.claim(self.version)  # before it leaves: a restart never reuses it (module doc)
        self.latest.put(frame)
        self.weights_pub.put(frame, attachment=send_stamp())  # its send time, beside the frame
        self.log("weights", version=self.version, bytes=len(frame))

    def resume(self) -> None:
        from plumbing import checkpoint

        if self.ckpt.exists():
            state = checkpoint.load(self.ckpt)
            self.learner.load_state_dict(state["trainer"])
            self.counts.update(state["counts"])
            self.seq_seen.update({(a, i): s for a, i, s in state.get("seq_seen", ())})
            saved = state.get("version", self.learner.updates)
            self.version_offset = self.mark.resume(saved) - self.learner.updates
            self.log("resumed", path=str(self.ckpt), version=self.version, saved_version=saved,
                     updates=self.learner.updates, published_before=self.mark.high,
                     missing_seq=self.counts["missing_seq"])

    def save(self) -> None:
        from plumbing import checkpoint

        checkpoint.save(self.ckpt, {"trainer": self.learner.state_dict(), "counts": dict(self.counts),
                                    "version": self.version,
                                    "seq_seen": [(a, i, s) for (a, i), s in self.seq_seen.items()]})

    # the loop -----------------------------------------------------------------------------
    def run(self) -> None:
        self.resume()
        if not self.learner.curve:
            self.evaluate()  # the starting point of the learning curve
        self.broadcast()
        self.started = (time.monotonic(), self.learner.env_steps)
        self.log("ready", version=self.version, batch_steps=self.cfg.batch_steps, max_lag=self.svc.max_lag,
                 threads=self.cfg.threads, target=self.target.describe(), total_updates=self.total_updates)
        idle_since = time.monotonic()
        while not self.stop.is_set():
            self._presence()
            t0 = time.perf_counter()
            chunk = self.intake.get(timeout=0.5)
            self._tally()
            if chunk is None:
                self.timers["waiting_s"] += time.perf_counter() - t0
                if time.monotonic() - idle_since > 5:
                    self.log("waiting", actors=sorted(self.actors), pending_steps=self.pending_steps,
                             version=self.version)
                    idle_since = time.monotonic()
                continue
            idle_since = time.monotonic()
            t1 = time.perf_counter()
            self.timers["waiting_s"] += t1 - t0
            self.accept(chunk)
            self.timers["accept_s"] += time.perf_counter() - t1
            if not self.done and self.pending_steps >= self.cfg.batch_steps:
                self.train()
                if self.done and self.svc.exit_when_done:
                    break
        self._drain()
        self.counts["dropped_pending_at_exit"] += len(self.pending)
        self.counts["dropped_queued_at_exit"] += len(self.intake)
        self._tally()
        self.save()
        self.log("stopped", signal=self.stop.received, version=self.version, env_steps=self.learner.env_steps,
                 **self.counts, decode_s=round(self.intake.decode_s, 3),
                 **{k: round(v, 3) for k, v in self.timers.items()})

    def _tally(self) -> None:
        """The intake's counts into this process' own, with a log line per reason of refusal (rate-limited)."""
        self.intake.tally.drain(self.counts, self.log, "bad_chunk")

    def _presence(self) -> None:
        while True:
            try:
                kind, who = self.presence.get_nowait()
            except queue.Empty:
                return
            if kind.upper().endswith("PUT"):
                self.actors.add(who)
                self.log("actor_joined", actor=who, actors=len(self.actors))
            else:
                self.actors.discard(who)
                self.log("actor_left", actor=who, actors=len(self.actors))

    def _drain(self, grace: float = 1.0) -> None:
        """Count what is still arriving, so sent = received + dropped holds at exit."""
        end = time.monotonic() + grace
        while time.monotonic() < end:
            chunk = self.intake.get(timeout=0.1)
            if chunk is not None:
                self.accept(chunk)
            elif not self.actors:
                break
            else:
                self._presence()

    def receive(self, frame: bytes, source: str | None = None) -> None:
        """One frame as a sample under ``traj/<source>`` brings it (None: the chunk's own actor id), through the
        intake; then whatever is queued."""
        self.intake.offer(source, frame)
        while (chunk := self.intake.get(timeout=0)) is not None:
            self.accept(chunk)
        self._tally()

    def accept(self, chunk: TrajectoryChunk) -> None:
        """Sort a valid chunk: counted as missing what its sequence number skips, then batched or dropped."""
        key = (chunk.actor_id, chunk.incarnation)
        expected = self.seq_seen.get(key, -1) + 1
        if chunk.seq > expected:
            self.counts["missing_seq"] += chunk.seq - expected
        self.seq_seen[key] = max(self.seq_seen.get(key, -1), chunk.seq)
        if self.done:
            self.counts["dropped_finished"] += 1
        elif chunk.policy_version > self.version or self.version - chunk.policy_version > self.svc.max_lag:
            self.counts["dropped_stale"] += 1
        elif chunk.obs.shape[2:] != self.learner.obs_shape:
            self.counts["dropped_wrong_shape"] += 1
            self.log("bad_chunk", error=f"obs shape {chunk.obs.shape[2:]} does not match this run's "
                     f"{self.learner.obs_shape}", actor=chunk.actor_id)
        else:
            from actors.rollout import Rollout

            if not self.pending:
                self.take_spectral()
            # advantages now, while the other actors are still acting: the values cannot change before the update
            self.pending.append((chunk, self.learner.prepare(Rollout.from_chunk(chunk))))
            self.pending_steps += chunk.num_steps

    def evaluate(self) -> dict:
        """The untrained policy's evaluation, the curve's first row."""
        t0 = time.perf_counter()
        row = self.learner.start()
        self.timers["evaluating_s"] += time.perf_counter() - t0
        self._log_evaluation(row)
        return row

    def _log_evaluation(self, row: dict) -> None:
        from .core import CURVE_STATS  # the update's own figures, which its update event logs

        ev = {k: v for k, v in row.items() if k not in ("update", "env_steps", *CURVE_STATS)}
        self.log("eval", version=self.version, **ev)
        self.tele.scalars({k: v for k, v in ev.items() if k != "mean_optimal_steps"}, update=self.version,
                          env_steps=self.learner.env_steps)
        from .pictures import log_pictures

        self.timers["pictures_s"] += log_pictures(self.tele, self.learner, len(self.learner.curve) - 1,
                                                  self.svc.episode_every)
        t0 = time.perf_counter()
        release_freed()  # the evaluation's and the pictures' temporaries, else the RSS grows (plumbing/memory.py)
        self.timers["release_s"] += time.perf_counter() - t0

    def train(self) -> None:
        # in actor order, whatever order they came in: a batch's content is then the same from run to run,
        # and a learner.local run with as many --actors learns from it as this one does
        pending = sorted(self.pending, key=lambda p: (p[0].actor_id, p[0].incarnation, p[0].seq))
        self.pending, self.pending_steps = [], 0
        chunks = [c for c, _ in pending]
        versions = sorted({c.policy_version for c in chunks})
        # The actors act on the policy alone, so they collect the next batch while the values are fitted
        # (the broadcast frame carries the value heads as they were before this fit; nothing reads them).
        stats = self.learner.update([p for _, p in pending], on_policy=self.broadcast)
        self.timers["updating_s"] += stats["update_s"]
        self.counts["trained"] += len(chunks)
        stale = [self.version - 1 - v for v in versions]
        successes = sum(float(c.rewards.sum()) for c in chunks)
        endings = sum(int((c.terminated | c.truncated).sum()) for c in chunks)
        stats["train_success"] = successes / endings if endings else float("nan")
        t0 = time.perf_counter()
        row = self.learner.after_update(stats)
        self.timers["evaluating_s"] += time.perf_counter() - t0
        if row is not None:
            self._log_evaluation(row)
        self.done = self.learner.finished(self.target, self.total_updates)
        figures = self._figures(stats)
        figures.update({k: v for k, v in self.counts.items() if k.startswith("dropped_")})  # drops by reason
        figures.update(batch_staleness=float(max(stale)), dropped_stale=self.counts["dropped_stale"],
                       missing_seq=self.counts["missing_seq"], queue_depth=len(self.intake))
        self.tele.scalars(figures, update=self.version, env_steps=self.learner.env_steps)
        self.log("update", version=self.version, updates=self.learner.updates, chunks=len(chunks),
                 steps=sum(c.num_steps for c in chunks), versions_used=versions, env_steps=self.learner.env_steps,
                 phi_version=self.learner.phi_version,
                 **{k: self.counts[k] for k in ("received", "trained", "dropped_stale", "missing_seq")},
                 **self.progress(),
                 **{k: round(v, 5) for k, v in figures.items() if isinstance(v, float) and np.isfinite(v)})
        if self.learner.checkpoint_due() or self.done:
            self.save()
        if self.done:
            curve = self.learner.curve
            self.log("finished", version=self.version, env_steps=self.learner.env_steps,
                     target=self.target.describe(), target_reached=self.target.reached(curve),
                     wall_s=round(time.monotonic() - self.started[0], 1), **report(curve))

    def _figures(self, stats: dict) -> dict:
        """The update's own figures (an evaluation's are in its own event and row, _log_evaluation)."""
        figures = {k: stats[k] for k in LOGGED if k in stats}
        for o in range(self.learner.model.k):  # task options, then eigenoptions
            names = (f"usage{o}", f"option{o}.kl", f"option{o}.gain", f"option{o}.accepted")
            figures.update({k: stats[k] for k in names if k in stats})
        figures.update({"gate.accepted": stats.get("gate.accepted", float("nan")), "update_s": stats["update_s"],
                        "update_cpu_s": stats["update_cpu_s"],
                        "mean_return": stats["train_success"]})
        return figures

    def progress(self) -> dict:
        """Rate since this process broadcast its first weights, the ETA of the step budget, and the last evaluation."""
        now, steps = time.monotonic(), self.learner.env_steps
        t0, s0 = self.started
        rate = (steps - s0) / max(now - t0, 1e-9)
        left = (self.total_updates - self.version) * self.cfg.batch_steps
        last = self.learner.curve[-1] if self.learner.curve else {}
        return {"steps_per_s": round(rate, 1), "eta_s": round(left / rate, 1) if rate > 0 else None,
                "total_updates": self.total_updates, "last_success": last.get("success_rate"),
                "last_ratio": last.get("ratio_to_optimal"), "wall_s": round(now - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_service(lambda: LearnerService(args, EventLog("learner"), StopSignal()))
