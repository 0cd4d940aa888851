"""Sharding a grid across processes and machines with ``torchrun`` (torch.distributed).

Every rank trains its share of the runs (run i goes to rank i mod world size);
the ranks then exchange their results and rank 0 writes the combined report.
The backend is gloo on the CPU and nccl when the runs train on CUDA.  Without
torchrun's environment (no WORLD_SIZE) the grid runs in this one process.

The ranks must meet within ``LEAKYRNN_JOIN_TIMEOUT`` seconds (default 120): a rank
started without its peers (torchrun's variables set by hand, a peer that crashed)
stops with a ``ValueError`` saying so instead of waiting for ever.
"""

from __future__ import annotations

import os
import socket
import time
from datetime import timedelta

import torch.distributed as dist


def environment_int(name: str, default: int, low: int) -> int:
    """The integer in the environment variable ``name`` (``default`` if unset), at least ``low``."""
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low:
        raise ValueError(f"environment variable {name}={text!r}: expected an integer >= {low} "
                         f"(torchrun sets it; unset it to run in one process)")
    return value


class Sweep:
    """This process's place in a sweep: ``rank`` of ``world_size``."""

    def __init__(self, device: str = "cpu"):
        self.world_size = environment_int("WORLD_SIZE", 1, 1)
        self.rank = environment_int("RANK", 0, 0)
        if self.rank >= self.world_size:
            raise ValueError(f"environment variable RANK={self.rank} must be below WORLD_SIZE={self.world_size}")
        if self.world_size > 1 and not dist.is_initialized():
            self._join(device)

    def _join(self, device: str) -> None:
        """Meet the other ranks at MASTER_ADDR:MASTER_PORT (torch's env:// rendezvous) within the timeout."""
        timeout = environment_int("LEAKYRNN_JOIN_TIMEOUT", 120, 1)
        address = os.environ.get("MASTER_ADDR", "")
        port = environment_int("MASTER_PORT", 0, 1)
        if not address or not port:
            raise ValueError(f"WORLD_SIZE={self.world_size} but MASTER_ADDR/MASTER_PORT are not set: "
                             f"start the ranks with torchrun")
        failure = (f"rank {self.rank} of WORLD_SIZE={self.world_size} met no peers at {address}:{port} within "
                   f"{timeout} s (LEAKYRNN_JOIN_TIMEOUT); start every rank with torchrun")
        hosts_store = self.rank == 0 and os.environ.get("TORCHELASTIC_USE_AGENT_STORE") != "True"
        if not hosts_store:  # wait for the store quietly (torch's client logs every failed try)
            deadline = time.monotonic() + timeout
            while True:
                try:
                    socket.create_connection((address, port), timeout=1).close()
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise ValueError(failure) from None
                    time.sleep(0.2)
        try:
            store, rank, world_size = next(dist.rendezvous("env://", timeout=timedelta(seconds=timeout)))
        except dist.DistError:
            raise ValueError(failure) from None
        dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo",
                                store=dist.PrefixStore("default_pg", store), rank=rank, world_size=world_size)

    @property
    def is_leader(self) -> bool:
        return self.rank == 0

    def share(self, items: list) -> list:
        """The items this rank works on."""
        return items[self.rank::self.world_size]

    def leaders(self, value):
        """Rank 0's ``value`` on every rank (a choice such as a fresh folder's name, made once)."""
        if self.world_size == 1:
            return value
        chosen = [value]
        dist.broadcast_object_list(chosen, src=0)
        return chosen[0]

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
