"""Motions from a trained prior: its GPT and frozen VQ, as the inference paths use them.

:meth:`posegpt.stages.prior.PriorStage.sampler` gives a :class:`PriorSampler` over the
stage's own modules (on their device); ``sample.py`` and the demo
(:mod:`posegpt.stages.generation`), ``eval.py`` and the stage's in-training scoring draw
motions through it. :meth:`PriorSampler.motion_generator`, :meth:`PriorSampler.forecaster`
and :meth:`PriorSampler.sequence_generator` are the seams of the evaluation protocols
(:mod:`posegpt.evaluation.protocol`, :mod:`posegpt.evaluation.sequence`); every method takes
its :class:`~posegpt.sampling.settings.SamplingSettings`.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.data.batch import MotionBatch
from posegpt.errors import ConfigError
from posegpt.evaluation.protocol import Forecaster, MotionGenerator
from posegpt.evaluation.sequence import SequenceGenerator
from posegpt.models.conditioning import condition_ids
from posegpt.models.gpt import MotionGPT
from posegpt.models.vq import MotionVQ
from posegpt.sampling.foot_lock import foot_lock
from posegpt.sampling.long import DEFAULT_BLEND, DEFAULT_TAIL, check_windows, generate_long
from posegpt.sampling.motion import Generated, generate
from posegpt.sampling.settings import DEFAULT_SAMPLING, SamplingSettings

log = logging.getLogger(__name__)

# Motions the forecaster generates per call of the sampler.
FORECAST_CHUNK = 256


@dataclass(frozen=True, eq=False)
class PriorSampler:
    """A prior's generation: its GPT and the frozen VQ's network, with what they were
    trained on.

    Attributes:
        gpt, vq: the prior's networks (the stage's own modules, not copies).
        fps: the frame rate of its motions; class_names, multi_label: its label set.
        trained_frames: the length of its training crops (``data.seq_len``): longer
            motions are refused (their position and length embeddings are untrained), and
            made in sliding windows instead; None (a checkpoint from before it was kept):
            up to ``model.prior.max_frames``, with a warning.
        canonical: the VQ's data was canonicalised (``data.canonicalize``).
        per_step: the prior was trained on the label of every latent step.
        style_names: the styles it is conditioned on beside the action (empty: none).
    """

    gpt: MotionGPT
    vq: MotionVQ
    fps: float
    class_names: list[str]
    multi_label: bool = False
    trained_frames: int | None = None
    canonical: bool = True
    per_step: bool = False
    style_names: tuple[str, ...] | list[str] = ()

    @property
    def device(self) -> torch.device:
        """Where the networks are (and so where motions are made)."""
        return self.gpt.start.device

    def conditions(
        self, action: torch.Tensor | None, style: torch.Tensor | None
    ) -> torch.Tensor | None:
        """What the GPT is told: the actions, or with styles (ids of :attr:`style_names`,
        -1 for any style; the same shape as ``action``) their condition ids. A style for a
        prior without one is refused."""
        if style is None:
            return action
        if not self.style_names:
            raise ConfigError(
                "this prior is not conditioned on a style (trained without data.style_from, "
                "or with model.prior.style_cond=false): leave the style out"
            )
        if action is None or style.shape != action.shape:
            raise ConfigError(
                f"styles of shape {tuple(style.shape)} for actions of shape "
                f"{None if action is None else tuple(action.shape)}: give one per action"
            )
        if bool(((style < -1) | (style >= len(self.style_names))).any()):
            raise ConfigError(f"style ids must be in -1..{len(self.style_names) - 1}")
        return condition_ids(action, style.to(action.device), self.gpt.num_actions)

    def check_styles(self, style: torch.Tensor | None, sampling: SamplingSettings) -> None:
        """Refuse guidance on the style where no style is asked for (it would guide
        towards nothing), and warn when a prior trained without style dropout is asked
        for any style (its null style is untrained)."""
        anything = style is None or bool((style < 0).all())
        if sampling.style_guided and self.style_names and anything:
            raise ConfigError(
                "sampling.guidance_style guides the motion towards a style: give one (style=...)"
            )
        if (
            self.style_names
            and self.gpt.style_dropout == 0
            and (style is None or (style < 0).any())
        ):
            warnings.warn(
                "this prior was trained with model.prior.style_dropout=0: its 'any style' "
                "(no style given) is untrained; give a style",
                stacklevel=3,
            )

    def scoring_crop(self, seq_len: int) -> int:
        """The crop length to score this prior on for data cropping ``seq_len`` frames: at
        most what it was trained on (a data config's own seq_len, e.g. synthetic's 120, is
        no request for motions longer than its training crops)."""
        trained = self.trained_frames
        if trained is None or seq_len <= trained:
            return seq_len
        log.info(
            "data.seq_len=%d exceeds the %d frames the prior was trained on: scoring crops of %d",
            seq_len,
            trained,
            trained,
        )
        return trained

    def check_length(self, frames: int) -> None:
        """Refuse motions longer than the training crops (their position and length
        embeddings were never trained); without a recorded length, warn instead."""
        trained = self.trained_frames
        if trained is None:
            warnings.warn(
                "this prior has no trained length (a checkpoint from before it was kept, or "
                f"an untrained prior): accepting {frames} frames, up to model.prior.max_frames="
                f"{self.gpt.max_frames}, although past its training crops the position and "
                "length embeddings are untrained",
                stacklevel=3,
            )
        elif frames > trained:
            raise ConfigError(
                f"{frames} frames exceed the {trained} the prior was trained on (its "
                "data.seq_len): past them its position and length embeddings are untrained; "
                f"ask for {trained} frames or fewer"
            )

    def windows(
        self,
        window: int | None = None,
        context: int | None = None,
        switch_context: int | None = None,
    ) -> tuple[int, int]:
        """The sliding windows' frames and context: those given, else the trained crop
        length (else what the models cover) and half of it rounded down to whole latent
        steps (at most half the window); refused, naming the key, when the context does
        not fit the window or ``switch_context`` the context
        (:func:`~posegpt.sampling.long.check_windows`)."""
        f = self.vq.downsample
        trained = self.trained_frames or min(self.gpt.max_frames, self.vq.max_frames)
        window = window or trained
        context = context or min(max(f, trained // 2 // f * f), window // 2)
        check_windows(window, context, switch_context)
        return window, context

    def sample_motions(
        self,
        action: torch.Tensor | None,
        length: torch.Tensor,
        *,
        style: torch.Tensor | None = None,
        observed: tuple[torch.Tensor, torch.Tensor] | None = None,
        sampling: SamplingSettings = DEFAULT_SAMPLING,
        generator: torch.Generator | None = None,
    ) -> Generated:
        """Motions of actions (B,) or (B, C), styles (B,) (a prior with styles; None or -1:
        any style) and lengths (B,) frames, continuing ``observed`` frames when given
        (:func:`posegpt.sampling.generate`). Lengths past :attr:`trained_frames` are
        refused."""
        self.check_length(int(length.max()))
        self.check_styles(style, sampling)
        return generate(
            self.gpt,
            self.vq,
            self.conditions(action, style),
            length,
            observed=observed,
            canonical=self.canonical,
            sampling=sampling,
            generator=generator,
        )

    def sample_sequence(
        self,
        frame_action: torch.Tensor | None,
        total: int,
        *,
        frame_style: torch.Tensor | None = None,
        window: int | None = None,
        context: int | None = None,
        switch_context: int | None = None,
        blend: int = DEFAULT_BLEND,
        tail: int = DEFAULT_TAIL,
        batch: int | None = None,
        observed: tuple[torch.Tensor, torch.Tensor] | None = None,
        sampling: SamplingSettings = DEFAULT_SAMPLING,
        generator: torch.Generator | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> Generated:
        """Motions of ``total`` frames whatever the trained length, with the label of every
        frame ``frame_action`` (B, total) or (B, total, C) (and its style ``frame_style``
        (B, total), for a prior with styles), in sliding windows
        (:func:`posegpt.sampling.long.generate_long`; ``window`` and ``context`` default
        as :meth:`windows`; ``tail`` frames made and dropped by each window that does not
        reach the end)."""
        window, context = self.windows(window, context, switch_context)
        self.check_length(window)
        self.check_styles(frame_style, sampling)
        return generate_long(
            self.gpt,
            self.vq,
            self.conditions(frame_action, frame_style),
            total,
            window=window,
            context=context,
            batch=batch,
            blend=blend,
            tail=tail,
            observed=observed,
            per_step=self.per_step,
            switch_context=switch_context,
            progress=progress,
            canonical=self.canonical,
            sampling=sampling,
            generator=generator,
        )

    def motion_generator(
        self, sampling: SamplingSettings = DEFAULT_SAMPLING, foot_locked: bool = False
    ) -> MotionGenerator:
        """The generation protocol's seam: (action (N,) | (N, C), length (N,), seed,
        style (N,) or None) -> joints (N, max(length), 24, 3) in metres (forward kinematics
        of :meth:`sample_motions`), on the networks' device. The style conditions a prior
        with styles; one without (the style ablation) is not told it, so its motions can
        be scored against the styles asked for. ``foot_locked``: the same motions (the
        same seeds) with :func:`posegpt.sampling.foot_lock.foot_lock` applied."""

        def generate_joints(
            action: torch.Tensor,
            length: torch.Tensor,
            seed: int,
            style: torch.Tensor | None = None,
        ) -> torch.Tensor:
            device = self.device
            generator = torch.Generator(device=device).manual_seed(int(seed))
            motion = self.sample_motions(
                action.to(device),
                length.to(device),
                style=style.to(device) if style is not None and self.style_names else None,
                sampling=sampling,
                generator=generator,
            )
            rotmat, trans = motion.rotmat, motion.trans
            if foot_locked:
                rotmat, trans = foot_lock(rotmat, trans, self.fps)
            with torch.no_grad():
                return forward_kinematics_matrix(rotmat, trans)

        return generate_joints

    def sequence_generator(
        self, sampling: SamplingSettings = DEFAULT_SAMPLING
    ) -> SequenceGenerator:
        """``eval.task=sequence``'s seam: (labels of every frame (N, T), seed) -> joints
        (N, T, 24, 3) in metres of :meth:`sample_sequence`, on the networks' device. The
        protocol's sequences have no styles: a prior with styles makes them in any style
        (its null style)."""

        def generate_joints(frame_action: torch.Tensor, seed: int) -> torch.Tensor:
            generator = torch.Generator(device=self.device).manual_seed(int(seed))
            motion = self.sample_sequence(
                frame_action.to(self.device),
                frame_action.shape[1],
                sampling=sampling,
                generator=generator,
            )
            with torch.no_grad():
                return forward_kinematics_matrix(motion.rotmat, motion.trans)

        return generate_joints

    def forecaster(self, sampling: SamplingSettings = DEFAULT_SAMPLING) -> Forecaster:
        """The forecasting protocol's seam: (observed MotionBatch of K frames, length (B,)
        total frames, num_samples N, seed) -> joints (B, N, max(length), 24, 3), each
        sample starting with the observed frames verbatim, in their world frame, and
        conditioned on the observed clip's label. The B x N motions are generated
        :data:`FORECAST_CHUNK` at a time (the KV cache of a paper-size prior for 256
        inputs x 10 samples at once would take gigabytes)."""

        def forecast(
            observed: MotionBatch, length: torch.Tensor, num_samples: int, seed: int
        ) -> torch.Tensor:
            if observed.rot6d is None:
                raise ConfigError("forecasting needs data with SMPL rotations, not joints only")
            device = self.device
            action, total, rot6d, trans = (
                x.to(device).repeat_interleave(num_samples, 0)
                for x in (observed.action, length, observed.rot6d, observed.trans)
            )
            style = None
            if observed.style is not None and self.style_names:
                style = observed.style.to(device).repeat_interleave(num_samples, 0)
            frames = int(length.max())
            generator = torch.Generator(device=device).manual_seed(int(seed))
            parts = []
            for start in range(0, total.shape[0], FORECAST_CHUNK):
                rows = slice(start, start + FORECAST_CHUNK)
                motion = self.sample_motions(
                    action[rows],
                    total[rows],
                    style=None if style is None else style[rows],
                    observed=(rot6d[rows], trans[rows]),
                    sampling=sampling,
                    generator=generator,
                )
                with torch.no_grad():
                    joints = forward_kinematics_matrix(motion.rotmat, motion.trans)
                held = joints[:, -1:].expand(-1, frames - joints.shape[1], -1, -1)
                parts.append(torch.cat([joints, held], 1))
            return torch.cat(parts).view(observed.batch_size, num_samples, frames, NUM_JOINTS, 3)

        return forecast
