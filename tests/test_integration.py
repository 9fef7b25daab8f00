"""The whole topology on one host: router, learner and two actors from the deploy file."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from plumbing.flags import env_name
from plumbing.runtime import free_port
from plumbing.recordings import read_images, read_scalars, read_texts, read_views
from tests.conftest import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.timeout(420)]

UPDATES = 8
# the run's world and the learner's settings: the service's environment, and the in-process trainer's config
SMALL_RUN = {"size": 8, "obs": "coords", "max_steps": 60, "batch_steps": 1024, "eval_every": 4, "eval_episodes": 64,
             "max_kl": 0.05}
ACTOR_ENVS = 8  # each of the two actors' (64-step chunks: 2 x 8 x 64 = one 1,024-step batch)
# learned: 8 updates of this small room take the learner a few seconds, about what the spectral worker needs
# from the actors' first edges to weights that score 0.3; more updates, so that the learner meets those
LEARNED_UPDATES = 20
SPECTRAL_ITERATIONS = 100
# the worker's own settings: a small network, and its EVAL_EVERY apart from the learner's
SPECTRAL_ENV = ["EIGENHRL_SPECTRAL_K=4", "EIGENHRL_SPECTRAL_HIDDEN=64 64", "EIGENHRL_SPECTRAL_STATE_BATCH=256",
                "EIGENHRL_SPECTRAL_EDGE_BATCH=256", "EIGENHRL_SPECTRAL_EVAL_EVERY=20",
                "EIGENHRL_SPECTRAL_PUBLISH_EVERY=10", "EIGENHRL_SPECTRAL_CHECKPOINT_EVERY=50",
                "EIGENHRL_SPECTRAL_METRICS_EVERY=0.5", f"EIGENHRL_SPECTRAL_TOTAL_ITERATIONS={SPECTRAL_ITERATIONS}"]


def _events(path: Path) -> list[dict]:
    out = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out


def _tails(logs: Path) -> str:
    return "\n".join(f"--- {p.name}\n" + "\n".join(p.read_text().splitlines()[-8:]) for p in sorted(logs.glob("*.log")))


def _leftovers(run_id: str) -> list[int]:
    """PIDs of live processes whose environment carries this run id."""
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit() and int(proc.name) != os.getpid():
            try:
                if f"EIGENHRL_RUN_ID={run_id}".encode() in (proc / "environ").read_bytes().split(b"\0"):
                    found.append(int(proc.name))
            except OSError:
                continue
    return found


def _same_as_in_process(checkpoint: Path, mode: str, n_updates: int, threads: int, evals: list[dict]) -> None:
    """The service learned what the in-process trainer with as many actors learns: same weights, same curve."""
    import torch

    from learner.config import TrainConfig
    from learner.trainer import Trainer

    cfg = TrainConfig(**SMALL_RUN, mode=mode, num_envs=2 * ACTOR_ENVS, actors=2, threads=threads, seed=0)
    trainer = Trainer(cfg)
    trainer.start()
    for _ in range(n_updates):
        trainer.after_update(trainer.train_update())
    served = torch.load(checkpoint, weights_only=False)["trainer"]
    assert served["updates"] == trainer.updates == n_updates
    mine = trainer.model.state_dict()
    differ = [k for k, v in served["model"].items() if not torch.equal(v, mine[k])]
    assert not differ, f"the service's weights differ from the in-process trainer's in {differ}"
    assert [r["success_rate"] for r in trainer.curve] == [e["success_rate"] for e in evals]
    assert [r["mean_steps"] for r in trainer.curve] == [e["mean_steps"] for e in evals]


# learned: stochastic, with the eigenoptions of the live spectral worker's first non-constant function,
# opened once its own evaluation scores 0.3 (reached within the worker's first evaluations here)
LEARNED_ENV = {"EIGENHRL_LEARNER_EIGENOPTIONS": "learned", "EIGENHRL_LEARNER_EIGENFUNCTIONS": "1",
               "EIGENHRL_LEARNER_EIGEN_SCORE": "0.3",
               # the worker at the learner's priority: at its default niceness it yields to any busy process,
               # and this case is about the learner meeting its weights, not about who goes first
               "EIGENHRL_SPECTRAL_NICE": "0"}


@pytest.mark.parametrize("case", ["deterministic", "stochastic", "learned"])
def test_full_topology_trains_and_shuts_down_cleanly(tmp_path, case):
    n_updates = LEARNED_UPDATES if case == "learned" else UPDATES
    mode = "deterministic" if case == "deterministic" else "stochastic"
    deploy = yaml.safe_load((ROOT / "deploy" / "process-compose.yaml").read_text())
    learner_env = deploy["processes"]["learner"]["environment"]
    deploy["processes"]["learner"]["environment"] = [e for e in learner_env
                                                     if "EXIT_WHEN_DONE" not in e and "TARGET" not in e]
    deploy["processes"]["spectral"]["environment"] = SPECTRAL_ENV
    compose = tmp_path / "process-compose.yaml"
    compose.write_text(yaml.safe_dump(deploy))
    run_id, port = f"itest-{case}-{os.getpid()}", free_port()  # unique: another run may share the host
    env = {**os.environ, "EIGENHRL_RUN_ID": run_id,
           "EIGENHRL_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}", "EIGENHRL_ZENOH_LISTEN": f"tcp/127.0.0.1:{port}",
           **{env_name("learner", k): str(v) for k, v in {**SMALL_RUN, "mode": mode}.items()},
           "EIGENHRL_LEARNER_TOTAL_UPDATES": str(n_updates),
           "EIGENHRL_ACTOR_NUM_ENVS": str(ACTOR_ENVS), "EIGENHRL_ACTOR_CHUNK_STEPS": "64",
           "EIGENHRL_ACTOR_METRICS_EVERY": "0.5",
           **(LEARNED_ENV if case == "learned" else {})}
    runner = subprocess.Popen([sys.executable, "-m", "deploy", "up", "-f", str(compose)], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    logs = tmp_path / "runs" / run_id / "logs"
    try:
        deadline = time.monotonic() + 300
        while not all(any(e["event"] == "finished" for e in _events(logs / f"{name}.log"))
                      for name in ("learner", "spectral")):
            if runner.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"the learner did not finish {n_updates} updates or the spectral worker "
                            f"{SPECTRAL_ITERATIONS} iterations (runner exit {runner.poll()}); "
                            f"stalled here:\n{_tails(logs)}")
            time.sleep(0.5)
        runner.send_signal(signal.SIGTERM)
        runner.wait(90)
    finally:
        if runner.poll() is None:
            os.killpg(runner.pid, signal.SIGKILL)
            runner.wait()
    runner_log = runner.stdout.read()
    assert runner.returncode == 0, runner_log[-3000:]

    learner = _events(logs / "learner.log")
    actors = {name: _events(logs / f"actor-{i}.log") for i, name in enumerate(["actor-0", "actor-1"])}

    # the learner saw both actors join through their liveliness tokens
    joined = {e["actor"] for e in learner if e["event"] == "actor_joined"}
    assert joined == {"actor-0", "actor-1"}

    # weight versions advance, and both actors applied every one of them
    published = [e["version"] for e in learner if e["event"] == "weights"]
    assert published == list(range(n_updates + 1))
    for name, events in actors.items():
        applied = [e["version"] for e in events if e["event"] == "applied"]
        assert applied == sorted(applied) and set(range(1, n_updates + 1)) <= set(applied), (name, applied)

    # every chunk trained on carried the version current at that update (max lag 0)
    updates = [e for e in learner if e["event"] == "update"]
    assert [u["version"] for u in updates] == list(range(1, n_updates + 1))
    assert all(u["versions_used"] == [u["version"] - 1] for u in updates)

    # every chunk sent is received, and every received chunk is trained on or dropped with a reason
    stopped = [e for e in learner if e["event"] == "stopped"][-1]
    sent = sum([e for e in ev if e["event"] == "stopped"][-1]["chunks_sent"] for ev in actors.values())
    assert stopped["received"] == sent
    accounted = stopped.get("trained", 0) + sum(v for k, v in stopped.items() if k.startswith("dropped_"))
    assert accounted == stopped["received"]
    assert stopped.get("missing_seq", 0) == 0 and stopped.get("dropped_malformed", 0) == 0

    # the policy got better (in the one fixed room of deterministic mode; a stochastic room needs far more
    # than these few updates, and its learning is measured by bench/service_to_target.py)
    evals = [e for e in learner if e["event"] == "eval"]
    assert evals[0]["version"] == 0 and evals[-1]["version"] == n_updates
    if mode == "deterministic":
        assert evals[-1]["mean_steps"] < 0.7 * evals[0]["mean_steps"]
        assert evals[-1]["success_rate"] >= evals[0]["success_rate"]

    if case != "learned":  # the live φ arrives when it arrives: only the other cases are reproducible
        threads = [e for e in learner if e["event"] == "ready"][-1]["threads"]
        _same_as_in_process(tmp_path / "runs" / run_id / "learner" / "checkpoint.pt", mode, n_updates, threads, evals)

    # the Rerun recordings on disk hold the learner's and both actors' series
    run_dir = tmp_path / "runs" / run_id
    series = read_scalars(run_dir / "learner.rrd")
    assert len(series["learner/mi"]) == n_updates and "learner/success_rate" in series
    assert [u for u, _ in series["learner/value_loss"]] == list(range(1, n_updates + 1))
    for name in actors:
        s = read_scalars(run_dir / f"{name}.rrd")
        assert len(s[f"actors/{name}/env_steps_per_s"]) >= 2 and f"actors/{name}/chunks_sent" in s
        # the JSON events, as text logs (rows on other timelines land in other chunks: compared unordered)
        texts = read_texts(run_dir / f"{name}.rrd")[f"actors/{name}/events"]
        assert sorted(t for _, t in texts) == sorted(json.dumps(e, separators=(",", ":")) for e in actors[name])
    # pictures at every evaluation: the option map for 4 goals; the episode strip at the first (every 5th)
    images = read_images(run_dir / "learner.rrd")
    maps = images["learner/images/option_map"]
    assert [u for u, _ in maps] == [e["version"] for e in learner if e["event"] == "eval"]
    assert all(m.shape == (8, 4 * 8 + 3, 3) for _, m in maps)
    # the episode strip every 5th evaluation (the learner's --episode-every), the untrained one first
    assert [u for u, _ in images["learner/images/episode"]] == [e["version"] for e in evals][::5]
    assert {v["origin"] for v in read_views(run_dir / "learner.rrd")} >= {
        "learner/learning/success", "health/env_steps_per_s", "spectral/images/eigenfunctions"}
    assert sorted(e["event"] for e in learner) == sorted(
        json.loads(t)["event"] for _, t in read_texts(run_dir / "learner.rrd")["learner/events"])

    # the spectral worker learned from both actors' edges and its score against the exact spectrum rose
    spectral = _events(logs / "spectral.log")
    done = [e for e in spectral if e["event"] == "stopped"][-1]
    assert done["signal"] == "SIGTERM" and done["dropped_malformed"] == 0 and done["iterations"] == SPECTRAL_ITERATIONS
    for name, events in actors.items():
        assert 0 < done["by_actor"].get(name, 0) <= [e for e in events if e["event"] == "stopped"][-1]["edges_sent"]
    evals = [e for e in spectral if e["event"] == "eval"]
    assert evals[0]["iteration"] == 0 and evals[-1]["iteration"] == SPECTRAL_ITERATIONS
    assert evals[-1]["mean_score"] > evals[0]["mean_score"], [e["mean_score"] for e in evals]
    # more than the constant: in stochastic mode the graph of full states (goal included) split into one
    # room per goal and the worker learned only per-goal constants; on the agent's own states it is one room
    assert sum(v > 0.5 for v in evals[-1]["per_vector"][1:]) >= 1, evals[-1]
    assert done["states"] <= 33  # the size-8 room's free cells: the graph is over agent cells in every mode
    versions = [e["version"] for e in spectral if e["event"] == "weights"]
    assert versions == list(range(10, SPECTRAL_ITERATIONS + 1, 10))
    assert len(read_scalars(run_dir / "spectral.rrd", "iteration")["spectral/mean_score"]) == len(evals)
    # the eigenfunctions' heatmaps at every evaluation: exact (row 1) above learned (row 2), k - 1 = 3 columns
    heatmaps = read_images(run_dir / "spectral.rrd", "iteration")["spectral/images/eigenfunctions"]
    assert [i for i, _ in heatmaps] == [e["iteration"] for e in evals]
    assert all(h.shape == (2 * 8 + 1, 3 * 9 - 1, 3) for _, h in heatmaps)
    assert np.array_equal(heatmaps[0][1][:8], heatmaps[-1][1][:8])  # the exact row does not change

    if case == "learned":  # the learner opened the eigenoptions on a published φ, and trained with it after
        opened = [e for e in learner if e["event"] == "eigenoptions_open"]
        assert opened and opened[0]["phi_version"] in versions and opened[0]["score"] >= 0.3, opened
        with_phi = [u["phi_version"] for u in updates if u["phi_version"] is not None]
        assert with_phi and with_phi == sorted(with_phi) and set(with_phi) <= set(versions), with_phi
        assert updates[-1]["phi_version"] is not None

    # nothing is left running
    assert _leftovers(run_id) == []
