import queue
import time

import numpy as np
import pytest
import zenoh

from protocol import Heartbeat, decode, encode
from protocol.keys import Keys
from protocol.session import ZenohSettings
from tests import factories
from tests.procs import Proc
from tests.test_codec import assert_same

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]  # every test here starts a router process


@pytest.fixture
def router(port):
    proc = Proc("-m", "plumbing.router", "--listen", f"tcp/127.0.0.1:{port}", "--run-id", "test", "--rerun", "off",
                "--metrics-every", "0.2")
    try:
        ready = proc.wait_event("ready", timeout=30)
        assert ready["listen"] == [f"tcp/127.0.0.1:{port}"]
        yield proc, port
    finally:
        proc.kill()


def test_chunk_round_trip_through_the_router_and_clean_shutdown(router):
    proc, port = router
    keys = Keys("test")
    settings = ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",))
    sender, receiver = settings.open(), settings.open()
    got: queue.Queue = queue.Queue()
    sub = receiver.declare_subscriber(keys.all("traj"), lambda s: got.put((str(s.key_expr), s.payload.to_bytes())))
    pub = sender.declare_publisher(keys.traj("actor-0"), congestion_control=zenoh.CongestionControl.BLOCK,
                                   reliability=zenoh.Reliability.RELIABLE)
    try:
        # heartbeats until the subscription has reached the router, then the real chunk
        deadline = time.monotonic() + 20
        while True:
            pub.put(encode(factories.heartbeat()))
            try:
                key, payload = got.get(timeout=0.2)
                break
            except queue.Empty:
                assert time.monotonic() < deadline, "subscription never matched through the router"
        assert isinstance(decode(payload), Heartbeat)
        chunk = factories.chunk(rng=np.random.default_rng(3), t=32, b=8, obs_shape=(16, 16, 3), obs_dtype=np.uint8)
        pub.put(encode(chunk))
        while True:
            key, payload = got.get(timeout=10)
            message = decode(payload)
            if not isinstance(message, Heartbeat):
                break
        assert key == keys.traj("actor-0")
        assert_same(message, chunk)

        while proc.wait_event("sessions", timeout=10)["connected"] != 2:
            pass  # the count goes up as the two clients attach

        replies = list(sender.get(keys.health("router"), timeout=5.0))
        assert len(replies) == 1 and isinstance(decode(replies[0].ok.payload.to_bytes()), Heartbeat)
    finally:
        sub.undeclare()
        pub.undeclare()
        sender.close()
        receiver.close()
    assert proc.stop(timeout=10) == 0
    assert proc.wait_event("stopped", timeout=5)["signal"] == "SIGTERM"


def test_router_refuses_a_non_loopback_listen_endpoint():
    from tests.conftest import run_python
    out = run_python("-m", "plumbing.router", "--listen", "tcp/0.0.0.0:7447", timeout=30)
    assert out.returncode == 2 and "not on loopback" in out.stderr


def test_router_reports_a_taken_port(router):
    _, port = router
    other = Proc("-m", "plumbing.router", "--listen", f"tcp/127.0.0.1:{port}", "--run-id", "test", "--rerun", "off")
    try:
        record = other.wait_event("error", timeout=30)
        assert other.popen.wait(10) == 1 and record["error"]
    finally:
        other.kill()


def test_probe_waits_for_a_router_that_starts_later(port):
    """--wait: the probe keeps asking until the router answers, and gives up with exit 2 when none does."""
    args = ["-m", "plumbing.probe", "router", "--connect", f"tcp/127.0.0.1:{port}", "--run-id", "test",
            "--timeout", "1"]
    from tests.conftest import run_python

    none = run_python(*args, "--wait", "1", timeout=30)
    assert none.returncode == 2 and "probe:" in none.stderr
    probe = Proc(*args, "--wait", "40")
    time.sleep(1.0)  # the probe is retrying now
    router = Proc("-m", "plumbing.router", "--listen", f"tcp/127.0.0.1:{port}", "--run-id", "test", "--rerun", "off")
    try:
        assert probe.popen.wait(timeout=60) == 0
    finally:
        probe.kill()
        router.kill()
