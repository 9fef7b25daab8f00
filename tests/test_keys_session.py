import argparse

import pytest

from protocol.keys import KeyExprError, Keys
from protocol.session import (
    DEFAULT_ENDPOINT, ConfigError, ZenohSettings, add_session_arguments, endpoint_host, run_id_from, settings_from,
    truthy,
)


def test_keys_of_a_run():
    k = Keys("run-1")
    assert k.traj("actor-0") == "eigenhrl/run-1/traj/actor-0"
    assert k.edges("a") == "eigenhrl/run-1/edges/a"
    assert k.weights() == "eigenhrl/run-1/weights/policy"
    assert k.weights_now("spectral") == "eigenhrl/run-1/weights/spectral/now"
    assert k.metrics("learner") == "eigenhrl/run-1/metrics/learner"
    assert k.heartbeat("x") == "eigenhrl/run-1/heartbeat/x"
    assert k.alive("actor", "a0") == "eigenhrl/run-1/alive/actor/a0"
    assert k.health("router") == "eigenhrl/run-1/health/router"
    assert k.all("traj") == "eigenhrl/run-1/traj/*"
    assert k.alive_all("actor") == "eigenhrl/run-1/alive/actor/*"
    assert Keys.last_chunk(k.traj("actor-3")) == "actor-3"


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "a b", "q?", "#", "x" * 129])
def test_bad_names_are_refused(bad):
    with pytest.raises(KeyExprError, match="key expression"):
        Keys("run").traj(bad)
    with pytest.raises(KeyExprError):
        Keys(bad)


def test_keys_of_two_runs_do_not_overlap():
    assert not Keys("a").traj("x").startswith(Keys("ab").root + "/")


def _parse(argv, mode="client"):
    p = argparse.ArgumentParser()
    add_session_arguments(p, default_mode=mode)
    return p.parse_args(argv)


def test_defaults_are_loopback_client_and_router():
    c = settings_from(_parse([]), env={})
    assert (c.mode, c.connect, c.listen, c.multicast_scouting) == ("client", (DEFAULT_ENDPOINT,), (), False)
    r = settings_from(_parse([], "router"), env={}, default_mode="router")
    assert (r.mode, r.listen) == ("router", (DEFAULT_ENDPOINT,))
    assert run_id_from(_parse([]), env={}) == "default"


def test_environment_then_flags():
    env = {"EIGENHRL_ZENOH_MODE": "peer", "EIGENHRL_ZENOH_CONNECT": "tcp/127.0.0.1:1, tcp/[::1]:2",
           "EIGENHRL_ZENOH_SCOUTING": "1", "EIGENHRL_RUN_ID": "envrun"}
    s = settings_from(_parse([]), env=env)
    assert s.mode == "peer" and s.connect == ("tcp/127.0.0.1:1", "tcp/[::1]:2") and s.multicast_scouting
    s = settings_from(_parse(["--zenoh-mode", "client", "--connect", "tcp/localhost:9"]), env=env)
    assert s.mode == "client" and s.connect == ("tcp/localhost:9",)
    assert run_id_from(_parse(["--run-id", "flag"]), env=env) == "flag"
    assert run_id_from(_parse([]), env=env) == "envrun"


def test_remote_endpoints_need_allow_remote_and_tls_or_the_plaintext_flag():
    with pytest.raises(ConfigError, match="not on loopback.*--allow-remote"):
        settings_from(_parse(["--connect", "tls/10.0.0.5:7447"]), env={})
    s = settings_from(_parse(["--connect", "tls/10.0.0.5:7447", "--allow-remote"]), env={})
    assert s.connect == ("tls/10.0.0.5:7447",)
    s = settings_from(_parse(["--connect", "quic/10.0.0.5:7447"]), env={"EIGENHRL_ALLOW_REMOTE": "1"})
    assert s.allow_remote
    with pytest.raises(ConfigError, match="unencrypted.*in clear.*--allow-plaintext-remote"):
        settings_from(_parse(["--connect", "tcp/10.0.0.5:7447", "--allow-remote"]), env={})
    s = settings_from(_parse(["--connect", "tcp/10.0.0.5:7447", "--allow-remote", "--allow-plaintext-remote"]),
                      env={})
    assert s.allow_plaintext_remote
    s = settings_from(_parse(["--connect", "tcp/10.0.0.5:7447"]),
                      env={"EIGENHRL_ALLOW_REMOTE": "1", "EIGENHRL_ALLOW_PLAINTEXT_REMOTE": "yes"})
    assert s.connect == ("tcp/10.0.0.5:7447",)
    assert settings_from(_parse([]), env={}).connect == ("tcp/127.0.0.1:7447",)  # loopback needs neither


@pytest.mark.parametrize("bad", ["127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "smtp/127.0.0.1:25"])
def test_bad_endpoints(bad):
    with pytest.raises(ConfigError, match="endpoint"):
        ZenohSettings(connect=(bad,))


def test_bad_mode_and_client_without_router():
    with pytest.raises(ConfigError, match="mode"):
        ZenohSettings(mode="server")
    with pytest.raises(ConfigError, match="client mode needs"):
        ZenohSettings(mode="client", connect=())


def test_endpoint_host():
    assert endpoint_host("tcp/[::1]:7447") == "::1"
    assert endpoint_host("udp/127.0.0.1:7447#iface=lo") == "127.0.0.1"


def test_to_config_holds_the_settings():
    conf = ZenohSettings(mode="peer", connect=("tcp/127.0.0.1:7000",), listen=("tcp/127.0.0.1:7001",)).to_config()
    text = str(conf)
    assert "tcp/127.0.0.1:7000" in text and "tcp/127.0.0.1:7001" in text


def test_clients_ignore_the_listen_variable_and_refuse_the_flag():
    env = {"EIGENHRL_ZENOH_LISTEN": "tcp/127.0.0.1:7000", "EIGENHRL_ZENOH_CONNECT": "tcp/127.0.0.1:7000"}
    assert settings_from(_parse([]), env=env).listen == ()
    assert settings_from(_parse([], "router"), env=env, default_mode="router").listen == ("tcp/127.0.0.1:7000",)
    with pytest.raises(ConfigError, match="does not listen"):
        settings_from(_parse(["--listen", "tcp/127.0.0.1:7001"]), env={})


def test_yes_no_text_is_read_the_same_everywhere():
    assert all(truthy(v) for v in ("1", "true", "Yes", " on ", True))
    assert not any(truthy(v) for v in ("0", "false", "no", "off", "", None, False))
