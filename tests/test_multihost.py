"""A run across two hosts: the learner host and an actor host in two network namespaces, joined by a veth pair.

Each host runs its own deploy file (deploy/learner-host.yaml, deploy/actor-host.yaml) under the bundled
runner, inside its namespace (deploy/netns.py): a hub router, the learner and the spectral worker in one, a
router that joins the hub over TLS and two actors in the other. The run trains, then the link goes down for
5 s and comes back. Needs root and ip netns; without them every test here is skipped, naming what is missing.
"""

import shutil
import time

import pytest

from deploy import netns
from deploy.faults import Deployment, service_doc
from tests.conftest import ROOT
from tests.test_integration import _leftovers

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

LEARNER_HOST, ACTOR_HOST = ROOT / "deploy" / "learner-host.yaml", ROOT / "deploy" / "actor-host.yaml"
ACTORS = ("b-actor-0", "b-actor-1")  # EIGENHRL_HOST_ID=b
LOGS = ("actor-0", "actor-1")  # their logs on the actor host, by replica
OUTAGE_S = 5


@pytest.fixture(scope="module")
def hosts():
    lacking = netns.missing()
    if lacking:
        pytest.skip(f"the namespace test needs {lacking}")
    with netns.TwoHosts() as two:
        yield two


@pytest.fixture(scope="module")
def mesh(hosts, tmp_path_factory):
    """Both hosts' services, running and training; stopped (actor host first) and cleaned up however it ends."""
    import yaml

    run_id = f"mesh-{hosts.learner}"
    env = {"EIGENHRL_HUB_ENDPOINT": f"tls/{hosts.learner_address}:7448", "EIGENHRL_HOST_ID": "b"}
    learner = Deployment(tmp_path_factory.mktemp("learner-host"), env, service_doc(LEARNER_HOST), run_id,
                         prefix=tuple(hosts.command(hosts.learner, [])))
    actor = Deployment(tmp_path_factory.mktemp("actor-host"), env, yaml.safe_load(ACTOR_HOST.read_text()), run_id,
                       prefix=tuple(hosts.command(hosts.actor, [])))
    try:
        with learner:
            secrets = learner.folder / "runs" / run_id / "secrets"
            learner.wait("the learner host's credentials and certificate", lambda: (secrets / "router.pem").exists()
                         and learner.runner_events("healthy", "router"), 60)
            # what an operator copies to each actor host (scp -rp)
            shutil.copytree(secrets, actor.folder / "runs" / run_id / "secrets")
            with actor:
                learner.wait("the learner", lambda: learner.runner_events("healthy", "learner"), 90)
                yield learner, actor
    finally:
        actor.stop()
        learner.stop()


def _stopped(dep: Deployment, log: str) -> dict:
    return dep.wait(f"{log}'s stopped line", lambda: (dep.events(log, "stopped") or [None])[-1], 30)


def test_actors_on_another_host_train_the_learner_and_a_link_outage_is_survived_and_counted(hosts, mesh):
    learner, actor = mesh
    first = learner.next_event("learner", "update", 0.0, 120, n=3)
    joined = {e["actor"] for e in learner.events("learner", "actor_joined")}
    assert joined == set(ACTORS)  # their liveliness tokens crossed the hosts
    for log in LOGS:  # and the learner's weights reached both
        actor.wait(f"{log} applying a version", lambda log=log: [
            e for e in actor.events(log, "applied") if e["version"] >= first["version"]], 60)

    hosts.link(False)
    down = time.time()
    time.sleep(OUTAGE_S)
    hosts.link(True)
    up = time.time()
    # the link was down: no update in the outage (but for one on what had arrived just before it)
    assert [u for u in learner.events("learner", "update", down + 1.0) if u["ts"] < up] == []
    # training resumes on chunks sent after the link came back
    after = learner.next_event("learner", "update", up, 120, n=3)
    assert after["version"] >= first["version"] + 3
    for log in LOGS:
        actor.wait(f"{log} applying a version after the outage", lambda log=log: [
            e for e in actor.events(log, "applied", up) if e["version"] >= after["version"]], 60)

    # stop the actors first, so that everything they sent has arrived (or never will) when the learner stops
    assert actor.stop() == 0
    sent = {log: _stopped(actor, log)["chunks_sent"] for log in LOGS}
    time.sleep(1)
    assert learner.stop() == 0
    stopped = _stopped(learner, "learner")
    # every chunk sent arrived or is counted missing; every chunk that arrived was trained on or dropped by reason
    assert stopped["received"] + stopped.get("missing_seq", 0) == sum(sent.values()), (stopped, sent)
    dropped = {k: v for k, v in stopped.items() if k.startswith("dropped_") and v}
    assert stopped.get("trained", 0) + sum(dropped.values()) == stopped["received"], stopped
    assert stopped.get("dropped_malformed", 0) == 0 and stopped.get("dropped_wrong_source", 0) == 0
    # nothing crashed or was restarted on either host: the outage was ridden through, not restarted through
    for dep in (learner, actor):
        assert dep.runner_events("restarting") == [], dep.tails()
    sessions = [(round(e["ts"] - down, 1), e["connected"]) for e in learner.events("router", "sessions", down - 3)]
    print(f"\noutage {up - down:.1f} s: sent {sum(sent.values())}, received {stopped['received']}, "
          f"missing {stopped.get('missing_seq', 0)}, trained {stopped.get('trained', 0)}, dropped {dropped}; "
          f"the hub's sessions from the outage on (s, count): {sessions}")
    assert _leftovers(learner.run_id) == []
