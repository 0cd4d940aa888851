"""Sharding a grid across processes and machines with ``torchrun`` (torch.distributed).

Every rank trains its share of the runs (run i goes to rank i mod world size);
the ranks then exchange their results and rank 0 writes the combined report.
The backend is gloo on the CPU and nccl when the runs train on CUDA.  Without
torchrun's environment (no WORLD_SIZE) the grid runs in this one process.
"""

from __future__ import annotations

import os

import torch.distributed as dist


class Sweep:
    """This process's place in a sweep: ``rank`` of ``world_size``."""

    def __init__(self, device: str = "cpu"):
        self.world_size = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if self.world_size > 1 and not dist.is_initialized():
            dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo")

    @property
    def is_leader(self) -> bool:
        return self.rank == 0

    def share(self, items: list) -> list:
        """The items this rank works on."""
        return items[self.rank::self.world_size]

    def gather(self, mine: list) -> list:
        """Every rank's ``mine``, back in the order of the list that :meth:`share` split."""
        if self.world_size == 1:
            return mine
        everyone = [None] * self.world_size
        dist.all_gather_object(everyone, mine)
        merged = []
        for index in range(max(len(part) for part in everyone)):
            merged.extend(part[index] for part in everyone if index < len(part))
        return merged

    def close(self) -> None:
        if dist.is_initialized():
            dist.destroy_process_group()
