"""Faults injected into a service that the bundled runner runs, and what its logs tell of the recovery.

tests/test_faults.py asserts the recovery from each fault, and bench/faults.py
measures it, with this module:

- :class:`Deployment` runs ``python -m deploy up --engine builtin`` on a
  variant of the shipped deploy file (its restart policies as shipped) in a
  folder of its own, on a free loopback port, and reads back the runner's
  events (the pid of every start) and every process' log;
- each fault function (:data:`FAULTS`) injects one fault into a running
  deployment by signalling the process group the runner started, waits for
  the recovery (a hard timeout) and returns one row of the fault table: time
  to recover, updates lost, chunks lost, and the facts behind them.

Times are wall-clock differences between log lines (``ts``, unix seconds) and
the moment of the fault. "Chunks lost" are sequence numbers the learner never
got (``missing_seq``): for a learner killed, the chunks it received after its
last checkpoint (their updates are lost with it) and those sent while no
learner ran.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import yaml

from plumbing.runtime import free_port, read_events

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "deploy" / "process-compose.yaml"
ACTORS = ("actor-0", "actor-1")

# A tiny service: the n=8 deterministic room, 2 actors x 8 envs x 32 steps = one 512-step batch per version,
# a checkpoint every 5 updates, a small spectral network checkpointed every 20 iterations, no Rerun.
CHECKPOINT_EVERY = 5
SMALL_ENV = {
    "EIGENHRL_SIZE": "8", "EIGENHRL_MODE": "deterministic", "EIGENHRL_OBS": "coords", "EIGENHRL_MAX_STEPS": "60",
    "EIGENHRL_RERUN": "off", "EIGENHRL_LEARNER_BATCH_STEPS": "512", "EIGENHRL_LEARNER_EVAL_EVERY": "100000",
    "EIGENHRL_LEARNER_EVAL_EPISODES": "16", "EIGENHRL_LEARNER_TOTAL_UPDATES": "1000000",
    "EIGENHRL_LEARNER_CHECKPOINT_EVERY": str(CHECKPOINT_EVERY), "EIGENHRL_ACTOR_NUM_ENVS": "8",
    "EIGENHRL_ACTOR_CHUNK_STEPS": "32",
}
SPECTRAL_ENV = ["EIGENHRL_SPECTRAL_K=4", "EIGENHRL_SPECTRAL_HIDDEN=64 64", "EIGENHRL_SPECTRAL_STATE_BATCH=256",
                "EIGENHRL_SPECTRAL_EDGE_BATCH=256", "EIGENHRL_SPECTRAL_EVAL_EVERY=10",
                "EIGENHRL_SPECTRAL_PUBLISH_EVERY=10", "EIGENHRL_SPECTRAL_CHECKPOINT_EVERY=20",
                "EIGENHRL_SPECTRAL_SETTLE_SCORE=0.9", "EIGENHRL_SPECTRAL_SETTLED_DUTY=0.2"]


class FaultTimeout(AssertionError):
    """A recovery did not happen within its hard timeout; the message has the logs' tails."""


def service_doc(path: Path = SHIPPED) -> dict:
    """A deploy file (the shipped one), made to run on: no target or exit when done, the small spectral network."""
    doc = yaml.safe_load(Path(path).read_text())
    learner = doc["processes"]["learner"]
    learner["environment"] = [e for e in learner["environment"] if "EXIT_WHEN_DONE" not in e and "TARGET" not in e]
    spectral = doc["processes"]["spectral"]
    spectral["environment"] = list(SPECTRAL_ENV) + [e for e in spectral["environment"] if "CREDENTIALS" in e]
    return doc


class Deployment:
    """One ``python -m deploy up`` in ``folder`` (a context manager: it is stopped, or killed, on leaving)."""

    def __init__(self, folder: Path, env: dict[str, str] | None = None, doc: dict | None = None,
                 run_id: str = "faults", processes: tuple[str, ...] = (), prefix: tuple[str, ...] = (),
                 small: bool = True):
        """``small``: the tiny service of SMALL_ENV; False runs the deploy file's own settings (the main job's).
        ``prefix``: what the runner's command line runs under, e.g. ip netns exec NS (deploy/netns.py)."""
        self.folder, self.run_id, self.processes, self.prefix = Path(folder), run_id, tuple(processes), tuple(prefix)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.compose = self.folder / "process-compose.yaml"
        self.compose.write_text(yaml.safe_dump(doc or service_doc()))
        port = free_port()
        self.env = {**os.environ, **(SMALL_ENV if small else {}), **(env or {}), "EIGENHRL_RUN_ID": run_id,
                    "EIGENHRL_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}", "EIGENHRL_ZENOH_LISTEN": f"tcp/127.0.0.1:{port}",
                    "OMP_NUM_THREADS": "1",
                    # this checkout's code in every process, whatever the installed package points at
                    "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
        self.logs = self.folder / "runs" / run_id / "logs"
        self.runner: subprocess.Popen | None = None
        self._lines: list[str] = []

    # running ---------------------------------------------------------------------------
    def start(self) -> Deployment:
        self.runner = subprocess.Popen(
            [*self.prefix, sys.executable, "-m", "deploy", "up", "--engine", "builtin", "-f", str(self.compose),
             *self.processes],
            cwd=self.folder, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        threading.Thread(target=self._read, daemon=True).start()
        return self

    def _read(self) -> None:
        for line in self.runner.stdout:
            self._lines.append(line)

    def __enter__(self) -> Deployment:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self, timeout: float = 90) -> int | None:
        """SIGTERM to the runner (which stops every process), then SIGKILL to its group if it hangs."""
        if self.runner is None:
            return None
        if self.runner.poll() is None:
            self.runner.send_signal(signal.SIGTERM)
            try:
                self.runner.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.runner.pid, signal.SIGKILL)
                self.runner.wait()
        return self.runner.returncode

    # reading ---------------------------------------------------------------------------------
    def runner_text(self) -> str:
        """Everything the runner printed so far (its events, one JSON line each)."""
        return "".join(self._lines)

    def runner_events(self, event: str | None = None, process: str | None = None) -> list[dict]:
        import json

        out = []
        for line in list(self._lines):
            try:
                record = json.loads(line)
            except ValueError:
                continue
            if isinstance(record, dict) and (event is None or record.get("event") == event) \
                    and (process is None or record.get("process") == process):
                out.append(record)
        return out

    def events(self, log: str, event: str | None = None, after: float = 0.0) -> list[dict]:
        """The structured lines of ``runs/<run>/logs/<log>.log`` (of one ``event``, logged after ``after``)."""
        return [e for e in read_events(self.logs / f"{log}.log", event) if e.get("ts", 0) > after]

    def pid(self, process: str) -> int:
        started = self.runner_events("started", process)
        if not started:
            raise FaultTimeout(f"{process} was never started\n{self.tails()}")
        return started[-1]["pid"]

    def tails(self, lines: int = 6) -> str:
        parts = [f"--- runner\n{''.join(self._lines[-lines:])}"]
        for path in sorted(self.logs.glob("*.log")):
            parts.append(f"--- {path.name}\n" + "\n".join(path.read_text().splitlines()[-lines:]))
        return "\n".join(parts)

    def wait(self, what: str, found: Callable[[], object], timeout: float, poll: float = 0.25):
        """Poll ``found()`` until it returns something truthy (returned); FaultTimeout after ``timeout`` s."""
        end = time.monotonic() + timeout
        while True:
            value = found()
            if value:
                return value
            if self.runner.poll() is not None:
                raise FaultTimeout(f"the runner exited ({self.runner.returncode}) while waiting for {what}\n"
                                   f"{self.tails()}")
            if time.monotonic() > end:
                raise FaultTimeout(f"no {what} within {timeout} s\n{self.tails()}")
            time.sleep(poll)

    def next_event(self, log: str, event: str, after: float, timeout: float, n: int = 1,
                   where: Callable[[dict], bool] = lambda e: True) -> dict:
        """The ``n``-th ``event`` of ``log`` after ``after`` (that ``where`` accepts), waiting up to ``timeout``."""
        def found():
            hits = [e for e in self.events(log, event, after) if where(e)]
            return hits[n - 1] if len(hits) >= n else None
        return self.wait(f"{log} {event} #{n} after the fault", found, timeout)

    def restarted(self, process: str, after: float, timeout: float) -> dict:
        """The runner's ``started`` event of ``process`` after ``after``."""
        def found():
            return next((e for e in self.runner_events("started", process) if e["ts"] > after), None)
        return self.wait(f"a restart of {process}", found, timeout)

    def signal(self, process: str, sig: int) -> float:
        """Send ``sig`` to the process group the runner started for ``process``; returns when (unix s)."""
        os.killpg(self.pid(process), sig)
        return time.time()

    def training(self, updates: int = 3, timeout: float = 120) -> dict:
        """Wait until the learner has made ``updates`` updates (and the spectral worker has evaluated); the last."""
        self.wait("the spectral worker's first evaluation", lambda: self.events("spectral", "eval"), timeout)
        return self.next_event("learner", "update", 0.0, timeout, n=updates)


# checks ---------------------------------------------------------------------------------------
def applied_versions(dep: Deployment, actor: str) -> list[list[int]]:
    """The versions ``actor`` applied, one list per incarnation (a restart starts a new one)."""
    runs: list[list[int]] = []
    for e in dep.events(actor):
        if e["event"] == "ready":
            runs.append([])
        elif e["event"] == "applied" and runs:
            runs[-1].append(e["version"])
    return runs


def versions_rise(dep: Deployment) -> bool:
    """Every actor applied strictly rising versions within each incarnation, and none lower than before."""
    for actor in ACTORS:
        flat = [v for run in applied_versions(dep, actor) for v in run]
        if any(b < a for a, b in zip(flat, flat[1:])) or \
                any(b <= a for run in applied_versions(dep, actor) for a, b in zip(run, run[1:])):
            return False
    return True


def _last_update(dep: Deployment, before: float) -> dict:
    updates = [e for e in dep.events("learner", "update") if e["ts"] <= before]
    if not updates:
        raise FaultTimeout(f"the learner made no update before the fault\n{dep.tails()}")
    return updates[-1]


def _batch_complete(update: dict) -> float:
    """When ``update`` began, its batch complete: the update's ``ts`` less its own duration."""
    return update["ts"] - update.get("update_s", 0.0)


# the faults -----------------------------------------------------------------------------------
def _row(fault: str, t: float, back: float, recovered: float, updates_lost, chunks_lost, **facts) -> dict:
    """One row of the fault table: ``t`` the fault, ``back`` when the process was back (restarted, continued),
    ``recovered`` when the service did what the fault had stopped."""
    return {"fault": fault, "at": t, "recover_s": recovered - back, "from_fault_s": recovered - t,
            "restart_s": back - t, "updates_lost": updates_lost, "chunks_lost": chunks_lost, **facts}


def kill_learner(dep: Deployment, phase: int = 2, timeout: float = 90) -> dict:
    """Killed right after an update ``phase`` past a checkpoint, so that updates and versions are lost; recovered
    at its first update after the restart."""
    now = time.time()
    dep.wait(f"an update {phase} past a checkpoint", lambda: [
        e for e in dep.events("learner", "update", now) if e["updates"] % CHECKPOINT_EVERY == phase], timeout, 0.02)
    t = dep.signal("learner", signal.SIGKILL)
    before = _last_update(dep, t)
    restart = dep.restarted("learner", t, timeout)
    resumed = dep.next_event("learner", "resumed", t, timeout)
    ready = dep.next_event("learner", "ready", t, timeout)
    first = dep.next_event("learner", "update", t, timeout)
    settled = dep.next_event("learner", "update", t, timeout, n=3)
    reused = [e for e in dep.events("learner", "update", t) if e["version"] <= before["version"]]
    return _row("kill -9 learner", t, restart["ts"], first["ts"], before["updates"] - resumed["updates"],
                settled["missing_seq"] - resumed.get("missing_seq", 0),
                version_before=before["version"], updates_before=before["updates"],
                resumed_updates=resumed["updates"], resumed_version=resumed["version"],
                ready_s=ready["ts"] - restart["ts"], batch_ready_s=_batch_complete(first) - restart["ts"],
                first_update_s=first.get("update_s"),
                first_version_after=first["version"], reused_versions=len(reused))


def kill_router(dep: Deployment, timeout: float = 90) -> dict:
    """Recovered at the learner's first update after the restart; also waits for every process to be back: both
    actors applying weights, the spectral worker getting edges, four sessions on the router."""
    before = _last_update(dep, time.time())
    edges_before = sum(dep.events("spectral", "eval")[-1].get("by_actor", {}).values())
    t = dep.signal("router", signal.SIGKILL)
    back = dep.restarted("router", t, timeout)["ts"]
    first = dep.next_event("learner", "update", back, timeout)
    settled = dep.next_event("learner", "update", back, timeout, n=3)
    applied = [dep.next_event(a, "applied", back, timeout)["ts"] for a in ACTORS]
    spectral = dep.next_event("spectral", "eval", back, timeout,
                              where=lambda e: sum(e.get("by_actor", {}).values()) > edges_before)
    sessions = dep.next_event("router", "sessions", back, timeout, where=lambda e: e["connected"] >= 4)
    return _row("kill -9 router", t, back, first["ts"], 0 if first["updates"] > before["updates"] else None,
                settled["missing_seq"] - before["missing_seq"], actors_applied_s=max(applied) - back,
                spectral_edges_s=spectral["ts"] - back, sessions_s=sessions["ts"] - back,
                sessions_after=sessions["connected"])


def kill_spectral(dep: Deployment, timeout: float = 90) -> dict:
    """Recovered at its first evaluation after the restart (training again); "updates" are its iterations, and
    its input is a stream it keeps no count of (no chunks lost)."""
    evals = dep.events("spectral", "eval")
    untrained, before = evals[0], evals[-1]
    t = dep.signal("spectral", signal.SIGKILL)
    back = dep.restarted("spectral", t, timeout)["ts"]
    resumed = dep.next_event("spectral", "resumed", t, timeout)
    published = dep.next_event("spectral", "weights", t, timeout)
    after = dep.next_event("spectral", "eval", t, timeout)
    return _row("kill -9 spectral worker", t, back, after["ts"], before["iteration"] - resumed["iteration"], None,
                published_s=published["ts"] - back, iteration_before=before["iteration"],
                resumed_iteration=resumed["iteration"], score_untrained=untrained["mean_score"],
                score_before=before["mean_score"], score_resumed=resumed.get("last_score"),
                score_after=after["mean_score"],
                version_before=max(e["version"] for e in dep.events("spectral", "weights") if e["ts"] <= t),
                published_version=published["version"])


def kill_actor(dep: Deployment, actor: str = "actor-0", timeout: float = 90) -> dict:
    """Rejoined when its new incarnation applies the learner's weights (it acts again); ``token_s``: when the
    learner saw its liveliness token."""
    before = _last_update(dep, time.time())
    t = dep.signal(actor, signal.SIGKILL)
    back = dep.restarted(actor, t, timeout)["ts"]
    ready = dep.next_event(actor, "ready", t, timeout)
    applied = dep.next_event(actor, "applied", t, timeout)
    joined = dep.next_event("learner", "actor_joined", t, timeout, where=lambda e: e["actor"] == actor)
    settled = dep.next_event("learner", "update", applied["ts"], timeout, n=2)
    return _row(f"kill -9 {actor}", t, back, applied["ts"], 0, settled["missing_seq"] - before["missing_seq"],
                token_s=joined["ts"] - back, ready_s=ready["ts"] - back)


def stop_learner(dep: Deployment, seconds: float = 30, timeout: float = 90) -> dict:
    """SIGSTOP, ``seconds``, SIGCONT; recovered at the first update after SIGCONT."""
    before = _last_update(dep, time.time())
    pid = dep.pid("learner")
    t = dep.signal("learner", signal.SIGSTOP)
    time.sleep(seconds)
    back = dep.signal("learner", signal.SIGCONT)
    first = dep.next_event("learner", "update", back, timeout)
    settled = dep.next_event("learner", "update", back, timeout, n=3)
    return _row(f"SIGSTOP learner {seconds:g} s", t, back, first["ts"],
                0 if first["updates"] > before["updates"] else None, settled["missing_seq"] - before["missing_seq"],
                restarted=dep.pid("learner") != pid,
                actors_applied_after=all(dep.events(a, "applied", back) for a in ACTORS))


# hostile input ------------------------------------------------------------------------------
# the names each topic's malformed frames go under: a foreign one and a real process' (weights: the model)
FUZZ_NAMES = {"traj": ("fuzz", "actor-0"), "edges": ("fuzz", "actor-1"), "weights": ("policy",),
              "metrics": ("fuzz", "learner"), "heartbeat": ("fuzz", "actor-0")}
TOPICS = tuple(FUZZ_NAMES)


def fuzz(dep: Deployment, topic: str, count: int, seed: int = 0, timeout: float = 600) -> dict:
    """Put ``count`` malformed frames on ``topic`` from ``python -m plumbing.probe --fuzz``, a Zenoh client that is
    no eigenhrl process, split between the topic's FUZZ_NAMES; returns what it sent."""
    import json

    names = FUZZ_NAMES[topic]
    sent, kinds, seconds = 0, {}, 0.0
    for i, name in enumerate(names):
        n = count // len(names) + (i < count % len(names))
        out = subprocess.run([sys.executable, "-m", "plumbing.probe", name, "--fuzz", topic, "--count", str(n),
                              "--seed", str(seed + i)], cwd=dep.folder, env=dep.env, capture_output=True, text=True,
                             timeout=timeout)
        if out.returncode != 0:
            raise FaultTimeout(f"the fuzzer failed ({out.returncode}): {out.stderr[-2000:]}")
        report = json.loads(out.stdout.strip().splitlines()[-1])
        sent += report["sent"]
        seconds += report["seconds"]
        for k, v in report["kinds"].items():
            kinds[k] = kinds.get(k, 0) + v
    return {"sent": sent, "kinds": kinds, "seconds": seconds}


def fuzz_counts(dep: Deployment) -> dict[str, dict]:
    """After the deployment stopped: what each topic's consumers counted (their last ``stopped`` events)."""
    def last(log: str) -> dict:
        stopped = dep.events(log, "stopped")
        if not stopped:
            raise FaultTimeout(f"{log} logged no stopped event\n{dep.tails()}")
        return stopped[-1]

    def refused(e: dict, prefix: str = "") -> dict:
        by = {k[len(prefix) + len("malformed."):]: v for k, v in e.items() if k.startswith(prefix + "malformed.")}
        return {"counted": e.get(prefix + "dropped_malformed", 0) + e.get(prefix + "dropped_wrong_source", 0),
                "by_reason": by, "received": e.get(prefix + "received", 0)}

    learner, spectral, router = last("learner"), last("spectral"), last("router")
    actors = {a: refused(last(a), "weights_") for a in ACTORS}
    return {
        "traj": {**refused(learner), "missing_seq": learner.get("missing_seq", 0),
                 "queue_full": learner.get("dropped_queue_full", 0), "trained": learner.get("trained", 0)},
        "edges": {**refused(spectral), "queue_full": spectral.get("dropped_queue_full", 0),
                  "accepted": spectral.get("accepted", 0)},
        "weights": {"counted": min(a["counted"] for a in actors.values()), "by_actor": actors,
                    "applied": {a: last(a).get("weights_applied", 0) for a in ACTORS}},
        "metrics": refused(router, "metrics."), "heartbeat": refused(router, "heartbeat."),
    }


def chunk_accounts(dep: Deployment) -> dict[str, int]:
    """After the deployment stopped: the chunks the actors sent (every incarnation that stopped) against what
    the learner's last incarnation received, trained on and dropped (by reason), and the sequence gaps."""
    learner = dep.events("learner", "stopped")
    if not learner:
        raise FaultTimeout(f"the learner logged no stopped event\n{dep.tails()}")
    last = learner[-1]
    sent = sum(e.get("chunks_sent", 0) for a in ACTORS for e in dep.events(a, "stopped"))
    dropped = {k: v for k, v in last.items() if k.startswith("dropped_") and isinstance(v, int)}
    received, trained = last.get("received", 0), last.get("trained", 0)
    return {"sent": sent, "received": received, "trained": trained, **dropped,
            "missing_seq": last.get("missing_seq", 0), "unaccounted": received - trained - sum(dropped.values()),
            "not_received": sent - received}


def crashes(dep: Deployment) -> list[dict]:
    """The runner's ``exited`` events of processes that failed before the shutdown began (none in a healthy run)."""
    stopping = next((e["ts"] for e in dep.runner_events("stopped")), float("inf"))
    return [e for e in dep.runner_events("exited") if e["ts"] < stopping and e["exit_code"] != 0]


FAULTS = {"actor": kill_actor, "learner": kill_learner, "router": kill_router, "spectral": kill_spectral,
          "stop": stop_learner}
