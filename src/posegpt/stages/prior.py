"""stage=prior: trains the GPT prior over the indices of a frozen VQ (PoseGPT's G).

The VQ comes from ``vq_ckpt`` (a stage=vq checkpoint) and is frozen; its weights are
stored in the prior's checkpoints, which therefore sample on their own. Training batches
are VQ indices: encoded at every step (``data.tokens=online``) or, by default, encoded
once into a cache of ``data.token_copies`` augmented crops per clip
(``data.tokens=cache``, see :mod:`posegpt.data.tokens`). Validation encodes the
validation clips (centre crops) in both modes, so its figures compare across them.

Loss: cross-entropy of every index of every valid step. Logs ``train/loss``,
``val/loss``, ``val/token_accuracy`` and ``val/perplexity``.
"""

from __future__ import annotations

import logging
import time
import warnings
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.utils import instantiate

from posegpt.data.batch import MotionBatch
from posegpt.data.datamodule import MotionDataModule
from posegpt.data.tokens import TokenBatch, TokenDataset, cache_key, collate_tokens, encode_dataset
from posegpt.errors import CheckpointError, ConfigError
from posegpt.metrics.tokens import TokenMetrics, masked_nll
from posegpt.models.gpt import MotionGPT
from posegpt.sampling.motion import Generated, generate, latent_steps
from posegpt.stages.vq import VQStage
from posegpt.utils.checkpoints import load_stage
from posegpt.utils.optim import FusedClipping, adam_with_schedule, parameter_groups

log = logging.getLogger(__name__)


class PriorStage(FusedClipping, L.LightningModule):
    """Lightning wrapper of :class:`posegpt.models.gpt.MotionGPT` over a frozen VQ.

    Args:
        net: the GPT config (plain dict with ``_target_``); K, V and the number of
            actions are filled in from the VQ and the data.
        vq_ckpt: the stage=vq checkpoint to encode and decode with.
        num_classes, class_names, multi_label: the dataset's label set.
        lr, betas, weight_decay: AdamW settings (decay on weight matrices only);
            warmup_steps and schedule ('constant' or 'cosine') shape the learning rate.
        token_cache_dir: where ``data.tokens=cache`` keeps the encoded training set.
        vq_net, vq_data: filled in from ``vq_ckpt`` on first construction (the VQ's model
            config, and the frame rate and canonicalisation of its data); a checkpoint of
            this stage rebuilds its VQ from them, without the VQ checkpoint.
    """

    def __init__(
        self,
        net: dict[str, Any],
        vq_ckpt: str | None,
        num_classes: int,
        class_names: list[str] | None = None,
        multi_label: bool = False,
        lr: float = 5e-5,
        betas: tuple[float, float] = (0.9, 0.999),
        weight_decay: float = 0.0,
        warmup_steps: int = 0,
        schedule: str = "constant",
        token_cache_dir: str = ".cache/tokens",
        vq_net: dict[str, Any] | None = None,
        vq_data: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        if vq_net is None:
            vq, vq_data = self._load_vq(vq_ckpt)
            self.hparams.update(vq_net=dict(vq.hparams.net), vq_data=vq_data)
        else:
            vq = VQStage(net=vq_net)  # its weights come with this stage's checkpoint
        # frozen, in eval mode (VQStage.encode / decode also make sure of it)
        self.vq = vq.eval().requires_grad_(False)
        q = vq.net.quantizer
        self.gpt: MotionGPT = instantiate(
            net,
            num_codebooks=q.num_codebooks,
            codebook_size=q.codebook_size,
            num_actions=num_classes,
        )
        self.val_tokens = TokenMetrics()

    @staticmethod
    def _load_vq(path: str | None) -> tuple[VQStage, dict[str, Any]]:
        if not path:
            raise ConfigError("stage=prior needs vq_ckpt=<a stage=vq checkpoint>")
        vq, config = load_stage(path)
        if not isinstance(vq, VQStage):
            raise CheckpointError(
                f"vq_ckpt={path}: a {type(vq).__name__} checkpoint, not a stage=vq one"
            )
        data = config.get("data", {})
        return vq, {"fps": float(data["fps"]), "canonicalize": bool(data.get("canonicalize", True))}

    @property
    def fps(self) -> float:
        """The frame rate of the VQ's (and so the prior's) motions."""
        return self.hparams.vq_data["fps"]

    def _check_data(self, datamodule: MotionDataModule) -> None:
        vq_fps, factor = self.fps, self.vq.net.downsample
        if abs(datamodule.fps - vq_fps) > 1e-6:
            raise ConfigError(
                f"data.fps={datamodule.fps:g} differs from the {vq_fps:g} fps the VQ (vq_ckpt) was trained at"
            )
        if datamodule.seq_len > self.gpt.max_frames:
            raise ConfigError(
                f"data.seq_len={datamodule.seq_len} exceeds model.prior.max_frames={self.gpt.max_frames}"
            )
        if latent_steps(datamodule.seq_len, factor) > self.gpt.max_steps:
            raise ConfigError(
                f"data.seq_len={datamodule.seq_len} gives {latent_steps(datamodule.seq_len, factor)} latent "
                f"steps, more than model.prior.max_steps={self.gpt.max_steps}"
            )

    def on_fit_start(self) -> None:
        """Check the data against the VQ; with ``data.tokens=cache``, encode the training
        set (rank 0, once per VQ and data; the other ranks wait) and serve it."""
        # the frozen VQ is in eval mode on purpose (Lightning would warn about its modules)
        frozen = sum(1 for _ in self.vq.modules())
        warnings.filterwarnings("ignore", message=rf"Found {frozen} module\(s\) in eval mode")
        datamodule = self.trainer.datamodule
        self._check_data(datamodule)
        if datamodule.tokens != "cache":
            return
        dataset = datamodule.dataset("train")
        copies = datamodule.token_copies
        key = cache_key(self.vq, dataset, copies, datamodule.seed)
        path = Path(self.hparams.token_cache_dir) / f"tokens-{key}.npz"
        tokens = None
        if self.trainer.is_global_zero:
            tokens = TokenDataset.load(path, key)
            if tokens is None:
                start = time.perf_counter()
                tokens = encode_dataset(
                    dataset, self.vq.encode, copies, datamodule.seed, self.device
                )
                tokens.save(path, key)
                log.info(
                    "encoded %d training clips x %d copies in %.1f s -> %s",
                    len(dataset),
                    copies,
                    time.perf_counter() - start,
                    path,
                )
        self.trainer.strategy.barrier()
        if tokens is None:
            tokens = TokenDataset.load(path, key)
            if tokens is None:
                raise RuntimeError(f"token cache {path} missing after rank 0 built it")
        datamodule.serve_train_items(tokens, collate_tokens)

    def tokenize(self, batch: MotionBatch | TokenBatch) -> TokenBatch:
        """Index grids of a batch: cached ones as they are, motion encoded by the VQ."""
        if isinstance(batch, TokenBatch):
            return batch
        indices, mask = self.vq.encode(batch)
        return TokenBatch(indices, mask, batch.action, batch.length, batch.index)

    def forward(self, tokens: TokenBatch) -> torch.Tensor:
        """Teacher-forced logits (B, T, K, V)."""
        return self.gpt(tokens.indices, tokens.action, tokens.length)

    def training_step(self, batch: MotionBatch | TokenBatch, batch_idx: int) -> torch.Tensor:
        tokens = self.tokenize(batch)
        loss = masked_nll(self(tokens), tokens.indices, tokens.mask).mean()
        self.log("train/loss", loss, prog_bar=True, batch_size=tokens.batch_size)
        return loss

    def validation_step(self, batch: MotionBatch, batch_idx: int) -> None:
        tokens = self.tokenize(batch)
        self.val_tokens.update(self(tokens), tokens.indices, tokens.mask)

    def on_validation_epoch_end(self) -> None:
        metrics = self.val_tokens.compute()
        self.log("val/loss", metrics["loss"], prog_bar=True)
        self.log("val/token_accuracy", metrics["token_accuracy"])
        self.log("val/perplexity", metrics["perplexity"])
        self.val_tokens.reset()

    def sample_motions(
        self, action: torch.Tensor | None, length: torch.Tensor, **kwargs: Any
    ) -> Generated:
        """Motions of actions (B,) or (B, C) and lengths (B,) frames; keyword arguments as
        :func:`posegpt.sampling.generate` (observed frames, temperature, top_k, top_p,
        guidance, generator)."""
        return generate(
            self.gpt,
            self.vq,
            action,
            length,
            fps=self.fps,
            canonical=self.hparams.vq_data.get("canonicalize", True),
            **kwargs,
        )

    def configure_optimizers(self) -> dict:
        hp = self.hparams
        return adam_with_schedule(
            parameter_groups(self.gpt, hp.weight_decay),
            self._trainer,
            lr=hp.lr,
            betas=hp.betas,
            weight_decay=hp.weight_decay,
            warmup_steps=hp.warmup_steps,
            schedule=hp.schedule,
        )
