"""Valid example messages for codec and transport tests."""

import numpy as np

from protocol import Heartbeat, Metrics, ModelSpec, StateEdges, TrajectoryChunk, Weights


def chunk(rng=None, t=8, b=4, obs_shape=(4,), obs_dtype=np.int64, seq=0) -> TrajectoryChunk:
    rng = rng or np.random.default_rng(0)
    done = rng.random((t, b)) < 0.1
    trunc = done & (rng.random((t, b)) < 0.5)
    return TrajectoryChunk(
        actor_id="actor-0", incarnation=123456789, seq=seq, policy_version=7,
        obs=rng.integers(0, 16, size=(t, b, *obs_shape)).astype(obs_dtype),
        actions=rng.integers(0, 4, size=(t, b)), options=rng.integers(0, 3, size=(t, b)).astype(np.int32),
        decisions=rng.random((t, b)) < 0.25, rewards=(done & ~trunc).astype(np.float32),
        terminated=done & ~trunc, truncated=trunc,
        logp_action=np.log(rng.uniform(0.1, 1, (t, b))).astype(np.float32),
        logp_option=np.log(rng.uniform(0.1, 1, (t, b))).astype(np.float32),
        bootstrap_obs=rng.integers(0, 16, size=(b, *obs_shape)).astype(obs_dtype),
        bootstrap_option=rng.integers(0, 3, size=b), bootstrap_decision=rng.random(b) < 0.5,
    )


def weights(rng=None, version=3) -> Weights:
    rng = rng or np.random.default_rng(0)
    return Weights(
        version=version,
        model=ModelSpec(arch="hier_mlp", params={"obs": "coords", "obs_shape": [4], "options": 4,
                                                 "hidden": [64, 64], "lr": 0.001, "shared": True}),
        tensors={"gate.0.weight": rng.standard_normal((64, 4)).astype(np.float32),
                 "gate.0.bias": np.zeros(64, np.float32),
                 "value.scale": np.array([1.5], np.float64)},
    )


def edges(rng=None, n=16) -> StateEdges:
    rng = rng or np.random.default_rng(0)
    return StateEdges(
        actor_id="actor-1", seq=9,
        hash_s=rng.integers(0, 2**63, size=n, dtype=np.uint64),
        hash_next=rng.integers(0, 2**63, size=n, dtype=np.uint64),
        obs=rng.integers(0, 2, size=(n, 2, 16, 16)).astype(np.uint8),
        next_obs=rng.integers(0, 2, size=(n, 2, 16, 16)).astype(np.uint8),
    )


def metrics() -> Metrics:
    return Metrics(source="learner", step=12, wall_time=1.5e9, values={"kl.gate": 0.01, "loss": float("nan")})


def heartbeat() -> Heartbeat:
    return Heartbeat(source="actor-0", role="actor", incarnation=42, seq=3, wall_time=1.7e9)


def all_messages():
    return [chunk(), chunk(obs_shape=(16, 16, 3), obs_dtype=np.uint8), weights(), edges(), metrics(), heartbeat()]


class FullPath:
    """All states and all edges of a path graph, every time: an exact, noiseless spectral sampler."""

    def __init__(self, n):
        self.obs = np.eye(n, dtype=np.uint8)
        self.src, self.dst = np.arange(n - 1), np.arange(1, n)
        self.edges_per_state = (n - 1) / n

    def sample_states(self, m, rng):
        return self.obs

    def sample_edges(self, m, rng):
        return self.obs[self.src], self.obs[self.dst]


class Lines:
    """A stand-in for stdout that keeps what an EventLog writes."""

    def __init__(self):
        self.lines = []

    def write(self, s):
        self.lines.append(s)

    def flush(self):
        pass
