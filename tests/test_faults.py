"""Recovery from every single fault, injected through the bundled runner into a small service (deploy/faults.py).

One service (the shipped deploy file and its restart policies, on the n=8 deterministic room) runs for the
module, and each test injects one fault and asserts what recovering from it means. Every wait has a hard
timeout; how long a recovery takes is measured by bench/faults.py, not asserted here.
"""

import time

import pytest

from deploy.faults import ACTORS, CHECKPOINT_EVERY, Deployment, applied_versions, crashes, kill_actor, kill_learner, \
    kill_router, kill_spectral, stop_learner, versions_rise
from tests.test_integration import _leftovers

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    dep = Deployment(tmp_path_factory.mktemp("faults"), run_id="faults-test")
    with dep:
        dep.training(3, timeout=180)
        yield dep


def _trains_on(dep, updates=3):
    """The learner goes on updating: ``updates`` more from now (FaultTimeout otherwise)."""
    return dep.next_event("learner", "update", time.time(), 90, n=updates)


def test_an_actor_killed_with_9_is_restarted_and_rejoins(service):
    row = kill_actor(service, "actor-0")
    incarnations = [e["incarnation"] for e in service.events("actor-0", "ready")]
    assert len(incarnations) == 2 and incarnations[0] != incarnations[1]
    assert applied_versions(service, "actor-0")[-1]  # the new incarnation took the current weights and acts
    assert row["token_s"] is not None and versions_rise(service)
    _trains_on(service)


def test_a_learner_killed_with_9_resumes_and_the_actors_versions_only_rise(service):
    row = kill_learner(service, phase=2)  # two or more updates past its last checkpoint
    assert 0 < row["updates_lost"] <= CHECKPOINT_EVERY
    # the resumed weights go out under a version above every one sent before the kill, and no version is reused
    assert row["resumed_version"] > row["version_before"] and row["reused_versions"] == 0
    after = service.events("learner", "update", row["at"])
    assert all(u["versions_used"] == [u["version"] - 1] for u in after)  # on-policy: chunks of lost versions dropped
    assert versions_rise(service)
    for actor in ACTORS:  # every actor follows the new learner
        assert applied_versions(service, actor)[-1][-1] > row["version_before"]
    _trains_on(service)


def test_a_router_killed_with_9_is_restarted_and_everyone_reconnects(service):
    row = kill_router(service)  # waits for both actors' weights, the spectral worker's edges and the learner's updates
    assert row["sessions_after"] >= 4  # learner, spectral worker and both actors are back on the router
    assert row["updates_lost"] == 0 and versions_rise(service)
    _trains_on(service)


def test_a_spectral_worker_killed_with_9_resumes_from_its_checkpoint(service):
    untrained = service.events("spectral", "eval")[0]["mean_score"]
    service.wait("a spectral score above the untrained one", lambda: [
        e for e in service.events("spectral", "eval") if e["mean_score"] > untrained + 0.1], 120)
    row = kill_spectral(service)
    assert 0 < row["resumed_iteration"] <= row["iteration_before"] <= row["resumed_iteration"] + 20
    scores = {e["iteration"]: e["mean_score"] for e in service.events("spectral", "eval")}
    assert row["score_resumed"] == scores[row["resumed_iteration"]]  # the checkpoint's network, not a new one
    assert row["score_after"] > row["score_untrained"]
    assert row["published_version"] >= row["version_before"]  # the same weights again, or a version above


def test_a_learner_stopped_for_30_s_goes_on_without_deadlock(service):
    row = stop_learner(service, seconds=30)
    assert not row["restarted"] and row["actors_applied_after"] and row["updates_lost"] == 0
    assert versions_rise(service)
    _trains_on(service)


def test_after_every_fault_the_service_stops_cleanly(service):
    # what exited before the shutdown is what was killed, once each; nothing else crashed
    assert sorted(e["process"] for e in crashes(service)) == ["actor-0", "learner", "router", "spectral"]
    assert service.stop() == 0
    assert [e for e in service.runner_events("kill")] == []  # every process stopped on SIGTERM in time
    assert _leftovers(service.run_id) == []
