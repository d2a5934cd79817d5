"""The processes of one command launched under ``torchrun`` (``torchrun --nnodes N --nproc-per-node G manilong
eval|generate ...``): which one this is, its deterministic share of the command's work, and the few collective
steps between them (a barrier, rank 0's word to the others, everyone's results to rank 0), over gloo.

Without torchrun (no ``WORLD_SIZE``) it is one rank of one and every collective step is a no-op, so the same code
runs single-process.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import timedelta
from typing import TypeVar

import torch
import torch.distributed as dist

T = TypeVar("T")

WAIT = timedelta(days=7)
"""how long a rank waits at a barrier for the slowest one: a rank's share of a full evaluation can finish hours
before its neighbours', and gloo's default is 30 min. A rank that fails ends the others through torchrun."""


@dataclass(frozen=True)
class Ranks:
    """This process's place among the command's processes."""

    world: int = 1
    rank: int = 0
    local_rank: int = 0
    local_world: int = 1
    """the processes on this machine (torchrun's ``--nproc-per-node``)"""

    @classmethod
    def from_env(cls) -> Ranks:
        """From torchrun's environment variables (one rank of one without them)."""
        env = os.environ
        return cls(
            int(env.get("WORLD_SIZE", "1")),
            int(env.get("RANK", "0")),
            int(env.get("LOCAL_RANK", "0")),
            int(env.get("LOCAL_WORLD_SIZE", "1")),
        )

    @property
    def main(self) -> bool:
        return self.rank == 0

    def share(self, items: Sequence[T]) -> list[T]:
        """This rank's items: every ``world``-th from its rank on, so every rank's share is fixed by the items alone
        (a rerun gives each rank the same share, whatever the others finished)."""
        return list(items[self.rank :: self.world])

    def cuda_device(self) -> int | None:
        """The CUDA device this rank works on (its local rank, round the machine's devices), or None without
        CUDA."""
        if not torch.cuda.is_available():
            return None
        return self.local_rank % torch.cuda.device_count()

    def barrier(self) -> None:
        if self.world > 1:
            dist.barrier()

    def from_main(self, value: T) -> T:
        """Rank 0's ``value``, on every rank."""
        if self.world == 1:
            return value
        box = [value]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def gather(self, value: T) -> list[T] | None:
        """Every rank's ``value`` in rank order, on rank 0 (None on the others)."""
        if self.world == 1:
            return [value]
        out = [None] * self.world if self.main else None
        dist.gather_object(value, out, dst=0)
        return out

    def on_main(self, fn: Callable[[], T]) -> T:
        """``fn()`` run on rank 0 only, its result (or its error, raised again) on every rank."""
        result, error = None, None
        if self.main:
            try:
                result = fn()
            except Exception as err:  # the other ranks raise it too instead of waiting for rank 0
                error = err
        result, error = self.from_main((result, error))
        if error is not None:
            raise error
        return result


@contextmanager
def process_group() -> Iterator[Ranks]:
    """This command's ``Ranks``, with the gloo process group joined for its duration when there are several."""
    ranks = Ranks.from_env()
    if ranks.world == 1 or dist.is_initialized():
        yield ranks
        return
    dist.init_process_group("gloo", timeout=WAIT)
    try:
        yield ranks
    finally:
        dist.destroy_process_group()
