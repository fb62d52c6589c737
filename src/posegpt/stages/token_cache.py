"""``data.tokens=cache``: the prior's training set encoded once by its frozen VQ, and
served by the datamodule in place of the clips (:mod:`posegpt.data.tokens` holds the
cache's format and key)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import lightning as L

from posegpt.data.datamodule import MotionDataModule
from posegpt.data.tokens import TokenDataset, cache_key, collate_tokens, encode_dataset
from posegpt.stages.vq import VQStage

log = logging.getLogger(__name__)


def serve_cached_tokens(
    trainer: L.Trainer, vq: VQStage, datamodule: MotionDataModule, cache_dir: str | Path
) -> None:
    """Encode ``datamodule.token_copies`` augmented crops of every training clip with
    ``vq`` into ``cache_dir`` (rank 0, once per VQ and data, on the training device; the
    other ranks wait for it) and have the datamodule serve them as its training items."""
    device = trainer.strategy.root_device
    vq.to(device)
    dataset = datamodule.dataset("train")
    copies = datamodule.token_copies
    key = cache_key(vq, dataset, copies, datamodule.seed)
    path = Path(cache_dir) / f"tokens-{key}.npz"
    tokens = None
    if trainer.is_global_zero:
        tokens = TokenDataset.load(path, key)
        if tokens is None:
            start = time.perf_counter()
            tokens = encode_dataset(dataset, vq.encode, copies, datamodule.seed, device)
            tokens.save(path, key)
            log.info(
                "encoded %d training clips x %d copies in %.1f s -> %s",
                len(dataset),
                copies,
                time.perf_counter() - start,
                path,
            )
    trainer.strategy.barrier()
    if tokens is None:
        tokens = TokenDataset.load(path, key)
        if tokens is None:
            raise RuntimeError(f"token cache {path} missing after rank 0 built it")
    datamodule.serve_train_items(tokens, collate_tokens)
