"""A sampler whose order and per-sample random seeds depend only on (seed, epoch).

Every item it yields is ``(index, sample_seed)``: the dataset draws its crop and
augmentation from ``sample_seed``, so a run is reproducible whatever the number of
workers, and a run resumed from a checkpoint replays the same epochs as an uninterrupted
one. Under DDP it shards itself like torch's DistributedSampler (padding by repetition so
every rank gets the same number of items), so trainers use ``use_distributed_sampler=False``.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch.distributed as dist
from torch.utils.data import Sampler


class SeededSampler(Sampler[tuple[int, int | None]]):
    """Shuffled (train) or in-order (eval) indices with per-sample seeds."""

    def __init__(
        self,
        num_items: int,
        seed: int,
        shuffle: bool,
        augment: bool,
        rank: int | None = None,
        world_size: int | None = None,
    ) -> None:
        """rank and world_size default to torch.distributed's (0 and 1 outside DDP)."""
        self.num_items = num_items
        self.seed = seed
        self.shuffle = shuffle
        self.augment = augment
        self.epoch = 0
        ready = dist.is_available() and dist.is_initialized()
        self.rank = rank if rank is not None else (dist.get_rank() if ready else 0)
        self.world_size = (
            world_size if world_size is not None else (dist.get_world_size() if ready else 1)
        )
        if shuffle:
            self.per_rank = -(-num_items // self.world_size)
        else:
            self.per_rank = len(range(self.rank, num_items, self.world_size))

    def set_epoch(self, epoch: int) -> None:
        """Called by Lightning at the start of every epoch."""
        self.epoch = epoch

    def __len__(self) -> int:
        return self.per_rank

    def __iter__(self) -> Iterator[tuple[int, int | None]]:
        seq = np.random.SeedSequence([self.seed, self.epoch])
        rng = np.random.default_rng(seq)
        if self.shuffle:  # pad by repetition so every rank takes the same number of steps
            order = np.resize(rng.permutation(self.num_items), self.per_rank * self.world_size)
        else:
            order = np.arange(self.num_items)
        total = len(order)
        seeds = rng.integers(0, 2**63 - 1, size=total) if self.augment else None
        for pos in range(self.rank, total, self.world_size):
            yield int(order[pos]), (int(seeds[pos]) if seeds is not None else None)
