"""Worker pools end with the command that started them: a killed ``manilong eval`` left its workers running their
queued episodes for 13-23 CPU minutes."""

import os
import subprocess
import sys
import time
from concurrent.futures import wait
from pathlib import Path

import pytest

from manilong_ms.pools import PARENT_POLL_SECONDS, spawn_pool

PARENT = """
import os, time
from manilong_ms.pools import spawn_pool
pool = spawn_pool(1)
print(pool.submit(os.getpid).result(), flush=True)
pool.submit(time.sleep, 120)
time.sleep(120)
"""


def _running(pid: int) -> bool:
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has ended, its reaper aside
    except FileNotFoundError:
        return False


def test_a_worker_exits_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
        assert worker != parent.pid and _running(worker)
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10 * PARENT_POLL_SECONDS + 5
        while _running(worker) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _running(worker), "the worker kept running its queued job after its parent was killed"
    finally:
        parent.kill()


def test_leaving_the_pool_on_an_error_cancels_the_jobs_not_started():
    with pytest.raises(RuntimeError, match="stop"), spawn_pool(1) as pool:
        first = pool.submit(os.getpid)
        first.result()
        queued = [pool.submit(time.sleep, 0.5) for _ in range(8)]
        raise RuntimeError("stop")
    wait(queued, timeout=30)  # the pool's manager thread cancels them
    assert sum(f.cancelled() for f in queued) >= 5, "the queued jobs ran on after the error"
