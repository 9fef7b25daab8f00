"""deploy/procfs.py reads what a process holds from /proc: its memory and descriptors follow what it does."""

import os

from deploy.procfs import group_members, opened, sample, slope


def test_descriptors_and_memory_follow_what_the_process_holds(tmp_path):
    before = sample(os.getpid())
    files = [open(tmp_path / f"f{i}", "w") for i in range(7)]
    block = bytearray(64 * 2 ** 20)  # zero-filled, so every page is touched
    during = sample(os.getpid())
    for f in files:
        f.close()
    after = sample(os.getpid())
    assert during["fds"] == before["fds"] + 7 and after["fds"] == before["fds"]
    assert opened(before["fd_kinds"], during["fd_kinds"]) == {str(tmp_path / f"f{i}"): 1 for i in range(7)}
    assert opened(during["fd_kinds"], after["fd_kinds"]) == {str(tmp_path / f"f{i}"): -1 for i in range(7)}
    assert during["rss_kb"] - before["rss_kb"] >= 60 * 1024
    assert len(block) and during["threads"] >= 1


def test_a_gone_process_samples_as_none_and_a_group_lists_its_members():
    assert sample(2 ** 22 + 1) is None  # above the kernel's pid_max limit: never a live pid
    assert os.getpid() in group_members(os.getpgid(0))


def test_the_slope_is_least_squares():
    assert slope([0, 1, 2, 3], [1.0, 3.0, 5.0, 7.0]) == 2.0
    assert slope([0, 1, 2], [0.0, 1.0, 0.0]) == 0.0  # a bump, no trend
    assert slope([1], [1.0]) != slope([1], [1.0])  # nan: no line through one point


def test_sockets_and_pipes_are_counted_by_kind_not_by_inode():
    import socket

    before = sample(os.getpid())["fd_kinds"]
    r, w = os.pipe()
    pair = socket.socketpair()
    try:
        assert opened(before, sample(os.getpid())["fd_kinds"]) == {"pipe": 2, "socket": 2}
    finally:
        os.close(r)
        os.close(w)
        for s in pair:
            s.close()
