import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from deploy.compose import ComposeError, load
from tests.conftest import ROOT

pytestmark = pytest.mark.timeout(120)


def _write(tmp_path, doc) -> Path:
    path = tmp_path / "pc.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_the_shipped_file_is_accepted():
    project = load(ROOT / "deploy" / "process-compose.yaml", {"EIGENHRL_RUN_ID": "x"})
    assert project.order() == ["router", "learner", "actor", "spectral"]
    assert project.processes["spectral"].depends_on == {"router": "process_healthy"}
    assert project.processes["actor"].replicas == 2
    assert project.processes["learner"].depends_on == {"router": "process_healthy"}
    assert project.processes["viewer"].disabled
    assert project.processes["router"].log_location == "runs/x/logs/router.log"


def test_named_processes_start_with_their_dependencies_only():
    project = load(ROOT / "deploy" / "process-compose.yaml", {"EIGENHRL_RUN_ID": "x"})
    assert project.order(("actor",)) == ["router", "learner", "actor"]
    assert project.order(("spectral", "learner")) == ["router", "spectral", "learner"]
    assert project.order(("viewer",)) == ["viewer"]  # named, a disabled process starts
    with pytest.raises(ComposeError, match="no process named 'actors'"):
        project.order(("actors",))


@pytest.mark.slow
def test_check_names_a_missing_process():
    out = subprocess.run([sys.executable, "-m", "deploy", "check", "learner", "nope"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "no process named 'nope'" in out.stderr
    out = subprocess.run([sys.executable, "-m", "deploy", "check", "-f", "deploy/process-compose.yaml", "learner"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "ok (router, learner)" in out.stdout


@pytest.mark.parametrize("doc, message", [
    ({"processes": {"a": {"command": "true", "watch": []}}}, "processes.a: watch not supported"),
    ({"processes": {"a": {"command": "true"}}, "shell": {}}, "shell not supported"),
    ({"processes": {"a": {"command": "true", "readiness_probe": {"http_get": {}}}}}, "http_get not supported"),
    ({"processes": {"a": {"command": "true", "depends_on": {"b": {"condition": "process_started"}}}}},
     "unknown process 'b'"),
    ({"processes": {"a": {"command": "true", "depends_on": {"a": {}}}}}, "cycle"),
    ({"processes": {"a": {"command": "true", "availability": {"restart": "sometimes"}}}}, "restart"),
    ({"processes": {"a": {"command": "true"},
                    "b": {"command": "true", "depends_on": {"a": {"condition": "process_healthy"}}}}},
     "no readiness_probe"),
    ({"processes": {}}, "no processes"),
])
def test_unsupported_or_inconsistent_files_are_refused(tmp_path, doc, message):
    with pytest.raises(ComposeError, match=message):
        load(_write(tmp_path, doc), {})


def test_env_expansion_like_process_compose(tmp_path):
    doc = {"processes": {"a": {"command": "echo $$HOME ${NAME} $NAME $MISSING."}}}
    assert load(_write(tmp_path, doc), {"NAME": "n"}).processes["a"].command == "echo $HOME n n ."


def _up(tmp_path, doc, timeout=60, signal_after=None):
    path = _write(tmp_path, doc)
    proc = subprocess.Popen([sys.executable, "-m", "deploy", "up", "-f", str(path)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            env={**os.environ, "EIGENHRL_RUN_ID": "t"})
    try:
        if signal_after is not None:
            signal_after(proc)
        out, _ = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    events = [json.loads(line) for line in out.splitlines() if line.startswith('{"ts"')]
    return proc.returncode, events, out


@pytest.mark.slow
def test_order_health_replicas_and_exit_on_end(tmp_path):
    doc = {"processes": {
        "first": {"command": "sleep 0.5; touch ready; sleep 30",
                  "readiness_probe": {"exec": {"command": "test -f ready"}, "period_seconds": 0.2}},
        "second": {"command": "echo replica=$$PC_REPLICA_NUM >> seen; sleep 30", "replicas": 2,
                   "depends_on": {"first": {"condition": "process_healthy"}}},
        "last": {"command": "sleep 1", "depends_on": {"second": {"condition": "process_started"}},
                 "availability": {"exit_on_end": True}},
    }}
    code, events, out = _up(tmp_path, doc)
    assert code == 0, out
    started = [e["process"] for e in events if e["event"] == "started"]
    assert started[0] == "first" and set(started[1:3]) == {"second-0", "second-1"} and started[3] == "last"
    healthy_at = next(e["ts"] for e in events if e["event"] == "healthy")
    assert all(e["ts"] >= healthy_at for e in events if e["event"] == "started" and e["process"] != "first")
    assert sorted((tmp_path / "seen").read_text().split()) == ["replica=0", "replica=1"]
    stopped = [e["process"] for e in events if e["event"] == "stopped"]
    assert stopped.index("second-0") < stopped.index("first")  # dependents stop first


@pytest.mark.slow
def test_restart_on_failure_with_backoff_then_give_up(tmp_path):
    doc = {"processes": {"flaky": {"command": "echo run >> runs.txt; exit 3",
                                   "availability": {"restart": "on_failure", "backoff_seconds": 0.3,
                                                    "max_restarts": 2}}}}
    code, events, out = _up(tmp_path, doc)
    assert code == 1
    assert (tmp_path / "runs.txt").read_text().split() == ["run"] * 3
    assert [e["event"] for e in events].count("restarting") == 2


@pytest.mark.slow
def test_sigterm_stops_everything_including_grandchildren(tmp_path):
    doc = {"processes": {"parent": {"command": "trap '' TERM; sleep 300 & echo $$! > child.pid; wait",
                                    "shutdown": {"signal": 15, "timeout_seconds": 1}}}}

    def stop_soon(proc):
        deadline = time.monotonic() + 20
        while not (tmp_path / "child.pid").exists():
            assert time.monotonic() < deadline
            time.sleep(0.1)
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
    code, events, _ = _up(tmp_path, doc, signal_after=stop_soon)
    child = int((tmp_path / "child.pid").read_text())
    time.sleep(0.2)
    assert not Path(f"/proc/{child}").exists() or "zombie" in Path(f"/proc/{child}/status").read_text().lower()
    assert any(e["event"] == "kill" for e in events)  # both ignore SIGTERM, so the group was killed after 1 s


@pytest.mark.slow
def test_check_command(tmp_path):
    out = subprocess.run([sys.executable, "-m", "deploy", "check", "-f", str(ROOT / "deploy" / "process-compose.yaml")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "router, learner, actor" in out.stdout
    bad = _write(tmp_path, {"processes": {"a": {"command": "x", "is_daemon": True}}})
    out = subprocess.run([sys.executable, "-m", "deploy", "check", "-f", str(bad)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "is_daemon not supported" in out.stderr


def test_the_viewer_process_is_off_by_default_on_loopback_and_where_processes_stream():
    from deploy.viewer import VIEWER, grpc_url, ports
    from plumbing.telemetry import DEFAULT_URL, parse_sink

    project = load(ROOT / "deploy" / "process-compose.yaml", {"EIGENHRL_RUN_ID": "x"})
    viewer = project.processes[VIEWER]
    assert viewer.disabled and VIEWER not in project.order()  # the main job does not start it
    assert "--bind 127.0.0.1" in viewer.command and not viewer.depends_on
    grpc, web = ports(viewer.command)
    assert grpc_url(grpc) == DEFAULT_URL and web == 9090  # `--view` streams where `connect` goes by default
    assert parse_sink(f"save+connect={grpc_url(grpc)}") == (True, DEFAULT_URL)


def test_view_opens_every_recording_of_a_run_the_learners_first(tmp_path, capsys):
    from deploy.viewer import view, view_command

    for name in ("actor-0.rrd", "learner.restart1.rrd", "learner.rrd", "spectral.rrd"):
        (tmp_path / name).write_bytes(b"")
    command = view_command(tmp_path, web=False, grpc_port=1, web_port=2)
    assert [Path(c).name for c in command[1:]] == ["learner.restart1.rrd", "learner.rrd", "actor-0.rrd",
                                                   "spectral.rrd"]
    web = view_command(tmp_path, web=True, grpc_port=7001, web_port=7002)
    assert web[1:8] == ["--serve-web", "--bind", "127.0.0.1", "--port", "7001", "--web-viewer-port", "7002"]
    assert view(tmp_path / "nope", web=False, grpc_port=1, web_port=2) == 2
    assert "no such folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert view(tmp_path / "empty", web=True, grpc_port=1, web_port=2, dry_run=True) == 2
    assert "holds no .rrd file" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the viewer's --save file, cut by its SIGTERM
def test_up_view_streams_every_process_to_the_viewer_and_still_saves(tmp_path, port):
    """`up --view` starts the viewer process first and points every process at it: what the viewer received and
    what each process saved both hold the router's series."""
    from plumbing.recordings import read_scalars
    from plumbing.runtime import free_port

    grpc = free_port()
    doc = {"processes": {
        "router": {"command": f"python -m plumbing.router --listen tcp/127.0.0.1:{port} --metrics-every 0.2"},
        # a gRPC proxy that keeps what it receives, on the port the file names (as the shipped viewer's)
        "viewer": {"command": f"rerun --serve-grpc --bind 127.0.0.1 --port {grpc} --save {tmp_path}/seen.rrd",
                   "disabled": True},
    }}

    def stop_soon(proc):
        deadline = time.monotonic() + 30
        while not (tmp_path / "runs" / "t" / "router.rrd").exists():
            assert time.monotonic() < deadline
            time.sleep(0.2)
        time.sleep(3)
        proc.send_signal(signal.SIGTERM)
    path = _write(tmp_path, doc)
    proc = subprocess.Popen([sys.executable, "-m", "deploy", "up", "--view", "--window", "web", "-f", str(path)],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env={**os.environ, "EIGENHRL_RUN_ID": "t",
                                                         "PYTHONPATH": str(ROOT)})
    try:
        stop_soon(proc)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, out
    assert f"viewer: open http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy" in out
    started = [json.loads(line)["process"] for line in out.splitlines()
               if line.startswith('{"ts"') and '"event":"started"' in line]
    assert started == ["viewer", "router"]
    saved = read_scalars(tmp_path / "runs" / "t" / "router.rrd")["router/sessions_connected"]
    seen = read_scalars(tmp_path / "seen.rrd")["router/sessions_connected"]
    assert len(saved) >= 3 and len(seen) >= 3


HOSTS_ENV = {"EIGENHRL_RUN_ID": "x", "EIGENHRL_HUB_ENDPOINT": "tls/10.0.0.1:7448"}


def test_the_host_files_are_accepted():
    learner = load(ROOT / "deploy" / "learner-host.yaml", HOSTS_ENV)
    actor = load(ROOT / "deploy" / "actor-host.yaml", HOSTS_ENV)
    assert learner.order() == ["secrets", "router", "learner", "spectral"]
    assert actor.order() == ["secrets", "router", "actor"]
    assert actor.processes["actor"].replicas == 2
    assert actor.processes["actor"].depends_on == {"router": "process_healthy"}
    assert learner.processes["router"].command == 'python -m plumbing.router --hub "tls/10.0.0.1:7448"'
    assert actor.processes["router"].command == 'python -m plumbing.router --join "tls/10.0.0.1:7448"'
    # the actor host's router is ready once the learner answers through it
    assert actor.processes["router"].readiness.command.startswith("python -m plumbing.probe learner ")
    # each replica names itself after its host, unique across hosts
    assert actor.processes["actor"].command == \
        'python -m actors --actor-id "${EIGENHRL_HOST_ID:-$(hostname)}-actor-${PC_REPLICA_NUM}"'


def test_the_host_files_run_the_secured_profiles_processes_with_the_hub_and_tls_added():
    secured = load(ROOT / "deploy" / "process-compose.secured.yaml", HOSTS_ENV).processes
    learner = load(ROOT / "deploy" / "learner-host.yaml", HOSTS_ENV).processes
    actor = load(ROOT / "deploy" / "actor-host.yaml", HOSTS_ENV).processes
    secrets = "runs/x/secrets"
    same = ("readiness", "restart", "backoff", "max_restarts", "exit_on_end", "signal", "shutdown_timeout",
            "log_location", "disabled", "replicas")
    for host, name, env, depends in [
        (learner, "learner", {}, None), (learner, "spectral", {}, None),
        (learner, "router", {"EIGENHRL_ZENOH_TLS_CERT": f"{secrets}/router.pem",
                             "EIGENHRL_ZENOH_TLS_KEY": f"{secrets}/router.key"}, None),
        (actor, "router", {"EIGENHRL_ZENOH_TLS_ROOT_CA": f"{secrets}/ca.pem"}, None),
        (actor, "actor", {}, {"router": "process_healthy"}),
    ]:
        proc, ref = host[name], secured[name]
        assert proc.environment == {**ref.environment, **env}, name
        assert proc.depends_on == (depends or ref.depends_on), name
        for field in same:
            if not (host is actor and name == "router" and field == "readiness"):
                assert getattr(proc, field) == getattr(ref, field), (name, field)
    assert learner["learner"].command == secured["learner"].command
    assert learner["secrets"].command == 'python -m plumbing.credentials init --keep --tls-for "tls/10.0.0.1:7448"'
    assert actor["secrets"].command == "python -m plumbing.credentials check"


@pytest.mark.parametrize("name, flag", [("learner-host", "--hub"), ("actor-host", "--join")])
def test_the_hosts_routers_reach_each_other_only_over_tls_with_credentials(name, flag):
    """The settings each host's router runs with: the remote endpoint is TLS, every session authenticates."""
    from plumbing.router import build_parser, in_mesh
    from protocol.session import settings_from

    router = load(ROOT / "deploy" / f"{name}.yaml", HOSTS_ENV).processes["router"]
    assert "plaintext" not in router.command.lower() and not any("PLAINTEXT" in k for k in router.environment)
    args = build_parser().parse_args([flag, "tls/10.0.0.1:7448"])
    settings = in_mesh(settings_from(args, env={**HOSTS_ENV, **router.environment}, default_mode="router"),
                       args.hub, args.join)
    remote = [ep for ep in (*settings.listen, *settings.connect) if not ep.startswith("tcp/127.0.0.1")]
    assert remote == ["tls/10.0.0.1:7448"] and settings.credentials == "runs/x/secrets/router.json"
    assert settings.tls == ({"cert": "runs/x/secrets/router.pem", "key": "runs/x/secrets/router.key"}
                            if flag == "--hub" else {"root_ca": "runs/x/secrets/ca.pem"})


def test_the_namespace_test_names_what_a_machine_lacks(monkeypatch):
    """Where the multi-host test cannot run it is skipped with this reason (tests/test_multihost.py)."""
    from deploy import netns

    monkeypatch.setattr(netns.os, "geteuid", lambda: 1000)
    assert netns.missing().startswith("root") and "uid 1000" in netns.missing()
    monkeypatch.setattr(netns.os, "geteuid", lambda: 0)
    monkeypatch.setattr(netns.shutil, "which", lambda name: None)
    assert netns.missing() == "the ip command (iproute2)" and netns.netem_missing() == "the tc command (iproute2)"
