"""Actors on another host: env-steps/s the learner consumes and weight-broadcast latency, against one host.

Two network namespaces joined by a veth pair (deploy/netns.py) stand for two
hosts: the learner host (deploy/learner-host.yaml: the hub router and the
learner) and the actor host (deploy/actor-host.yaml: a router that joins the
hub over TLS, and the actors). The baseline, measured in the same run, is
the same processes on one host: the secured profile
(deploy/process-compose.secured.yaml, router, learner and actors on
loopback; credentials and access rules as across hosts, no TLS). The
spectral worker is left out of both (it would take a core the comparison
does not need).

The training is the main job's (n=16 stochastic onehot, TRHPO k=4,
4096-step batches, one chunk per actor per version: the actors share 128
envs x 32 steps), without evaluations. A run counts the learner's updates
after ``--warmup``: env steps per second between the first and the last of
``--updates`` updates. Weight latency: a client on the actor host's router
(``--watch``) notes when each weights frame arrives, against the send time
the learner attaches to it (protocol/stamps.py); both hosts share one
clock.

Latency is added with ``tc netem`` where the kernel has it; where it has
not, by a relay in the learner's namespace (``--relay``) that holds every
byte for half the round trip each way, through which the actor host's
router joins the hub. ``--rtts`` are the round trips added (0: the direct
link). ``--scale`` runs 1, 2, 4, 8 actors across the hosts (direct link),
the 128 envs shared between them, with the learner's update time beside
each (its ceiling: batch steps / seconds per update).

    python -m bench.multihost [--updates 20] [--warmup 3] [--rtts 0,5,50] [--scale 1,2,4,8]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from bench.report import target, write
from deploy import netns
from deploy.faults import Deployment, service_doc

ROOT = Path(__file__).resolve().parents[1]
SECURED, LEARNER_HOST, ACTOR_HOST = (ROOT / "deploy" / f"{n}.yaml" for n in
                                     ("process-compose.secured", "learner-host", "actor-host"))
ENVS, CHUNK_STEPS, BATCH = 128, 32, 4096
TRAINING = {"EIGENHRL_SIZE": "16", "EIGENHRL_MODE": "stochastic", "EIGENHRL_OBS": "onehot",
            "EIGENHRL_MAX_STEPS": "1770", "EIGENHRL_LEARNER_BATCH_STEPS": str(BATCH),
            "EIGENHRL_LEARNER_EVAL_EVERY": "1000000", "EIGENHRL_LEARNER_CHECKPOINT_EVERY": "1000000",
            "EIGENHRL_ACTOR_CHUNK_STEPS": str(CHUNK_STEPS), "OMP_NUM_THREADS": "1", "EIGENHRL_LEARNER_THREADS": "1"}
HUB_PORT, RELAY_PORT = 7448, 7449


# what runs inside the namespaces ---------------------------------------------------------------
def watch(connect: str, credentials: str, run_id: str) -> None:
    """Print one JSON line per weights frame that arrives: version, send time, arrival (until killed)."""
    from protocol import Weights, decode
    from protocol.keys import Keys
    from protocol.session import ZenohSettings
    from protocol.stamps import sent_at

    session = ZenohSettings(connect=(connect,), credentials=credentials).open()
    lock = threading.Lock()

    def arrived(sample) -> None:  # a print is what the callback hands off; the bench reads the lines
        got = time.time()
        version = decode(sample.payload.to_bytes(), expect=Weights).version
        with lock:
            print(json.dumps({"version": version, "sent": sent_at(sample.attachment), "got": got}), flush=True)
    sub = session.declare_subscriber(Keys(run_id).weights(), arrived)
    print(json.dumps({"event": "watching"}), flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        session.close()


def relay(listen: str, to: str, delay_s: float) -> None:
    """Forward TCP connections from ``listen`` to ``to`` (host:port), holding every byte ``delay_s`` each way."""
    async def pump(reader, writer):
        loop, held = asyncio.get_running_loop(), asyncio.Queue()

        async def release():
            while (item := await held.get())[1]:
                wait = item[0] + delay_s - loop.time()
                if wait > 0:
                    await asyncio.sleep(wait)
                writer.write(item[1])
                await writer.drain()
            writer.close()
        out = asyncio.create_task(release())
        while data := await reader.read(1 << 16):
            held.put_nowait((loop.time(), data))
        held.put_nowait((0.0, b""))
        await out

    async def handle(reader, writer):
        host, port = to.rsplit(":", 1)
        try:
            up_reader, up_writer = await asyncio.open_connection(host, int(port))
        except OSError:
            writer.close()
            return
        await asyncio.gather(pump(reader, up_writer), pump(up_reader, writer), return_exceptions=True)

    async def serve():
        host, port = listen.rsplit(":", 1)
        server = await asyncio.start_server(handle, host, int(port))
        print(json.dumps({"event": "relaying", "listen": listen, "to": to, "delay_s": delay_s}), flush=True)
        async with server:
            await server.serve_forever()
    asyncio.run(serve())


# one measured run ------------------------------------------------------------------------------
class Watcher:
    """``--watch`` in a subprocess (under ``prefix``: a namespace), its lines collected."""

    def __init__(self, prefix: list[str], dep: Deployment):
        secrets = dep.folder / "runs" / dep.run_id / "secrets"
        self.popen = subprocess.Popen(
            [*prefix, sys.executable, "-m", "bench.multihost", "--watch", dep.env["EIGENHRL_ZENOH_CONNECT"],
             "--credentials", str(secrets / "actor.json"), "--run-id", dep.run_id],
            cwd=ROOT, env=dep.env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self.lines: list[dict] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.popen.stdout:
            self.lines.append(json.loads(line))

    def stop(self) -> None:
        self.popen.terminate()
        try:
            self.popen.wait(10)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()


def _env(actors: int, extra: dict | None = None) -> dict:
    return {**TRAINING, "EIGENHRL_ACTOR_NUM_ENVS": str(ENVS // actors), **(extra or {})}


def _with_actors(doc: dict, actors: int) -> dict:
    doc["processes"]["actor"]["replicas"] = actors
    return doc


def figures_of(learner: Deployment, actor: Deployment, watcher: Watcher, actors: int, warmup: int,
               updates: int) -> dict:
    """Wait for ``warmup + updates`` updates, stop the actors, and read the run's figures."""
    last = learner.next_event("learner", "update", 0.0, 900, n=warmup + updates)
    ups = [u for u in learner.events("learner", "update") if warmup <= u["updates"] <= last["updates"]]
    watcher.stop()
    actor.stop()  # on one host, the whole service: its learner's figures are in already
    logs = [f"actor-{i}" if actors > 1 else "actor" for i in range(actors)]  # one replica: the process' name
    stopped = [actor.wait(f"{log} stopped", lambda log=log: actor.events(log, "stopped"), 60)[-1] for log in logs]
    window = {u["version"] for u in ups}
    lat = [1000 * (w["got"] - w["sent"]) for w in watcher.lines
           if w.get("version") in window and w.get("sent") is not None]
    steps = sum(a["steps_sent"] for a in stopped)
    wire = sum(a.get("traj_bytes", 0) + a.get("edges_bytes", 0) for a in stopped)
    weights = learner.events("learner", "weights")
    return {"steps_per_s": (ups[-1]["env_steps"] - ups[0]["env_steps"]) / (ups[-1]["ts"] - ups[0]["ts"]),
            "update_s": float(np.median([u["update_s"] for u in ups])),
            "weight_ms_p50": float(np.percentile(lat, 50)) if lat else float("nan"),
            "weight_ms_p99": float(np.percentile(lat, 99)) if lat else float("nan"),
            "weights_seen": len(lat), "bytes_per_step": wire / steps if steps else float("nan"),
            "traj_bytes_per_step": sum(a.get("traj_bytes", 0) for a in stopped) / steps if steps else float("nan"),
            "weights_bytes": weights[-1]["bytes"] if weights else 0,
            # what one actor (one core) produces while it acts, and how long it waited for weights
            "actor_steps_per_acting_s": steps / sum(a["acting_s"] for a in stopped),
            "actor_waiting_share": sum(a["waiting_s"] for a in stopped) / sum(
                a["acting_s"] + a["publish_s"] + a["waiting_s"] for a in stopped)}


def one_host(folder: Path, actors: int, warmup: int, updates: int) -> dict:
    doc = _with_actors(service_doc(SECURED), actors)
    with Deployment(folder, _env(actors), doc, f"one-{actors}", processes=("actor",)) as dep:
        dep.wait("the learner", lambda: dep.runner_events("healthy", "learner"), 180)
        watcher = Watcher([], dep)
        try:
            return figures_of(dep, dep, watcher, actors, warmup, updates)
        finally:
            watcher.stop()


def across(hosts: netns.TwoHosts, folder: Path, actors: int, rtt_ms: float, netem: bool, warmup: int,
           updates: int) -> dict:
    run_id = f"mesh-{actors}-{int(rtt_ms)}"
    hub = f"tls/{hosts.learner_address}:{HUB_PORT}"
    joined = hub if rtt_ms == 0 or netem else f"tls/{hosts.learner_address}:{RELAY_PORT}"
    learner = Deployment(folder / "learner", _env(actors, {"EIGENHRL_HUB_ENDPOINT": hub}),
                         service_doc(LEARNER_HOST), run_id, processes=("learner",),
                         prefix=tuple(hosts.command(hosts.learner, [])))
    actor = Deployment(folder / "actor", _env(actors, {"EIGENHRL_HUB_ENDPOINT": joined, "EIGENHRL_HOST_ID": "b"}),
                       _with_actors(yaml.safe_load(ACTOR_HOST.read_text()), actors), run_id,
                       prefix=tuple(hosts.command(hosts.actor, [])))
    relay_proc = None
    if netem:
        hosts.delay(rtt_ms)
    elif rtt_ms:
        relay_proc = subprocess.Popen(hosts.command(hosts.learner, [
            sys.executable, "-m", "bench.multihost", "--relay", f"{hosts.learner_address}:{RELAY_PORT}",
            f"{hosts.learner_address}:{HUB_PORT}", "--delay-ms", str(rtt_ms / 2)]), cwd=ROOT,
            stdout=subprocess.DEVNULL, env=learner.env)
    try:
        with learner:
            secrets = learner.folder / "runs" / run_id / "secrets"
            learner.wait("the hub", lambda: learner.runner_events("healthy", "router"), 120)
            shutil.copytree(secrets, actor.folder / "runs" / run_id / "secrets")
            with actor:
                learner.wait("the learner", lambda: learner.runner_events("healthy", "learner"), 180)
                actor.wait("the actor host's router", lambda: actor.runner_events("healthy", "router"), 180)
                watcher = Watcher(hosts.command(hosts.actor, []), actor)
                try:
                    return figures_of(learner, actor, watcher, actors, warmup, updates)
                finally:
                    watcher.stop()
    finally:
        if relay_proc is not None:
            relay_proc.terminate()
            relay_proc.wait(10)
        if netem:
            hosts.delay(0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.multihost", description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=20, help="updates measured per run, after the warm-up")
    p.add_argument("--warmup", type=int, default=3, help="updates not counted at the start of each run")
    p.add_argument("--rtts", default="0,5,50", help="round trips added between the hosts, ms")
    p.add_argument("--scale", default="1,2,4,8", help="actor counts across the hosts ('' for none)")
    p.add_argument("--watch", metavar="ENDPOINT", help=argparse.SUPPRESS)  # what runs inside a namespace
    p.add_argument("--credentials", help=argparse.SUPPRESS)
    p.add_argument("--run-id", help=argparse.SUPPRESS)
    p.add_argument("--relay", nargs=2, metavar=("LISTEN", "TO"), help=argparse.SUPPRESS)
    p.add_argument("--delay-ms", type=float, default=0.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.watch:
        watch(args.watch, args.credentials, args.run_id)
        return 0
    if args.relay:
        relay(*args.relay, args.delay_ms / 1000)
        return 0
    lacking = netns.missing()
    if lacking:
        print(f"error: bench.multihost needs {lacking}", file=sys.stderr)
        return 2
    # SIGTERM unwinds like an error, so that the namespaces and every service in them are cleaned up
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    rtts = [float(r) for r in args.rtts.split(",") if r.strip()]
    scale = [int(n) for n in args.scale.split(",") if n.strip()]
    no_netem = netns.netem_missing()
    print(f"latency by {'a user-space relay (no ' + no_netem + ')' if no_netem else 'tc netem'}; "
          f"load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    runs: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp, netns.TwoHosts() as hosts:
        runs["one_host"] = one_host(Path(tmp) / "one", 2, args.warmup, args.updates)
        print(f"one host: {runs['one_host']['steps_per_s']:,.0f} env-steps/s", flush=True)
        for rtt in rtts:
            key = f"rtt{rtt:g}"
            runs[key] = across(hosts, Path(tmp) / key, 2, rtt, no_netem is None, args.warmup, args.updates)
            print(f"across, +{rtt:g} ms RTT: {runs[key]['steps_per_s']:,.0f} env-steps/s", flush=True)
        for n in scale:
            key = f"actors{n}"
            if n == 2 and "rtt0" in runs:
                runs[key] = runs["rtt0"]
                continue
            runs[key] = across(hosts, Path(tmp) / key, n, 0, False, args.warmup, args.updates)
            print(f"across, {n} actors: {runs[key]['steps_per_s']:,.0f} env-steps/s", flush=True)
    base = runs["one_host"]["steps_per_s"]
    figures, targets, rows = {"load_average_end": os.getloadavg()[0], "netem": float(no_netem is None)}, [], []
    for key, r in runs.items():
        figures.update({f"{key}.{k}": v for k, v in r.items()})
        figures[f"{key}.over_one_host"] = r["steps_per_s"] / base
        figures[f"{key}.update_ceiling_steps_per_s"] = BATCH / r["update_s"]
        rows.append([key, r["steps_per_s"], r["steps_per_s"] / base, BATCH / r["update_s"], r["weight_ms_p50"],
                     r["weight_ms_p99"], r["bytes_per_step"]])
    if "rtt5" in runs:
        targets.append(target("rtt5.over_one_host", ">=", 0.9))
    for rtt in rtts:
        targets.append(target(f"rtt{rtt:g}.weight_ms_p99", "<", 2 * rtt + 20))
    print(f"{args.updates} updates of {BATCH} steps each run (n=16 stochastic onehot TRHPO k=4), "
          f"{ENVS} envs x {CHUNK_STEPS} steps shared by the actors")
    write("multihost", figures, targets, rows, ["run", "env-steps/s", "x one host", "update ceiling",
                                                "weights p50 ms", "p99 ms", "bytes/step"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
