"""The spectral worker: its input handling in process, then the process itself behind a router."""

import json
import queue
import threading

import numpy as np
import pytest
import torch
import zenoh

from actors.fourrooms import FourRoomsVectorEnv, RoomConfig, make_layout
from nets.spectral import build_spectral
from plumbing.runtime import EventLog, StopSignal
from plumbing.telemetry import Telemetry
from protocol import StateEdges, Weights, decode, encode
from protocol.keys import Keys
from protocol.models import load_weights, to_weights
from protocol.session import ZenohSettings
from spectral_worker.exact_eval import ExactEvaluation
from spectral_worker.service import SpectralService, build_parser, main
from spectral_worker.spectrum import exact_spectrum, score
from tests.conftest import run_python
from tests.factories import Lines
from tests.procs import Proc

pytestmark = pytest.mark.timeout(180)

ROOM = make_layout("thesis", 8)
SMALL = ["--size", "8", "--mode", "deterministic", "--obs", "coords", "--k", "4", "--hidden", "64", "64",
         "--state-batch", "256", "--edge-batch", "256", "--min-states", str(ROOM.num_free), "--rerun", "off"]


def walk(num_envs=16, steps=64, seed=0, actor="walker-0", **world):
    """StateEdges of a uniform random walk (default: in the size-8 deterministic room), built as an actor
    builds them: edges between the agent's cells (a finished episode's last cell from the info), in the
    agent's goal-free view, distinct within each message."""
    env = FourRoomsVectorEnv(num_envs=num_envs, **{"size": 8, "mode": "deterministic", "obs": "coords", **world})
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    seq = 0
    while True:
        parts = []
        for _ in range(steps):
            a0 = env.agent
            _, _, _, _, info = env.step(rng.integers(4, size=num_envs))
            a1 = env.agent
            if "final_agent" in info:
                done = info["_final_agent"]
                a1[done] = info["final_agent"][done]
            parts.append((a0, a1))
        h0, h1, o0, o1 = env.agent_edges(*(np.concatenate(p) for p in zip(*parts)))
        yield StateEdges(actor_id=actor, seq=seq, hash_s=h0, hash_next=h1, obs=o0, next_obs=o1)
        seq += 1


def service(tmp_path, *extra, flags=SMALL):
    args = build_parser().parse_args(flags + ["--run-dir", str(tmp_path), "--nice", "0", *extra])  # not this process
    svc = SpectralService(args, EventLog("spectral", Lines()), StopSignal())
    svc.tele = Telemetry("t", "spectral", "spectral", "off")
    svc.weights_pub = type("NoPub", (), {"put": lambda *a: None})()
    return svc


def test_flags_come_from_the_config_and_the_environment(monkeypatch):
    monkeypatch.setenv("EIGENHRL_SPECTRAL_K", "5")
    monkeypatch.setenv("EIGENHRL_SPECTRAL_HIDDEN", "32 16")
    args = build_parser().parse_args([])
    assert args.k == 5 and args.hidden == [32, 16] and args.threads == 1 and args.method == "thesis"
    monkeypatch.setenv("EIGENHRL_SPECTRAL_METHOD", "annealing")
    with pytest.raises(SystemExit):
        build_parser()


def test_bad_settings_are_named(capsys, tmp_path):
    assert main(["--min-states", "0", "--rerun", "off", "--run-dir", str(tmp_path)]) == 2
    assert "--min-states" in capsys.readouterr().err
    assert main(["--k", "1", "--rerun", "off", "--run-dir", str(tmp_path)]) == 2
    assert "k=1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    out = capsys.readouterr().out
    assert exit_.value.code == 0 and "--publish-every" in out and "EIGENHRL_" in out


def test_input_is_decoded_strictly_and_counted(tmp_path):
    svc = service(tmp_path)
    svc.receive(b"not a frame")
    # full states (agent and goal coordinates), as actors sent before edges were between agent cells
    hashes = np.arange(3, dtype=np.uint64)
    wrong = StateEdges(actor_id="x", seq=0, hash_s=hashes, hash_next=hashes,
                       obs=np.zeros((3, 4), np.int64), next_obs=np.zeros((3, 4), np.int64))
    svc.receive(encode(wrong))
    svc.receive(encode(to_weights(svc.published_modules(), svc.spec, 0)))  # a valid frame of another type
    msgs = [m for m, _ in zip(walk(), range(6))]
    for m in msgs:
        svc.receive(encode(m))
    c = svc.counts
    assert c["received"] == 9 and c["dropped_malformed"] == 2 and c["dropped_wrong_shape"] == 1 and c["accepted"] == 6
    assert svc.by_actor == {"walker-0": sum(m.hash_s.size for m in msgs)}
    assert svc.store.num_states == ROOM.num_free and svc.ready_to_train()
    bad = [line for line in svc.log._stream.lines if '"bad_edges"' in line]
    assert len(bad) == 3 and sum("(4,)" in line and "(2,)" in line for line in bad) == 1  # both shapes named


def test_published_weights_rebuild_the_worker_outputs_and_a_restart_resumes(tmp_path):
    svc = service(tmp_path, "--publish-every", "5", "--eval-every", "5")
    for msg, _ in zip(walk(), range(6)):
        svc.receive(encode(msg))
    for _ in range(10):
        svc.step()
    assert [e["iteration"] for e in svc.evals] == [5, 10] and svc.counts["published"] == 2
    w = decode(svc.latest.peek(), expect=Weights)
    assert w.version == 10 and w.model.arch == "spectral" and {"chol.factor", "chol.sigma"} <= set(w.tensors)
    fresh = build_spectral(w.model)
    load_weights(fresh, w)
    obs = svc.evaluation.obs
    with torch.no_grad():
        y = fresh["chol"](fresh["net"](fresh["net"].preprocess(obs))).double().numpy()
    # a Ritz-rotated copy (ritz.py) of the network it trains, scored beside the raw outputs
    rotation = svc.ritz_now().rotation
    raw = svc.trainer.evaluate_on(obs)
    assert not np.allclose(rotation, np.eye(4), atol=1e-3)
    assert np.allclose(y, raw @ rotation, atol=1e-4)
    assert {"ritz_strict_score", "ritz_mean_score", "strict_score"} <= set(svc.evals[-1])
    lap = svc.evaluation.lap
    quotients = np.einsum("ij,ij->j", y, lap @ y) / np.einsum("ij,ij->j", y, y)
    assert np.all(np.diff(quotients) > -1e-5)  # ordered by Ritz value

    svc.save()
    saved = [p.detach().clone() for p in svc.trainer.net.parameters()] + [svc.trainer.chol.factor.clone()]
    for _ in range(5):  # published as version 15, then killed: the checkpoint holds iteration 10
        svc.step()
    again = service(tmp_path, "--publish-every", "5", "--min-states", "4")
    assert again.iterations == 10 and again.counts["published"] == 2
    for a, b in zip(saved, [*again.trainer.net.parameters(), again.trainer.chol.factor]):
        assert torch.equal(a, b)
    assert again.version == 16  # above the 15 that went out, as the learner's (plumbing/versions.py)
    # the graph comes back with it: it trains on at once, on the whole room it had seen
    assert (again.store.num_states, again.store.num_edges) == (svc.store.num_states, svc.store.num_edges)
    assert np.array_equal(again.store.hashes[:ROOM.num_free], svc.store.hashes[:ROOM.num_free])
    assert again.ready_to_train() and svc.evals[-2]["iteration"] == 10  # its score goes on from there
    assert round(again.evaluation(again.trainer)["mean_score"], 5) == svc.evals[-2]["mean_score"]
    with pytest.raises(ValueError, match="checkpoint"):
        service(tmp_path, "--k", "3")  # another network: refused, not silently replaced


def test_without_ritz_the_network_itself_is_published_and_a_refused_rotation_is_counted(tmp_path):
    svc = service(tmp_path, "--no-ritz")
    for msg, _ in zip(walk(), range(6)):
        svc.receive(encode(msg))
    svc.step()
    svc.publish()
    w = decode(svc.latest.peek(), expect=Weights)
    fresh = build_spectral(w.model)
    load_weights(fresh, w)
    obs = svc.evaluation.obs
    with torch.no_grad():
        y = fresh["chol"](fresh["net"](fresh["net"].preprocess(obs))).double().numpy()
    assert np.allclose(y, svc.trainer.evaluate_on(obs), atol=1e-5) and "ritz_strict_score" not in svc.evaluate()
    ritzed = service(tmp_path / "r")
    ritzed.receive(encode(next(walk(num_envs=1, steps=2))))  # 3 states at most: fewer than the k=4 outputs
    ritzed.publish()
    assert ritzed.counts["ritz_refused"] == 1 and ritzed.counts["published"] == 1
    assert any('"ritz_refused"' in line and "states >= K" in line for line in ritzed.log._stream.lines)


@pytest.mark.slow
def test_training_survives_the_rest_of_the_room_arriving_in_a_burst(tmp_path):
    """Training starts on the 18 states of one short message; the other 15 arrive at once at
    iteration 15. The outputs must not collapse onto the constant (the process once did, under
    load, scoring 0.25 from iteration 40), and their span must keep approaching the whole room's
    eigenvectors. The score per vector is no measure here: on some machines the burst leaves the
    outputs of λ2 and λ3 (15% apart) swapped, a saddle of the sequential quotient that 400
    iterations did not leave, with the span right (docs/results.md, "The spectral worker")."""
    from spectral_worker.thesis_step import independence

    svc = service(tmp_path, "--eval-every", "20")
    msgs = walk(steps=16)
    svc.receive(encode(next(msgs)))
    assert svc.ready_to_train() and svc.store.num_states < ROOM.num_free
    for it in range(120):
        if it == 15:
            for _ in range(40):
                svc.receive(encode(next(msgs)))
        svc.step()
    assert svc.store.num_states == ROOM.num_free
    span = [e["subspace_similarity"] for e in svc.evals]  # a collapse onto the constant gives about 1/k
    assert span[-1] >= 0.95 and span[-1] > span[0], span
    assert all(e["per_vector"][0] > 0.99 for e in svc.evals)  # the constant column stays the constant
    with torch.no_grad():
        raw = svc.trainer.net(svc.trainer.net.preprocess(svc.evaluation.obs))
    assert independence(raw) > 1e-3


@pytest.mark.parametrize("obs", ["coords", "onehot", "rgb"])
def test_the_network_reads_the_agent_view_of_every_kind(tmp_path, obs):
    """Store, network and published spec take the goal-free view (onehot: the agent plane alone)."""
    from actors.fourrooms.observe import agent_observation_space

    flags = ["--size", "8", "--mode", "stochastic", "--obs", obs, "--k", "3", "--hidden", "16",
             "--state-batch", "64", "--edge-batch", "64", "--rerun", "off"]
    svc = service(tmp_path, "--publish-every", "2", flags=flags)
    shape = agent_observation_space(obs, ROOM).shape
    assert svc.obs_shape == shape and svc.spec.params["obs_shape"] == list(shape) and svc.min_states <= ROOM.num_free
    for m, _ in zip(walk(mode="stochastic", obs=obs), range(2)):
        svc.receive(encode(m))
    assert svc.counts["accepted"] == 2 and svc.store.num_states <= ROOM.num_free
    for _ in range(2):
        svc.step()
    w = decode(svc.latest.peek(), expect=Weights)
    fresh = build_spectral(w.model)
    load_weights(fresh, w)
    with torch.no_grad():
        y = fresh["chol"](fresh["net"](fresh["net"].preprocess(svc.evaluation.obs))).double().numpy()
    rotated = svc.trainer.evaluate_on(svc.evaluation.obs) @ svc.ritz_now().rotation  # the published copy
    assert y.shape == (ROOM.num_free, 3) and np.allclose(y, rotated, atol=1e-4)


@pytest.mark.slow
def test_the_worker_learns_the_stochastic_room_beyond_the_constant(tmp_path):
    """Stochastic mode, edges as the actors send them: the goals differ from episode to episode, but the
    graph is the room's, so the worker learns its eigenvectors, not only the constant (on full states,
    one disconnected copy of the room per goal, a deployed worker ended at the constant-only score)."""
    room = make_layout("thesis", 16)
    flags = ["--size", "16", "--mode", "stochastic", "--obs", "coords", "--k", "4", "--hidden", "64", "64",
             "--state-batch", "256", "--edge-batch", "256", "--rerun", "off"]
    svc = service(tmp_path, "--eval-every", "50", flags=flags)
    for m, _ in zip(walk(num_envs=32, steps=32, size=16, mode="stochastic", max_steps=64), range(20)):
        svc.receive(encode(m))
    assert svc.ready_to_train() and svc.store.num_states <= room.num_free
    svc.evaluate()
    for _ in range(150):
        svc.step()
    scores = [e["mean_score"] for e in svc.evals]
    # the constant alone scores 1/k = 0.25 (per_vector [1, 0, 0, 0]); measured (seed 0): 0.33 at
    # iteration 0, 0.92 at 30, 0.95-0.98 from 60 on
    assert scores[-1] > max(0.8, scores[0] + 0.3), scores
    assert min(svc.evals[-1]["per_vector"][1:]) > 0.5, svc.evals[-1]


@pytest.mark.slow
def test_a_settled_worker_rests_between_steps_and_unsettles_when_the_score_falls(tmp_path):
    """Once an evaluation reaches --settle-score, every step is followed by a rest of (1/duty - 1) times
    the step's time, in which the worker keeps ingesting; an evaluation below the score ends the rests."""
    svc = service(tmp_path, "--eval-every", "5", "--settle-score", "0.5", "--settled-duty", "0.25")
    feed = walk()
    for m, _ in zip(feed, range(8)):
        svc.receive(encode(m))
    rests = []
    svc.rest = lambda seconds: rests.append((svc.iterations, seconds))
    svc.evaluate()
    assert not svc.settled and svc.evals[-1]["mean_score"] < 0.5
    for _ in range(60):
        svc.step()
        if svc.settled:
            break
    assert svc.settled, svc.evals[-1]
    settled_at = svc.iterations
    events = [json.loads(line) for line in svc.log._stream.lines]
    assert [e for e in events if e["event"] == "settled"][0]["iteration"] == settled_at
    assert not rests  # it trained all the time before
    for _ in range(3):
        svc.step()
    assert [it for it, _ in rests] == [settled_at + 1, settled_at + 2, settled_at + 3]
    assert all(seconds > 0 for _, seconds in rests)
    class Worse:  # a worse score, as new states would bring; no outputs to draw
        outputs = None

        def __call__(self, trainer, rotation=None):
            return {"mean_score": 0.1}
    svc.evaluation = Worse()
    while svc.iterations % 5:
        svc.step()
    assert not svc.settled and json.loads(svc.log._stream.lines[-1])["event"] == "unsettled"
    before = len(rests)
    svc.step()
    assert len(rests) == before


def test_a_settled_worker_keeps_ingesting_while_it_rests(tmp_path):
    svc = service(tmp_path, "--eval-every", "5", "--settle-score", "0.5", "--settled-duty", "0.5")
    for m, _ in zip(walk(seed=3), range(4)):
        svc.intake.offer("walker-0", encode(m))
    svc.rest(0.3)
    assert svc.counts["accepted"] == 4 and svc.timers["settled_s"] > 0
    with pytest.raises(ValueError, match="--settled-duty"):
        service(tmp_path, "--settled-duty", "0")
    with pytest.raises(ValueError, match="--eval-every"):
        service(tmp_path, "--eval-every", "0", "--settle-score", "0.9")


# the process ----------------------------------------------------------------------------------------
class Feeder:
    """Publishes the walk's edge messages every ``period`` seconds from a thread until stopped."""

    def __init__(self, session, keys: Keys, period: float = 0.05):
        self.pub = session.declare_publisher(keys.edges("walker-0"), congestion_control=zenoh.CongestionControl.BLOCK,
                                             reliability=zenoh.Reliability.RELIABLE)
        self.sent, self.period = 0, period
        self.halt = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        # 64 steps per message: the first already holds all 33 states and 49 of the 50 edges, so this
        # test does not depend on how the load spreads the room over iterations. A room that arrives
        # in a burst mid-training is test_training_survives_the_rest_of_the_room_arriving_in_a_burst
        for msg in walk(steps=64):
            if self.halt.wait(self.period):
                return
            self.pub.put(encode(msg))
            self.sent += 1

    def close(self):
        self.halt.set()
        self.thread.join(5)
        self.pub.undeclare()


@pytest.mark.slow
def test_worker_learns_from_the_stream_publishes_and_stops_cleanly(tmp_path, port):
    run_id, ep = "sptest", f"tcp/127.0.0.1:{port}"
    router = Proc("-m", "plumbing.router", "--listen", ep, "--run-id", run_id, "--rerun", "off")
    worker = None
    session = feeder = None
    try:
        router.wait_event("ready", timeout=30)
        worker = Proc("-m", "spectral_worker", *SMALL, "--connect", ep, "--run-id", run_id, "--run-dir", str(tmp_path),
                      "--eval-every", "20", "--publish-every", "10", "--total-iterations", "120")
        worker.wait_event("ready", timeout=60)
        session = ZenohSettings(connect=(ep,)).open()
        keys = Keys(run_id)
        frames: queue.Queue = queue.Queue()
        sub = session.declare_subscriber(keys.weights("spectral"), lambda s: frames.put(s.payload.to_bytes()))
        feeder = Feeder(session, keys)
        worker.wait_event("eval", timeout=60)  # data arrived: training has begun
        feeder.pub.put(b"\x00 not an edge message")
        finished = worker.wait_event("finished", timeout=90)
        probe = run_python("-m", "plumbing.probe", "spectral", "--connect", ep, "--run-id", run_id, timeout=30)
        assert probe.returncode == 0, probe.stderr
        replies = list(session.get(keys.weights_now("spectral"), timeout=5.0))
        assert len(replies) == 1 and decode(replies[0].ok.payload.to_bytes(), expect=Weights).version == 120
        feeder.close()
        sub.undeclare()
        # the worker runs niced (--nice): with both cores busy its exit took 11.8 s once, so the guard is wider
        assert worker.stop(timeout=30) == 0
        stopped = worker.wait_event("stopped", timeout=5)
    finally:
        if feeder is not None:
            feeder.halt.set()
        if session is not None:
            session.close()
        for proc in (worker, router):
            if proc is not None:
                proc.kill()

    # it kept serving after the malformed message, and its graph is the room's
    assert stopped["signal"] == "SIGTERM" and stopped["dropped_malformed"] == 1
    assert stopped["states"] == ROOM.num_free and stopped["iterations"] == 120
    assert stopped["by_actor"]["walker-0"] > 0 and stopped["received"] >= stopped["accepted"] > 0
    # versions increase and every broadcast loads into a fresh network
    weights = [decode(f, expect=Weights) for f in _drain(frames)]
    versions = [w.version for w in weights]
    assert versions == sorted(set(versions)) and versions[-1] == 120 and len(versions) >= 6
    model = build_spectral(weights[-1].model)
    load_weights(model, weights[-1])
    # the evaluation score rose, and the last broadcast is what the last evaluation scored
    evals = [e for e in map(_json, worker.seen) if e.get("event") == "eval"]
    assert evals[0]["iteration"] == 0 and evals[-1]["iteration"] == 120
    assert evals[-1]["mean_score"] > evals[0]["mean_score"], [e["mean_score"] for e in evals]
    assert finished["eval"]["mean_score"] == evals[-1]["mean_score"]
    obs = ExactEvaluation(RoomConfig(size=8, mode="deterministic", obs="coords")).obs
    with torch.no_grad():
        y = model["chol"](model["net"](model["net"].preprocess(obs))).double().numpy()
    # the Ritz-rotated copy it published is what the last evaluation scored as ritz_*
    assert score(y, exact_spectrum(ROOM))["mean_score"] == pytest.approx(evals[-1]["ritz_mean_score"], abs=1e-3)
    assert (tmp_path / "spectral" / "checkpoint.pt").exists()


def _json(line):
    try:
        return json.loads(line)
    except ValueError:
        return {}


def _drain(q):
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out


def test_published_weights_carry_the_last_score_and_are_written_for_a_learner_outside_the_run(tmp_path):
    svc = service(tmp_path, "--eval-every", "5")
    for m, _ in zip(walk(), range(8)):
        svc.receive(encode(m))
    svc.publish()
    first = decode(svc.latest.peek(), expect=Weights)
    assert "score" not in first.model.params  # nothing evaluated yet
    svc.evaluate()
    svc.publish()
    frame = svc.latest.peek()
    w = decode(frame, expect=Weights)
    assert w.model.params["score"] == pytest.approx(svc.evals[-1]["mean_score"])
    assert (tmp_path / "spectral" / "weights.bin").read_bytes() == frame
