"""The actor's and learner's handling of what arrives, without a network."""

import json
import queue
import time

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from actors.fourrooms import FourRoomsVectorEnv, agent_hash
from actors.rollout import HierarchicalActor
from actors.service import ActorService
from actors.service import build_parser as actor_parser
from learner.service import LearnerService
from learner.service import build_parser as learner_parser
from nets.policy import build_model
from plumbing.responder import Latest
from plumbing.versions import VersionMark
from plumbing.runtime import EventLog, StopSignal
from plumbing.telemetry import Telemetry
from protocol import StateEdges, decode, encode
from protocol.models import policy_spec, to_weights
from protocol.stamps import sent_at
from tests.factories import Lines

SMALL = ["--size", "8", "--mode", "deterministic", "--obs", "coords", "--rerun", "off"]


def _chunk(version, seq=0, obs_shape=(4,), t=16, b=4, actor="a0"):
    env = FourRoomsVectorEnv(num_envs=b, size=8, mode="deterministic", obs="coords")
    model = build_model(policy_spec("coords", (4,), 8, 4))
    chunk = HierarchicalActor(env, model, 8, 0).collect(t).to_chunk(actor, 7, seq, version)
    if obs_shape != (4,):
        from protocol.schema import to_map
        fields = to_map(chunk)
        fields["obs"] = np.zeros((t, b, *obs_shape), np.int64)
        fields["bootstrap_obs"] = np.zeros((b, *obs_shape), np.int64)
        chunk = type(chunk)(**fields)
    return encode(chunk)


@pytest.fixture
def learner(tmp_path):
    args = learner_parser().parse_args(SMALL + ["--batch-steps", "128", "--run-dir", str(tmp_path)])
    return LearnerService(args, EventLog("learner", Lines()), StopSignal())


def test_learner_sorts_what_arrives(learner):
    learner.receive(b"not a frame at all")
    learner.receive(_chunk(0, seq=0))
    learner.receive(_chunk(0, seq=3))  # seq 1 and 2 went missing
    learner.receive(_chunk(5, seq=4))  # from the future
    learner.receive(_chunk(0, seq=5, obs_shape=(6,)))
    learner.receive(encode(to_weights(learner.learner.model, learner.learner.model.spec, 0)))
    learner.receive(_chunk(0, seq=6), source="a1")  # a0's chunk under another actor's key
    c = learner.counts
    assert c["received"] == 7 and c["dropped_malformed"] == 2 and c["dropped_stale"] == 1
    assert c["malformed.MalformedMessage"] == 1 and c["malformed.UnknownMessageType"] == 1
    assert c["missing_seq"] == 2 and c["dropped_wrong_shape"] == 1 and c["dropped_wrong_source"] == 1
    assert len(learner.pending) == 2 and learner.pending_steps == 2 * 16 * 4
    assert any('"bad_chunk"' in line for line in learner.log._stream.lines)


def test_learner_encoder_flag_reaches_the_published_spec(tmp_path):
    args = learner_parser().parse_args(SMALL + ["--obs", "onehot", "--run-dir", str(tmp_path)])
    service = LearnerService(args, EventLog("learner", Lines()), StopSignal())
    assert service.learner.model.spec.params["encoder"] == "keypoints"
    args = learner_parser().parse_args(SMALL + ["--obs", "onehot", "--encoder", "mlp", "--run-dir", str(tmp_path)])
    service = LearnerService(args, EventLog("learner", Lines()), StopSignal())
    assert service.learner.model.spec.params["encoder"] == "mlp"


def test_learner_drops_stale_chunks_unless_within_the_lag(tmp_path):
    args = learner_parser().parse_args(SMALL + ["--max-lag", "1", "--run-dir", str(tmp_path)])
    svc = LearnerService(args, EventLog("learner", Lines()), StopSignal())
    svc.learner.updates = 3
    for seq, version in enumerate([3, 2, 1, 0]):
        svc.receive(_chunk(version, seq=seq))
    assert svc.counts["dropped_stale"] == 2 and [c.policy_version for c, _ in svc.pending] == [3, 2]


@pytest.fixture
def actor():
    args = actor_parser().parse_args(SMALL + ["--actor-id", "a0", "--num-envs", "4"])
    return ActorService(args, EventLog("a0", Lines()), StopSignal())


def test_an_actor_s_envs_take_the_training_step_limit():
    args = actor_parser().parse_args(SMALL + ["--actor-id", "a0", "--num-envs", "4", "--train-max-steps", "7"])
    svc = ActorService(args, EventLog("a0", Lines()), StopSignal())
    try:
        assert svc.env.config.step_limit == 7 and svc.world.room_config().step_limit == 10 * svc.env.room.num_free
    finally:
        svc.close()


def test_actor_applies_only_newer_fitting_weights(actor):
    spec = policy_spec("coords", (4,), 8, 4, option_duration=3)
    model = build_model(spec)
    actor.inbox.put(b"garbage")
    assert not actor.apply_new_weights() and actor.counts["weights_dropped_malformed"] == 1
    assert actor.counts["weights_malformed.MalformedMessage"] == 1 and '"bad_weights"' in actor.log._stream.lines[-1]
    actor.inbox.put(encode(to_weights(model, spec, 2)))
    assert actor.apply_new_weights() and actor.version == 2
    assert actor.actor.tau == 3  # the gate's tau comes with the weights
    actor.inbox.put(encode(to_weights(model, spec, 1)))  # older: ignored
    assert not actor.apply_new_weights() and actor.version == 2
    wrong = policy_spec("onehot", (2, 8, 8), 8, 4)
    actor.inbox.put(encode(to_weights(build_model(wrong), wrong, 3)))
    assert not actor.apply_new_weights() and actor.counts["weights_rejected"] == 1 and actor.version == 2
    untimed = policy_spec("coords", (4,), 8, 4)  # no tau: refused, with the reason
    actor.inbox.put(encode(to_weights(build_model(untimed), untimed, 4)))
    assert not actor.apply_new_weights() and actor.counts["weights_rejected"] == 2 and actor.version == 2
    assert "option_duration" in actor.log._stream.lines[-1]
    assert actor.inbox.take() is None
    reading = policy_spec("coords", (4,), 8, 4, option_duration=3, eigen_inputs=1)  # φ as inputs travels too
    model = build_model(reading)
    model.set_phi_inputs(np.arange(64, dtype=np.float32)[:, None])
    actor.inbox.put(encode(to_weights(model, reading, 5)))
    assert actor.apply_new_weights() and actor.version == 5
    assert np.array_equal(actor.actor.model.phi_inputs.numpy()[:, 0], np.arange(64))
    exploring = policy_spec("coords", (4,), 8, 4, option_duration=3, eigenoptions=2, eigen_explore=0.25)
    actor.inbox.put(encode(to_weights(build_model(exploring), exploring, 6)))  # the share travels in the spec
    assert actor.apply_new_weights() and actor.actor.explore.tolist() == [False, False, False, True]


def test_garbage_or_an_older_frame_after_the_newest_weights_cannot_push_them_out(actor):
    spec = policy_spec("coords", (4,), 8, 4, option_duration=3)
    model = build_model(spec)
    actor.inbox.put(encode(to_weights(model, spec, 5)))
    for junk in (b"garbage", encode(to_weights(model, spec, 5))[:-7], encode(to_weights(model, spec, 4))):
        actor.inbox.put(junk)
    assert actor.apply_new_weights() and actor.version == 5
    c = actor.counts
    assert c["weights_received"] == 4 and c["weights_dropped_malformed"] == 2 and c["weights_dropped_older"] == 1


def test_latest_wins_mailbox():
    box = Latest()
    box.put(1)
    box.put(2)
    assert box.event.is_set() and box.take() == 2 and box.take() is None and not box.event.is_set()
    assert box.arrived == 2
    box.put(3)
    assert box.peek() == 3 and box.peek() == 3 and box.take() == 3  # a peek leaves the value for the next reader


def test_environment_variables_configure_the_processes(monkeypatch):
    monkeypatch.setenv("EIGENHRL_ACTOR_NUM_ENVS", "12")
    monkeypatch.setenv("EIGENHRL_ACTOR_EDGES", "0")
    args = actor_parser().parse_args([])
    assert args.num_envs == 12 and args.edges is False
    assert actor_parser().parse_args(["--num-envs", "3"]).num_envs == 3  # flags win
    monkeypatch.setenv("EIGENHRL_LEARNER_MAX_LAG", "two")
    with pytest.raises(SystemExit):
        learner_parser()


def test_learner_resumes_from_its_checkpoint_and_the_version_continues(tmp_path):
    args = learner_parser().parse_args(SMALL + ["--batch-steps", "128", "--run-dir", str(tmp_path)])
    first = LearnerService(args, EventLog("learner", Lines()), StopSignal())
    for seq in range(2):
        first.receive(_chunk(0, seq=seq))
    first.tele, first.inbox = Telemetry("t", "learner", "learner", "off"), queue.Queue()  # not opened
    first.weights_pub = type("NoPub", (), {"put": lambda *a, **kw: None})()
    first.train()
    assert first.version == 1
    first.save()
    again = LearnerService(args, EventLog("learner", Lines()), StopSignal())
    again.resume()
    assert again.version == 1 and again.counts["trained"] == 2
    import torch
    for a, b in zip(first.learner.model.parameters(), again.learner.model.parameters()):
        assert torch.equal(a, b)


def _stubbed(svc):
    svc.tele = type("NoTelemetry", (), {"scalars": lambda *a, **k: None})()
    svc.weights_pub = _Capture()
    return svc


def test_a_restarted_learner_publishes_above_every_version_before_and_drops_chunks_of_lost_ones(tmp_path):
    args = learner_parser().parse_args(SMALL + ["--batch-steps", "64", "--run-dir", str(tmp_path)])
    first = _stubbed(LearnerService(args, EventLog("learner", Lines()), StopSignal()))
    first.broadcast()
    for seq in range(3):  # one chunk, one update: versions 1, 2, 3 go out, the checkpoint holds version 1
        first.receive(_chunk(first.version, seq=seq))
        first.train()
        if seq == 0:
            first.save()
    assert first.version == 3 and VersionMark(tmp_path / "learner" / "version").high == 3
    again = _stubbed(LearnerService(args, EventLog("learner", Lines()), StopSignal()))  # the first one was killed
    again.resume()
    assert again.learner.updates == 1 and again.version == 4  # 2 and 3 named weights that are lost
    before = time.time()
    again.broadcast()
    assert decode(again.weights_pub.frames[-1]).version == 4
    assert before <= sent_at(again.weights_pub.attachments[-1]) <= time.time()  # its send time, beside the frame
    again.receive(_chunk(3, seq=3))  # acted with a lost version
    again.receive(_chunk(4, seq=5))
    c = again.counts
    assert c["dropped_stale"] == 1 and len(again.pending) == 1
    assert c["missing_seq"] == 2 + 1  # seq 1 and 2 reached the killed learner after its checkpoint; 4 never came
    again.train()
    assert again.version == 5 and VersionMark(tmp_path / "learner" / "version").high == 5


class _Capture:
    def __init__(self):
        self.frames, self.attachments = [], []

    def put(self, frame, attachment=None):
        self.frames.append(frame)
        self.attachments.append(attachment)


def test_actor_edges_join_the_episodes_of_every_goal_into_one_room(tmp_path):
    """Stochastic mode: the actor's edges are between agent cells, so the states of episodes with
    different goals are the same states, and the spectral worker of the same world takes them."""
    from spectral_worker.service import SpectralService
    from spectral_worker.service import build_parser as spectral_parser

    world = ["--size", "16", "--mode", "stochastic", "--obs", "onehot", "--rerun", "off"]
    args = actor_parser().parse_args(world + ["--actor-id", "a0", "--num-envs", "16", "--max-steps", "40"])
    svc = ActorService(args, EventLog("a0", Lines()), StopSignal())
    svc.actor = HierarchicalActor(svc.env, build_model(policy_spec("onehot", (2, 16, 16), 16, 4)), 8, 0)
    svc.traj_pub, svc.edge_pub = _Capture(), _Capture()
    room, visited = svc.env.room, set()  # (agent cell, goal cell) states seen
    for _ in range(4):
        records, edges = [], []
        for _ in range(32):
            visited.update(zip(svc.env.agent.tolist(), svc.env.goals[:, 0].tolist()))
            records.append(svc._step(edges))
        svc.publish(records, edges, 0)
    msgs = [decode(f, expect=StateEdges) for f in svc.edge_pub.frames]
    assert len(msgs) == 4 and svc.counts["edges_sent"] == sum(m.hash_s.size for m in msgs)

    cell_of = dict(zip(agent_hash(16, room.free_flat).tolist(), room.free_flat.tolist()))
    for m in msgs:
        assert m.obs.shape[1:] == (1, 16, 16) and m.obs.dtype == np.uint8
        pairs = np.stack([m.hash_s, m.hash_next], axis=1)
        assert np.unique(pairs, axis=0).shape[0] == m.hash_s.size  # distinct within the chunk
        for h, o in ((m.hash_s, m.obs), (m.hash_next, m.next_obs)):  # each hash is its observation's cell
            assert [cell_of[x] for x in h.tolist()] == o.reshape(o.shape[0], -1).argmax(axis=1).tolist()
    hs = np.concatenate([np.concatenate([m.hash_s, m.hash_next]) for m in msgs])
    ids = {h: i for i, h in enumerate(np.unique(hs).tolist())}
    goals = {g for _, g in visited}
    # far more (agent, goal) states than cells were visited, yet the edges name at most one state per cell
    assert len(goals) > 10 and len(visited) > room.num_free >= len(ids) and set(ids) <= set(cell_of)
    # and the cells visited under different goals are linked: the biggest component spans many goals' episodes
    u = [ids[h] for m in msgs for h in m.hash_s.tolist()]
    v = [ids[h] for m in msgs for h in m.hash_next.tolist()]
    _, label = connected_components(coo_matrix((np.ones(len(u)), (u, v)), shape=(len(ids),) * 2), directed=False)
    biggest = np.flatnonzero(label == np.bincount(label).argmax())
    cells = {cell_of[h] for h, i in ids.items() if i in set(biggest.tolist())}
    assert len({g for a, g in visited if a in cells}) > 10

    # the worker of the same world takes every message; a full-state (agent and goal planes) one it refuses
    worker = SpectralService(spectral_parser().parse_args(world + ["--run-dir", str(tmp_path), "--nice", "0"]),
                             EventLog("spectral", Lines()), StopSignal())
    for m in msgs:
        worker.receive(encode(m))
    three = np.arange(3, dtype=np.uint64)
    full = StateEdges(actor_id="old", seq=0, hash_s=three, hash_next=three,
                      obs=np.zeros((3, 2, 16, 16), np.uint8), next_obs=np.zeros((3, 2, 16, 16), np.uint8))
    worker.receive(encode(full))
    assert worker.counts["accepted"] == 4 and worker.counts["dropped_wrong_shape"] == 1
    assert worker.store.num_states == len(ids)
    assert any('"bad_edges"' in line and "(2, 16, 16)" in line for line in worker.log._stream.lines)


def _spectral_frame(version, score):
    from torch import nn

    from nets.spectral import build_spectral
    from protocol import ModelSpec
    from protocol.models import spectral_spec

    spec = spectral_spec("coords", (2,), 8, 3, (16, 16))
    modules = build_spectral(spec)
    scored = ModelSpec(arch=spec.arch, params={**spec.params, "score": score})
    return encode(to_weights(nn.ModuleDict(dict(modules)), scored, version))


@pytest.mark.parametrize("uses, stop, start", [("options", "tau", "anywhere"), ("both", "tau", "anywhere"),
                                               ("options", "no-raise", "climbing")])
def test_learner_opens_learned_eigenoptions_once_the_spectral_worker_scores_them_high_enough(tmp_path, uses, stop,
                                                                                           start):
    args = learner_parser().parse_args(SMALL + ["--batch-steps", "64", "--options", "2", "--eigenoptions", "learned",
                                                "--eigenfunctions", "1", "--eigen-score", "0.9",
                                                "--eigen-uses", uses, "--eigen-stop", stop, "--eigen-start", start,
                                                "--run-dir", str(tmp_path)])
    svc = LearnerService(args, EventLog("learner", Lines()), StopSignal())
    svc.tele, svc.inbox = Telemetry("t", "learner", "learner", "off"), queue.Queue()  # not opened
    svc.weights_pub = type("NoPub", (), {"put": lambda *a, **kw: None})()
    assert svc.follows_spectral and svc.learner.model.open_options.tolist() == [True, True, False, False]
    assert uses == "options" or not svc.learner.model.phi_inputs.any()  # zeros until a φ is taken
    svc.spectral_in.put(_spectral_frame(50, 0.5))  # not good enough yet
    svc.receive(_chunk(0, seq=0))
    events = [json.loads(line) for line in svc.log._stream.lines]
    assert events[-1]["event"] == "eigenoptions_closed" and svc.learner.phi is None
    svc.train()
    assert json.loads(svc.log._stream.lines[-1])["phi_version"] is None
    svc.spectral_in.put(b"garbage")
    svc.receive(_chunk(1, seq=1))
    assert svc.counts["spectral_dropped_malformed"] == 1 and svc.learner.phi is None  # counted, and it keeps serving
    svc.train()
    svc.spectral_in.put(_spectral_frame(100, 0.95))
    svc.receive(_chunk(2, seq=2))
    assert svc.learner.phi_version == 100 and all(svc.learner.model.open_options)
    if uses == "both":  # the networks read the same φ, and it goes out with the weights
        assert np.allclose(svc.learner.model.phi_inputs.numpy(), svc.learner.phi)
    if stop == "no-raise":  # so does the φ by which the actors end an eigenoption
        assert np.allclose(svc.learner.model.phi_options.numpy(), svc.learner.phi)
        assert svc.learner.model.spec.params["eigen_stop"] == "no-raise"
    if start == "climbing":  # and the table of the cells where the gate may not start each eigenoption
        assert np.array_equal(svc.learner.model.peak_cells.numpy() == 1, svc.learner.peaks)
        assert svc.learner.peaks.any()
    assert any(json.loads(line)["event"] == "eigenoptions_open" for line in svc.log._stream.lines)
    svc.train()
    update = [json.loads(line) for line in svc.log._stream.lines if '"update"' in line][-1]
    assert update["phi_version"] == 100
