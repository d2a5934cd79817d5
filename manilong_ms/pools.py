"""Pools of spawned worker processes that end with the process that started them (``spawn_pool``): evaluation
episodes, demo generation and motion planning run in them, and a killed or interrupted command leaves none
running its queued jobs."""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

PARENT_POLL_SECONDS = 1.0


def _exit_with(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_SECONDS)
    os._exit(1)  # the parent is gone (a worker is re-parented): its jobs have no one to report to


def _init_worker(parent: int, initializer: Callable | None, initargs: tuple) -> None:
    threading.Thread(target=_exit_with, args=(parent,), daemon=True, name="exit-with-parent").start()
    if initializer is not None:
        initializer(*initargs)


class _Pool(ProcessPoolExecutor):
    def __exit__(self, exc_type, exc_val, exc_tb) -> bool:
        # an error or an interrupt in the parent cancels the queued jobs instead of waiting for all of them
        self.shutdown(wait=exc_type is None, cancel_futures=exc_type is not None)
        return False


def spawn_pool(workers: int, initializer: Callable | None = None, initargs: tuple = ()) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes, each running ``initializer(*initargs)`` first.
    A worker exits within ``PARENT_POLL_SECONDS`` of its parent's end, killed or not, and leaving the pool's
    ``with`` block on an exception cancels the jobs not yet started."""
    return _Pool(
        workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(os.getpid(), initializer, initargs),
    )
