"""The secured profile: credentials, the router's access rules, TLS, and the service behind them."""

import json
import queue
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy.compose import load
from deploy.faults import Deployment, service_doc
from protocol import Weights, decode, encode
from protocol.access import ROLES, access_control, load_credentials
from protocol.keys import Keys
from protocol.session import ConfigError, ZenohSettings
from plumbing.credentials import init
from plumbing.runtime import free_port
from tests import factories
from tests.conftest import ROOT

SECURED = ROOT / "deploy" / "process-compose.secured.yaml"


def test_credentials_are_private_and_the_dictionary_holds_each_role(tmp_path):
    files = init(tmp_path / "secrets")
    before = {role: load_credentials(path)["password"] for role, path in files.items()}
    assert sorted(files) == sorted(ROLES)
    assert (tmp_path / "secrets").stat().st_mode & 0o777 == 0o700
    users = (tmp_path / "secrets" / "users.txt").read_text().split()
    for role, path in files.items():
        assert path.stat().st_mode & 0o777 == 0o600
        creds = load_credentials(path)
        assert creds["user"] == role and f"{role}:{creds['password']}" in users and len(creds["password"]) >= 32
    assert (tmp_path / "secrets" / "users.txt").stat().st_mode & 0o777 == 0o600
    again = init(tmp_path / "secrets")  # fresh passwords every time
    assert all(load_credentials(again[role])["password"] != before[role] for role in ROLES)


def test_a_credentials_file_others_can_read_is_refused(tmp_path):
    path = tmp_path / "actor.json"
    path.write_text(json.dumps({"user": "actor", "password": "x"}))
    path.chmod(0o644)
    with pytest.raises(ValueError, match="readable by others.*0600"):
        load_credentials(path)
    path.chmod(0o600)
    path.write_text("{}")
    with pytest.raises(ValueError, match="expected"):
        load_credentials(path)


def _puts(acl: dict, role: str) -> set[str]:
    """The keys ``role`` may put (ingress) under ``acl``."""
    mine = {r for p in acl["policies"] if role in p["subjects"] for r in p["rules"]}
    return {k for r in acl["rules"] if r["id"] in mine and "put" in r["messages"] and "ingress" in r["flows"]
            for k in r["key_exprs"]}


def test_access_rules_deny_by_default_and_let_each_role_put_only_its_own_keys():
    acl, k = access_control("r1"), Keys("r1")
    assert acl["enabled"] and acl["default_permission"] == "deny"
    # every role by its user name; the router's (another host's router) and the hub's are the relay's
    assert {s["id"]: s.get("usernames") for s in acl["subjects"]} == {**{r: [r] for r in ROLES}, "hub": None}
    own = {k.root + "/metrics/*", k.root + "/heartbeat/*"}
    assert _puts(acl, "actor") == {k.root + "/traj/*", k.root + "/edges/*"} | own
    assert _puts(acl, "learner") == {k.weights()} | own
    assert _puts(acl, "spectral") == {k.weights("spectral")} | own
    assert _puts(acl, "probe") == set()
    assert all(r["permission"] == "allow" for r in acl["rules"])  # everything else falls to the default deny


def test_the_router_needs_its_dictionary_beside_its_credentials(tmp_path):
    files = init(tmp_path)
    router = ZenohSettings(mode="router", listen=("tcp/127.0.0.1:7447",), credentials=str(files["router"]),
                           run_id="r1")
    assert router._security()["access_control"] == access_control("r1")
    (tmp_path / "users.txt").chmod(0o644)
    with pytest.raises(ConfigError, match="users.txt.*0600"):
        router._security()


def _certificates(folder: Path) -> dict[str, Path]:
    """A CA and a router certificate for localhost and 127.0.0.1 it signed (openssl)."""
    def run(*args):
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True, timeout=60)
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
        "-subj", "/CN=eigenhrl test CA")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "router.key", "-out", "router.csr", "-subj", "/CN=localhost")
    (folder / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out",
        "router.pem", "-days", "1", "-extfile", "san.ext")
    return {name: folder / name for name in ("ca.pem", "router.pem", "router.key")}


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command to make certificates")
def test_tls_settings_make_an_encrypted_link_that_a_client_without_the_ca_cannot_open(tmp_path):
    certs = _certificates(tmp_path)
    endpoint = f"tls/localhost:{free_port()}"
    router = ZenohSettings(mode="router", listen=(endpoint,),
                           tls={"cert": str(certs["router.pem"]), "key": str(certs["router.key"])}).open()
    try:
        got: queue.Queue = queue.Queue()
        sub = router.declare_subscriber("t/x", lambda s: got.put(s.payload.to_bytes()))
        client = ZenohSettings(connect=(endpoint,), tls={"root_ca": str(certs["ca.pem"])}).open()
        deadline = time.monotonic() + 10
        while got.empty() and time.monotonic() < deadline:  # until the subscription has reached the client
            client.put("t/x", b"over tls")
            time.sleep(0.1)
        assert got.get(timeout=1) == b"over tls"
        client.close()
        with pytest.raises(Exception, match="(?i)unable to connect"):
            ZenohSettings(connect=(endpoint,)).open()
        sub.undeclare()
    finally:
        router.close()


def test_the_secured_profile_is_the_shipped_service_with_security_on():
    env = {"EIGENHRL_RUN_ID": "x"}
    shipped, secured = load(ROOT / "deploy" / "process-compose.yaml", env), load(SECURED, env)
    assert secured.order() == ["secrets", *shipped.order()]
    assert secured.processes["secrets"].command == "python -m plumbing.credentials init"
    roles = {"router": "router", "learner": "learner", "actor": "actor", "spectral": "spectral", "viewer": None}
    for name, plain in shipped.processes.items():
        safe = secured.processes[name]
        creds = {"EIGENHRL_ZENOH_CREDENTIALS": f"runs/x/secrets/{roles[name]}.json"} if roles[name] else {}
        assert safe.environment == {**plain.environment, **creds}, name
        extra = {"secrets": "process_completed_successfully"} if name == "router" else {}
        assert safe.depends_on == {**plain.depends_on, **extra}, name
        if plain.readiness is not None:
            assert safe.readiness.command == plain.readiness.command + " --credentials runs/x/secrets/probe.json"
        for field in ("command", "replicas", "restart", "backoff", "max_restarts", "exit_on_end", "signal",
                      "shutdown_timeout", "log_location", "disabled"):
            assert getattr(safe, field) == getattr(plain, field), (name, field)


def _probe(dep, *flags) -> int:
    return subprocess.run([sys.executable, "-m", "plumbing.probe", "learner", "--timeout", "1", *flags],
                          cwd=dep.folder, env=dep.env, capture_output=True, timeout=60).returncode


def _session(dep, role: str | None, credentials: Path | None = None):
    path = credentials or (dep.folder / "runs" / dep.run_id / "secrets" / f"{role}.json")
    return ZenohSettings(connect=(dep.env["EIGENHRL_ZENOH_CONNECT"],), credentials=str(path)).open()


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_secured_service_admits_only_its_own_processes_and_an_actor_cannot_publish_weights(tmp_path):
    dep = Deployment(tmp_path, doc=service_doc(SECURED), run_id="secured-test", processes=("actor",))
    keys = Keys(dep.run_id)
    with dep:
        dep.wait("the learner healthy (its probe authenticated)", lambda: dep.runner_events("healthy", "learner"), 180)
        dep.next_event("learner", "update", 0.0, 120, n=2)  # the actors' chunks reach it under the rules
        secrets = dep.folder / "runs" / dep.run_id / "secrets"
        assert all(p.stat().st_mode & 0o777 == 0o600 for p in secrets.iterdir())
        # without credentials, or with a wrong password, a client never opens a session: it cannot reach the learner
        wrong = tmp_path / "wrong.json"
        wrong.write_text(json.dumps({"user": "actor", "password": "guess"}))
        wrong.chmod(0o600)
        assert _probe(dep) == 2 and _probe(dep, "--credentials", str(wrong)) == 2
        with pytest.raises(Exception, match="(?i)unable to connect"):
            ZenohSettings(connect=(dep.env["EIGENHRL_ZENOH_CONNECT"],)).open()
        assert _probe(dep, "--credentials", str(secrets / "probe.json")) == 0
        assert _probe(dep, "--credentials", str(secrets / "actor.json")) == 1  # an actor may not ask health

        # an actor reaches the learner's weights, but weights it puts never reach anyone
        watcher, forger, learner = _session(dep, "actor"), _session(dep, "actor"), _session(dep, "learner")
        try:
            got: queue.Queue = queue.Queue()
            sub = watcher.declare_subscriber(keys.weights(), lambda s: got.put(s.payload.to_bytes()))
            now = [r.ok.payload.to_bytes() for r in watcher.get(keys.weights_now(), timeout=5) if r.ok is not None]
            assert len(now) == 1 and decode(now[0], expect=Weights).model.arch == "hierarchical"
            forged, control = (encode(factories.weights(version=v)) for v in (10**9 + 1, 10**9))
            versions: set[int] = set()

            def drain():  # the running learner's own broadcasts arrive here too
                while not got.empty():
                    versions.add(decode(got.get(), expect=Weights).version)

            # put until the control arrives: a fresh session's first puts may precede its routes on a busy host
            deadline = time.monotonic() + 30
            while 10**9 not in versions and time.monotonic() < deadline:
                forger.put(keys.weights(), forged)  # refused by the router, every time
                learner.put(keys.weights(), control)  # the control: the learner's role may put weights
                time.sleep(0.2)
                drain()
            for _ in range(5):
                forger.put(keys.weights(), forged)
            time.sleep(1.0)
            drain()
            assert 10**9 in versions and 10**9 + 1 not in versions  # the learner's role reached it, the actor's never
            sub.undeclare()
        finally:
            for s in (watcher, forger, learner):
                s.close()
        assert dep.stop() == 0


def test_routers_relay_between_each_other_and_know_the_hub_by_its_id():
    from protocol.access import RELAYED, hub_zid

    acl, k = access_control("r1"), Keys("r1")
    relay = next(p for p in acl["policies"] if "router" in p["subjects"])
    assert relay == {"rules": ["relay"], "subjects": ["router", "hub"]}
    rule = next(r for r in acl["rules"] if r["id"] == "relay")
    assert rule["key_exprs"] == [f"{k.root}/**"] and rule["messages"] == RELAYED  # the run's keys alone
    assert {"id": "hub", "zids": [hub_zid("r1")]} in acl["subjects"]
    assert hub_zid("r1") == hub_zid("r1") != hub_zid("r2") and len(hub_zid("r1")) == 32
    int(hub_zid("r1"), 16)  # a Zenoh id: hex


def test_every_hub_id_is_one_zenoh_accepts_even_where_the_hash_starts_with_zero():
    import hashlib

    import zenoh

    from protocol.access import hub_zid

    run_ids = [f"mesh-{i}" for i in range(200)]
    zero_led = [r for r in run_ids if hashlib.sha256(f"eigenhrl-hub/{r}".encode()).hexdigest().startswith("0")]
    assert zero_led  # the case that once broke the hub
    for run_id in zero_led[:3] + run_ids[:3]:
        config = zenoh.Config()
        config.insert_json5("id", f'"{hub_zid(run_id)}"')
        assert config.get_json("id") == f'"{hub_zid(run_id)}"'


@pytest.mark.parametrize("flags, message", [
    (["--hub", ""], "empty endpoint; set EIGENHRL_HUB_ENDPOINT"),
    (["--join", " "], "empty endpoint"),
    (["--hub", "tls/10.0.0.1:7448"], "must authenticate them; give --credentials"),
    (["--join", "tcp/10.0.0.1:7448", "--credentials", "c.json"], "leaves this host unencrypted"),
])
def test_a_hub_or_a_joining_router_needs_an_endpoint_credentials_and_tls(flags, message):
    from plumbing.router import build_parser, in_mesh
    from protocol.session import settings_from

    args = build_parser().parse_args(flags)
    with pytest.raises(ConfigError, match=message):
        in_mesh(settings_from(args, env={}, default_mode="router"), args.hub, args.join)


def test_the_hub_listens_on_loopback_and_its_endpoint_under_the_hubs_id():
    from plumbing.router import build_parser, in_mesh
    from protocol.access import hub_zid
    from protocol.session import settings_from

    args = build_parser().parse_args(["--hub", "tls/10.0.0.1:7448", "--credentials", "c.json", "--run-id", "r1"])
    hub = in_mesh(settings_from(args, env={}, default_mode="router"), args.hub, args.join)
    assert hub.listen == ("tcp/127.0.0.1:7447", "tls/10.0.0.1:7448") and hub.extra["id"] == hub_zid("r1")
    args = build_parser().parse_args(["--join", "tls/10.0.0.1:7448", "--credentials", "c.json"])
    spoke = in_mesh(settings_from(args, env={}, default_mode="router"), args.hub, args.join)
    assert spoke.connect == ("tls/10.0.0.1:7448",) and spoke.listen == ("tcp/127.0.0.1:7447",)
    assert "id" not in spoke.extra  # one hub per run; every other router takes a fresh id


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command to make certificates")
def test_hub_credentials_are_kept_and_a_copy_for_an_actor_host_is_checked(tmp_path):
    from plumbing.credentials import check, main, tls_for

    folder = tmp_path / "runs" / "r1" / "secrets"
    args = ["init", "--keep", "--tls-for", "tls/10.0.0.1:7448", "--run-id", "r1", "--runs", str(tmp_path / "runs")]
    assert main(args) == 0
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert {"ca.pem", "ca.key", "router.pem", "router.key", "actor.json", "users.txt"} <= set(before)
    assert all(p.stat().st_mode & 0o777 == 0o600 for p in folder.iterdir())
    assert main(args) == 0  # a restarted learner host keeps what the actor hosts hold copies of
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    text = subprocess.run(["openssl", "x509", "-in", str(folder / "router.pem"), "-noout", "-text"],
                          capture_output=True, text=True, check=True).stdout
    assert "IP Address:10.0.0.1" in text
    tls_for(folder, "tls/learner.example:7448")  # another address: a new certificate from the same CA
    assert (folder / "router.pem").read_bytes() != before["router.pem"]
    assert (folder / "ca.pem").read_bytes() == before["ca.pem"]
    assert check(folder) == []
    (folder / "ca.pem").unlink()
    (folder / "actor.json").chmod(0o644)
    problems = check(folder)
    assert any("ca.pem is missing" in p for p in problems) and any("actor.json is readable by others" in p
                                                                   for p in problems)
    assert main(["init", "--tls-for", "", "--run-id", "r1", "--runs", str(tmp_path / "runs")]) == 2


def test_the_send_stamp_rides_beside_the_frame():
    from protocol.stamps import send_stamp, sent_at

    assert sent_at(send_stamp(1234.5)) == 1234.5
    assert sent_at(None) is None and sent_at(b"") is None and sent_at(b"\x00" * 8) is None
    assert abs(sent_at(send_stamp()) - time.time()) < 5
