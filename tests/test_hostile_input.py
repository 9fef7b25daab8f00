"""A flood of malformed frames on every topic, during training, from a client that is no eigenhrl process.

The small service of deploy/faults.py runs under the bundled runner; ``python -m plumbing.probe --fuzz`` puts
malformed frames on traj, edges, weights, metrics and heartbeat (under a foreign name and under a real
process' own key). Nothing may crash, every frame must be counted by reason by the topic's consumers, and no
valid chunk may go missing or be pushed out of a queue. bench/fuzz.py runs the same with 10,000 per topic.
"""

import time

import pytest

from deploy.faults import TOPICS, Deployment, crashes, fuzz, fuzz_counts

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

FRAMES = 1000  # per topic


def test_a_flood_of_malformed_frames_is_counted_and_displaces_nothing(tmp_path):
    with Deployment(tmp_path, run_id="hostile-test") as dep:
        dep.training(3, timeout=180)
        sent = {topic: fuzz(dep, topic, FRAMES)["sent"] for topic in TOPICS}
        dep.next_event("learner", "update", time.time(), 90, n=3)  # training went on through it
        assert dep.stop() == 0
    assert sent == dict.fromkeys(TOPICS, FRAMES)
    assert crashes(dep) == []
    counts = fuzz_counts(dep)
    for topic in TOPICS:
        c = counts[topic]
        assert c["counted"] == FRAMES, (topic, c)
        if topic != "weights":
            assert sum(c["by_reason"].values()) == FRAMES, (topic, c)  # by reason: the codec's error classes
    for actor, c in counts["weights"]["by_actor"].items():
        assert c["counted"] == sum(c["by_reason"].values()) == FRAMES, (actor, c)
        assert counts["weights"]["applied"][actor] >= 3  # and the real weights still got through
    traj = counts["traj"]
    assert traj["missing_seq"] == 0 and traj["queue_full"] == 0 and traj["trained"] > 0
    assert counts["edges"]["queue_full"] == 0 and counts["edges"]["accepted"] > 0
