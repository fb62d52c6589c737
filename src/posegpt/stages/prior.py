"""stage=prior: trains the GPT prior over the indices of a frozen VQ (PoseGPT's G).

The VQ comes from ``vq_ckpt`` (a stage=vq checkpoint) and is frozen; its weights are
stored in the prior's checkpoints, which therefore sample on their own. Training batches
are VQ indices, encoded at every step (``data.tokens=online``) or once into a cache
(``data.tokens=cache``: :mod:`posegpt.stages.token_cache`); validation encodes the
validation clips (centre crops) in both modes, so its figures compare across them.

Loss: cross-entropy of every index of every valid step. Logs ``train/loss``, ``val/loss``,
``val/token_accuracy`` and ``val/perplexity``. With an ``evaluator``, it also generates one
motion per validation clip (its label and length, drawn with ``sampling``) at the first
validation of a fit, every ``score_every_n_epochs`` epochs and after the last, and logs
their FID against the validation clips and the evaluator's accuracy on them (``val/fid``,
``val/accuracy_generated``: ``stage.monitor=val/fid stage.mode=min`` selects by it). Its
test step (``train.py test=true``) does the same on the test split (``test/...``).

Generation is :class:`posegpt.stages.inference.PriorSampler` (:meth:`PriorStage.sampler`),
which the scoring, sample.py, eval.py and the demo use.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from hydra.utils import instantiate

from posegpt.data.batch import MotionBatch
from posegpt.data.datamodule import MotionDataModule
from posegpt.data.tokens import TokenBatch
from posegpt.errors import CheckpointError, ConfigError
from posegpt.metrics.generated import GeneratedMotionScore
from posegpt.metrics.tokens import TokenMetrics, masked_nll
from posegpt.models.conditioning import condition_ids
from posegpt.models.fast_cpu import cheap_dropout
from posegpt.models.gpt import MotionGPT
from posegpt.sampling.motion import latent_steps
from posegpt.sampling.settings import SamplingSettings
from posegpt.stages.base import Stage
from posegpt.stages.inference import PriorSampler
from posegpt.stages.loading import load_stage
from posegpt.stages.token_cache import serve_cached_tokens
from posegpt.stages.vq import VQStage

PER_STEP_NEEDS_ONLINE = (
    "stage.module.per_step_labels=true needs data.tokens=online (cached tokens keep one "
    "label per clip)"
)


class PriorStage(Stage):
    """Lightning wrapper of :class:`posegpt.models.gpt.MotionGPT` over a frozen VQ.

    Args:
        net: the GPT config (plain dict with ``_target_``); K, V and the number of
            actions are filled in from the VQ and the data.
        vq_ckpt: the stage=vq checkpoint to encode and decode with.
        num_classes, class_names, multi_label: the dataset's label set.
        optim: the optimizer and schedule of the GPT (:class:`~posegpt.stages.base.Stage`;
            weight decay on its weight matrices only).
        token_cache_dir: where ``data.tokens=cache`` keeps the encoded training set.
        evaluator: the config (with ``_target_``) of a
            :class:`~posegpt.models.evaluator.MotionEvaluator` that scores generated
            motions during training (``val/fid``, ``val/accuracy_generated``); None: off.
            Built at fit or test start only, so a checkpoint loads without it.
        score_every_n_epochs: how often that score is computed (besides the first
            validation of a fit and the last epoch).
        score_batches: validation (and test) batches per process whose clips are
            generated for and scored against; None: all.
        vq_net, vq_data: filled in from ``vq_ckpt`` on first construction (the VQ's model
            config, and the frame rate and canonicalisation of its data); a checkpoint of
            this stage rebuilds its VQ from them, without the VQ checkpoint.
        trained_frames: filled in at fit start: the length of the training crops
            (``data.seq_len``). Generation refuses longer motions (the position and length
            embeddings past it are untrained); checkpoints from before it was kept have
            None and accept up to ``model.prior.max_frames``, with a warning.
        per_step_labels: train on the label of every latent step (the clips' per-frame
            labels, e.g. ``data.transitions=true``, BABEL's ``data.frame_labels=true``, or
            any dataset's ``data.augment.transition_prob``: the prior sees transitions),
            not one label per clip; needs
            ``data.tokens=online`` (cached tokens keep no per-frame labels).
        sampling: the ``sampling:`` block (:class:`~posegpt.sampling.settings.SamplingSettings`)
            the scoring and the sample videos draw with; None: the defaults (as for a
            checkpoint saved before it was kept).
        style_names: the data's styles (``data.style_from``, ``data.style_names``): the
            GPT is conditioned on the style too (unless ``model.prior.style_cond=false``);
            None or empty: on the action alone (checkpoints from before styles).
    """

    def __init__(
        self,
        net: dict[str, Any],
        vq_ckpt: str | None,
        num_classes: int,
        class_names: list[str] | None = None,
        multi_label: bool = False,
        optim: dict[str, Any] | None = None,
        token_cache_dir: str = ".cache/tokens",
        evaluator: dict[str, Any] | None = None,
        score_every_n_epochs: int = 5,
        score_batches: int | None = None,
        vq_net: dict[str, Any] | None = None,
        vq_data: dict[str, Any] | None = None,
        trained_frames: int | None = None,
        per_step_labels: bool = False,
        sampling: dict[str, Any] | None = None,
        style_names: list[str] | None = None,
    ) -> None:
        super().__init__(optim)
        if evaluator is not None and score_every_n_epochs < 1:
            raise ConfigError(
                f"stage.module.score_every_n_epochs must be at least 1, got {score_every_n_epochs}"
            )
        if score_batches is not None and score_batches < 1:
            raise ConfigError(
                f"stage.module.score_batches must be at least 1 (or null: all), got {score_batches}"
            )
        self.sampling = SamplingSettings.from_config(sampling, "stage.module.sampling")
        self.save_hyperparameters()
        if vq_net is None:
            vq, vq_data = self._load_vq(vq_ckpt)
            self.hparams.update(vq_net=dict(vq.hparams.net), vq_data=vq_data)
        else:
            vq = self._rebuild_vq(vq_net)  # its weights come with this stage's checkpoint
        # frozen; its mode follows the stage's as every submodule's does (Lightning warns of
        # modules left in eval mode), and VQStage.encode / decode and the samplers run it in
        # eval mode whatever its mode, so its dropout and codebook updates stay off
        self.vq = vq.train().requires_grad_(False)
        q = vq.net.quantizer
        self.gpt: MotionGPT = instantiate(
            net,
            num_codebooks=q.num_codebooks,
            codebook_size=q.codebook_size,
            num_actions=num_classes,
            num_styles=len(style_names or []),
        )
        cheap_dropout(self.gpt)  # opt-in: CPU dropout masks
        # of the validation or test epoch under way
        self.token_metrics = TokenMetrics()
        # built at fit or test start (setup) when an evaluator is configured
        self.generated_score: GeneratedMotionScore | None = None
        self._scoring = False
        self._scored_in_fit = False

    def trained_module(self) -> torch.nn.Module:
        """The GPT: the VQ stays frozen."""
        return self.gpt

    @staticmethod
    def _rebuild_vq(vq_net: dict[str, Any]) -> VQStage:
        """The VQ of a prior checkpoint, from its config. Built outside ``__init__``: a
        LightningModule built inside another's ``__init__`` takes that one's arguments
        into its hyperparameters (Lightning collects those of every ``__init__`` frame up
        the stack), which gave the VQ the GPT's ``net`` (and lost its ``causal`` flag)."""
        return VQStage(net=vq_net)

    @staticmethod
    def _load_vq(path: str | None) -> tuple[VQStage, dict[str, Any]]:
        if not path:
            raise ConfigError("stage=prior needs vq_ckpt=<a stage=vq checkpoint>")
        vq, config = load_stage(path)
        if not isinstance(vq, VQStage):
            raise CheckpointError(
                f"vq_ckpt={path}: a {type(vq).__name__} checkpoint, not a stage=vq one"
            )
        if vq.net.quantizer.bypass:
            raise ConfigError(
                f"vq_ckpt={path}: trained with model.vq.quantizer.bypass=true (no "
                "quantization), so its indices do not decode what it learnt; train a VQ "
                "without bypass for a prior"
            )
        data = config.get("data", {})
        return vq, {"fps": float(data["fps"]), "canonicalize": bool(data.get("canonicalize", True))}

    @property
    def fps(self) -> float:
        """The frame rate of the VQ's (and so the prior's) motions."""
        return self.hparams.vq_data["fps"]

    @property
    def class_names(self) -> list[str]:
        """The names of its actions (their ids as names where the data gave none)."""
        hp = self.hparams
        return list(hp.class_names or [str(i) for i in range(hp.num_classes)])

    @property
    def style_names(self) -> list[str]:
        """The styles its GPT is conditioned on (empty: none, or the style ablation)."""
        return list(self.hparams.get("style_names") or []) if self.gpt.num_styles else []

    @property
    def trained_frames(self) -> int | None:
        """The length of the crops the prior was trained on; None when not recorded."""
        return self.hparams.get("trained_frames")

    def sampler(self) -> PriorSampler:
        """The generation of this prior: its own GPT and VQ (on their device) with what
        they were trained on; sample.py, eval.py, the demo and the scoring here use it."""
        hp = self.hparams
        return PriorSampler(
            self.gpt,
            self.vq.net,
            fps=self.fps,
            class_names=self.class_names,
            multi_label=bool(hp.multi_label),
            trained_frames=self.trained_frames,
            canonical=bool(hp.vq_data.get("canonicalize", True)),
            per_step=bool(hp.get("per_step_labels")),
            style_names=self.style_names,
        )

    @property
    def needs_clip_labels(self) -> bool:
        """Whether it learns one label per crop (the datamodule then refuses transition
        crops): unless it is trained on the label of every latent step."""
        return not self.hparams.get("per_step_labels")

    def _check_data(self, datamodule: MotionDataModule) -> None:
        factor = self.vq.net.downsample
        if self.hparams.get("per_step_labels") and datamodule.tokens == "cache":
            raise ConfigError(PER_STEP_NEEDS_ONLINE)
        datamodule.require_fps(self.fps, "the VQ (vq_ckpt)")
        if self.style_names and list(datamodule.style_names) != self.style_names:
            raise ConfigError(
                f"this prior is conditioned on the styles {', '.join(self.style_names)}; the "
                f"data has {', '.join(datamodule.style_names) or 'none'} (data.style_from)"
            )
        if datamodule.target != "action":
            raise ConfigError("stage=prior trains on actions: data.target must be action")
        if datamodule.seq_len > self.gpt.max_frames:
            raise ConfigError(
                f"data.seq_len={datamodule.seq_len} exceeds model.prior.max_frames={self.gpt.max_frames}"
            )
        if latent_steps(datamodule.seq_len, factor) > self.gpt.max_steps:
            raise ConfigError(
                f"data.seq_len={datamodule.seq_len} gives {latent_steps(datamodule.seq_len, factor)} latent "
                f"steps, more than model.prior.max_steps={self.gpt.max_steps}"
            )

    def setup(self, stage: str) -> None:
        """At fit start: check the data against the VQ, keep its crop length and, with
        ``data.tokens=cache``, serve the cached tokens (before Lightning first builds the
        training loader, which the optimizer's schedule does to count the steps). At fit or
        test start: build the evaluator that scores generated motions, if configured (and
        refuse a fit monitoring scores that nothing computes)."""
        if stage == "fit":
            datamodule = self.trainer.datamodule
            self._check_data(datamodule)
            self.hparams.trained_frames = datamodule.seq_len
            if datamodule.tokens == "cache":
                serve_cached_tokens(self.trainer, self.vq, datamodule, self.hparams.token_cache_dir)
            self._scored_in_fit = False
        if stage not in ("fit", "test"):
            return
        hp = self.hparams
        monitors = {c.monitor for c in self.trainer.checkpoint_callbacks if c.monitor}
        if hp.evaluator is None:
            scored = {"val/fid", "val/accuracy_generated"} & monitors
            if scored and stage == "fit":
                raise ConfigError(
                    f"stage.monitor={sorted(scored)[0]} needs an evaluator to score generated "
                    "motions: stage.module.evaluator (e.g. +evaluator@stage.module.evaluator="
                    "classifier stage.module.evaluator.ckpt=<classifier ckpt>)"
                )
            return
        if self.generated_score is None:
            score = GeneratedMotionScore(dict(hp.evaluator), multi_label=hp.multi_label)
            evaluator = score.evaluator
            if evaluator.num_classes != hp.num_classes:
                raise ConfigError(
                    f"stage.module.evaluator ({evaluator.description}) has "
                    f"{evaluator.num_classes} classes, the data {hp.num_classes}"
                )
            if evaluator.fps is not None and abs(evaluator.fps - self.fps) > 1e-6:
                raise ConfigError(
                    f"stage.module.evaluator ({evaluator.description}) expects "
                    f"{evaluator.fps:g} fps motions, the prior makes {self.fps:g} fps"
                )
            self.generated_score = score

    def tokenize(self, batch: MotionBatch | TokenBatch) -> TokenBatch:
        """Index grids of a batch: cached ones as they are, motion encoded by the VQ."""
        if isinstance(batch, TokenBatch):
            if self.hparams.get("per_step_labels"):
                raise ConfigError(PER_STEP_NEEDS_ONLINE)
            return batch
        indices, mask = self.vq.encode(batch)
        action, style = batch.action, batch.style
        if self.hparams.get("per_step_labels"):  # the label of each step's first frame
            steps = slice(None, None, self.vq.net.downsample)
            action = batch.frame_action[:, steps][:, : indices.shape[1]]
            if style is not None:
                style = batch.frame_style[:, steps][:, : indices.shape[1]]
        return TokenBatch(indices, mask, action, batch.length, batch.index, style)

    def conditions(self, tokens: TokenBatch) -> torch.Tensor:
        """What the GPT is told of a batch: its actions, with their styles when it is
        conditioned on one (condition ids)."""
        if not self.gpt.num_styles:
            return tokens.action
        if tokens.style is None:
            raise ConfigError(
                "this prior is conditioned on a style, and the batch has none (data.style_from)"
            )
        return condition_ids(tokens.action, tokens.style, self.gpt.num_actions)

    def forward(self, tokens: TokenBatch) -> torch.Tensor:
        """Teacher-forced logits (B, T, K, V)."""
        return self.gpt(tokens.indices, self.conditions(tokens), tokens.length)

    def training_step(self, batch: MotionBatch | TokenBatch, batch_idx: int) -> torch.Tensor:
        tokens = self.tokenize(batch)
        loss = masked_nll(self(tokens), tokens.indices, tokens.mask).mean()
        self.log("train/loss", loss, prog_bar=True, batch_size=tokens.batch_size)
        return loss

    def _score_due(self) -> bool:
        """Whether this validation scores generated motions: at the first of a fit (so a
        monitored val/fid exists from the start), every score_every_n_epochs epochs and
        after the last epoch; never in the sanity check."""
        if self.generated_score is None or self.trainer.sanity_checking:
            return False
        epoch = self.current_epoch
        return (
            not self._scored_in_fit
            or epoch % self.hparams.score_every_n_epochs == 0
            or epoch == self.trainer.max_epochs - 1
        )

    def on_validation_epoch_start(self) -> None:
        self._scoring = self._score_due()

    def on_test_epoch_start(self) -> None:
        """Score generated motions whenever an evaluator is configured, against the test
        clips (the validation clips kept from training are dropped)."""
        self._scoring = self.generated_score is not None
        if self._scoring:
            self.generated_score.reset(real=True)

    def validation_step(self, batch: MotionBatch, batch_idx: int) -> None:
        self._evaluate_batch(batch, batch_idx)

    def test_step(self, batch: MotionBatch, batch_idx: int) -> None:
        self._evaluate_batch(batch, batch_idx)

    def _evaluate_batch(self, batch: MotionBatch, batch_idx: int) -> None:
        """A validation or test batch: its token metrics and, when scoring, a generated
        motion per clip (the first ``score_batches`` batches)."""
        tokens = self.tokenize(batch)
        self.token_metrics.update(self(tokens), tokens.indices, tokens.mask)
        limit = self.hparams.score_batches
        if self._scoring and (limit is None or batch_idx < limit):
            self._score_batch(batch, batch_idx)

    def _score_batch(self, batch: MotionBatch, batch_idx: int) -> None:
        """Generate a motion for every clip of the batch (its label and length) and add
        both to the score; the real clips at the first scoring only, every scored batch's
        (they do not change), so the real and generated sets are the same clips. The
        seed depends on the batch and the process only, so every scoring draws the same
        dice and the score moves with the model alone."""
        score = self.generated_score
        if not score.real_complete:
            score.update(batch.joints(), batch.length, real=True)
        seed = int(np.random.SeedSequence([self.global_rank, batch_idx]).generate_state(1)[0] >> 1)
        generate = self.sampler().motion_generator(self.sampling)
        joints = generate(batch.action, batch.length, seed, style=batch.style)
        score.update(joints[:, : batch.num_frames], batch.length, batch.action)

    def on_validation_epoch_end(self) -> None:
        if self._scoring:
            self._scored_in_fit = True
        self._log_epoch("val")

    def on_test_epoch_end(self) -> None:
        self._log_epoch("test")

    def _log_epoch(self, split: str) -> None:
        """Log the epoch's token metrics and, when it scored, its generated motions'
        (``{split}/fid``, ``{split}/accuracy_generated``); then reset them. The real clips
        of validation are kept for the next one; those of a test are dropped."""
        metrics = self.token_metrics.compute()
        self.log(f"{split}/loss", metrics["loss"], prog_bar=True)
        self.log(f"{split}/token_accuracy", metrics["token_accuracy"])
        self.log(f"{split}/perplexity", metrics["perplexity"])
        self.token_metrics.reset()
        if self._scoring:
            scores = self.generated_score.compute()
            self.log(f"{split}/fid", scores["fid"], prog_bar=True)
            self.log(f"{split}/accuracy_generated", scores["accuracy_generated"])
            self.generated_score.reset(real=split == "test")
            self._scoring = False
