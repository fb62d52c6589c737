"""stage=vq: trains the motion auto-encoder with product quantization.

Losses (weights configurable): L2 on rotations (rotation matrices or 6D); on the
ground-relative translation over valid frames, on forward-kinematics joints for a random
``joint_frame_fraction`` of the valid frames (and on SMPL mesh vertices for the same frames
when ``smpl_model`` names a model file) the squared error or, with
``position_loss='euclidean'``, the distance; optionally (``velocity_weight`` > 0) the
squared error of every joint's frame-to-frame displacement over all valid frame pairs,
which keeps planted feet still (decoded frames otherwise jitter: feet skate); optionally
(``contact_weight`` > 0) a foot-contact term, the squared decoded displacement of the
ankles and toes over the frame pairs in which the real foot joint is planted (moving
slower than ``contact_speed``, 0.2 m/s: MDM's 0.01 m per frame at 20 fps), which pins what
the real foot pins (MDM's and EDGE's contact losses); and the quantizer's commitment
(and, when codebooks are learned by loss, codebook) term. The prior stage uses :meth:`VQStage.encode`
and :meth:`VQStage.decode`.

Validation and test score the reconstructions with one
:class:`~posegpt.metrics.reconstruction.ReconstructionScore` (:attr:`VQStage.score`) and
log its scalars: ``{split}/mpjpe_mm`` (the checkpoint monitor), ``{split}/mpjpe_aligned_mm``,
``{split}/root_mm``, ``{split}/codebook_usage``, ``{split}/perplexity`` and the motion
quality of the reconstructions and of the clips (``{split}/skating_ratio``,
``{split}/real_skating_ratio``, ``{split}/acceleration_m_s2``, ...). The test step (``train.py test=true``, and
``eval.py ckpt=<vq ckpt>``) also keeps the whole score, per class included, in
:attr:`~posegpt.stages.base.Stage.test_results`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import torch
from hydra.utils import instantiate

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import rot6d_to_matrix
from posegpt.body.smpl import SMPLVertices
from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.datamodule import MotionDataModule
from posegpt.errors import ConfigError
from posegpt.metrics.foot_skating import FOOT_JOINTS, joint_indices
from posegpt.metrics.reconstruction import ReconstructionScore, reconstruction_scalars
from posegpt.models.fast_cpu import cheap_dropout
from posegpt.models.vq import MotionVQ, VQOutput, ground_relative
from posegpt.reports.reconstruction import reconstruction_report
from posegpt.stages.base import Stage
from posegpt.utils.modes import evaluating

log = logging.getLogger(__name__)

LOSS_KEYS = {
    "rot_weight",
    "trans_weight",
    "joint_weight",
    "vertex_weight",
    "joint_frame_fraction",
    "rot_space",
    "position_loss",
    "velocity_weight",
    "contact_weight",
    "contact_speed",
}
POSITION_LOSSES = ("squared", "euclidean")


def position_error(pred: torch.Tensor, true: torch.Tensor, kind: str) -> torch.Tensor:
    """Per-point error of positions (..., 3) in metres: the squared error summed over
    coordinates ('squared'), or the distance itself ('euclidean', whose gradient does not
    fade as the error shrinks; 1e-8 under the root keeps the gradient finite at zero, a
    floor of 0.1 mm per point)."""
    squared = (pred - true).pow(2).sum(-1)
    if kind == "squared":
        return squared
    if kind == "euclidean":
        return (squared + 1e-8).sqrt()
    raise ValueError(
        f"position_error: kind must be one of {', '.join(POSITION_LOSSES)}, got {kind!r}"
    )


def target_joints(batch: MotionBatch) -> torch.Tensor:
    """(B, T, 24, 3) joints of the batch with the translation the decoder predicts
    (ground-relative), the reference for MPJPE and the reconstruction videos."""
    return forward_kinematics_matrix(rot6d_to_matrix(batch.rot6d), ground_relative(batch.trans))


def joint_velocity_error(
    pred: torch.Tensor, true: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """Squared error of the joints' frame-to-frame displacement (metres per frame) of
    decoded joints ``pred`` against the real ``true`` (B, T, 24, 3), summed over joints and
    coordinates, averaged over the pairs of consecutive valid frames."""
    step = (pred.diff(dim=1) - true.diff(dim=1)).pow(2).sum(-1)
    return masked_mean(step, valid[:, 1:] & valid[:, :-1])


def foot_contact_error(
    pred: torch.Tensor, true: torch.Tensor, valid: torch.Tensor, fps: float, speed: float
) -> torch.Tensor:
    """The squared decoded displacement (metres per frame) of each foot joint (ankles and
    toes) over the frame pairs in which the real one moves slower than ``speed`` m/s (it is
    planted), summed over the feet, averaged over the pairs of consecutive valid frames."""
    feet = joint_indices(FOOT_JOINTS)
    real_step = true[:, :, feet].diff(dim=1)
    planted = real_step.norm(dim=-1) * fps < speed  # (B, T - 1, F)
    moved = pred[:, :, feet].diff(dim=1).pow(2).sum(-1)
    return masked_mean(torch.where(planted, moved, 0.0), valid[:, 1:] & valid[:, :-1])


def masked_mean(err: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over the valid (B, T) frames of err (B, T, ...) summed within each frame.

    Summing within a frame (over joints and coordinates) keeps the reconstruction terms
    on a scale where the quantizer's per-dimension commitment term stays a regulariser.
    """
    weight = valid.to(err.dtype).view(*valid.shape, *([1] * (err.ndim - 2)))
    return (err * weight).sum() / weight.sum().clamp(min=1)


class VQStage(Stage):
    """Lightning wrapper of :class:`posegpt.models.vq.MotionVQ`.

    Args:
        net: the model config (plain dict with ``_target_``), saved in hparams.
        optim: the optimizer and schedule (:class:`~posegpt.stages.base.Stage`).
        loss: weights ``rot_weight``, ``trans_weight``, ``joint_weight``, ``vertex_weight``;
            ``rot_space`` ('rotmat' or 'rot6d'); ``joint_frame_fraction`` of valid frames
            that get the joint (and vertex) loss; ``position_loss`` ('squared' or
            'euclidean', see :func:`position_error`) for translation, joints and vertices.
        smpl_model: an SMPL ``.npz`` model file: adds the vertex loss (the
            :func:`position_error` of each vertex, averaged over vertices and frames). Read
            when training starts, so a checkpoint loads without it.
        vertex_stride: the vertex loss uses every n-th vertex.
    """

    def __init__(
        self,
        net: dict[str, Any],
        optim: dict[str, Any] | None = None,
        loss: dict[str, Any] | None = None,
        smpl_model: str | None = None,
        vertex_stride: int = 1,
    ) -> None:
        super().__init__(optim)
        self.save_hyperparameters()
        loss = {
            "rot_weight": 1.0,
            "trans_weight": 1.0,
            "joint_weight": 1.0,
            "vertex_weight": 1.0,
            "joint_frame_fraction": 0.15,
            "rot_space": "rotmat",
            "position_loss": "squared",
            "velocity_weight": 0.0,
            "contact_weight": 0.0,
            "contact_speed": 0.2,
            **(loss or {}),
        }
        unknown = set(loss) - LOSS_KEYS
        if unknown:
            raise ConfigError(
                f"stage.module.loss: unknown keys {sorted(unknown)} (known: {sorted(LOSS_KEYS)})"
            )
        if loss["rot_space"] not in ("rotmat", "rot6d"):
            raise ConfigError(
                f"stage.module.loss.rot_space must be 'rotmat' or 'rot6d', got {loss['rot_space']!r}"
            )
        if loss["position_loss"] not in POSITION_LOSSES:
            raise ConfigError(
                f"stage.module.loss.position_loss must be one of {', '.join(POSITION_LOSSES)}, "
                f"got {loss['position_loss']!r}"
            )
        for key in ("velocity_weight", "contact_weight"):
            if (
                isinstance(loss[key], bool)
                or not isinstance(loss[key], int | float)
                or not loss[key] >= 0
            ):
                raise ConfigError(
                    f"stage.module.loss.{key} must be a number >= 0, got {loss[key]!r}"
                )
        speed = loss["contact_speed"]
        if isinstance(speed, bool) or not isinstance(speed, int | float) or not speed > 0:
            raise ConfigError(
                f"stage.module.loss.contact_speed must be a positive number (m/s), got {speed!r}"
            )
        if not 0 < loss["joint_frame_fraction"] <= 1:
            raise ConfigError("stage.module.loss.joint_frame_fraction must be in (0, 1]")
        self.loss_cfg = loss
        self.net: MotionVQ = instantiate(net)
        cheap_dropout(self.net)  # opt-in: CPU dropout masks
        self.vertices: SMPLVertices | None = None
        # the validation or test score, built when either starts, for the data's classes
        self.score: ReconstructionScore | None = None

    def setup(self, stage: str) -> None:
        """At fit start, the SMPL vertices of the vertex loss (if configured); at fit,
        validation or test start, the score of the data's clips."""
        if stage == "fit" and self.hparams.smpl_model and self.vertices is None:
            self.vertices = SMPLVertices(self.hparams.smpl_model, self.hparams.vertex_stride)
        if stage in ("fit", "validate", "test"):
            self.score = self.reconstruction_score(self.data_class_names())

    def on_fit_start(self) -> None:
        """Set the input normalisation from the training clips (once; checkpoints keep it).

        Every rank reads the whole training split in order, so all ranks agree.
        """
        if bool(self.net.stats_ready):
            return
        dataset = self.trainer.datamodule.dataset("train")
        feats = []
        for start in range(0, len(dataset), 256):
            batch = collate_motion(
                [dataset[i] for i in range(start, min(start + 256, len(dataset)))]
            )
            feats.append(self.net.features(batch.rot6d, batch.trans)[batch.mask])
        self.net.set_feature_stats(torch.cat(feats).to(self.device))

    def forward(self, batch: MotionBatch) -> VQOutput:
        return self.net(batch.rot6d, batch.trans, batch.mask)

    def losses(self, batch: MotionBatch, out: VQOutput) -> dict[str, torch.Tensor]:
        """The loss terms and their weighted sum (``loss``)."""
        cfg, valid = self.loss_cfg, batch.mask
        target_trans = ground_relative(batch.trans)
        true_rotmat = rot6d_to_matrix(batch.rot6d)
        if cfg["rot_space"] == "rotmat":
            rot = masked_mean((out.rotmat - true_rotmat).pow(2), valid)
        else:
            rot = masked_mean((out.rot6d - batch.rot6d).pow(2), valid)
        kind = cfg["position_loss"]
        trans = masked_mean(position_error(out.trans, target_trans, kind), valid)
        picked = valid & (
            torch.rand(valid.shape, device=valid.device) < cfg["joint_frame_fraction"]
        )
        if not picked.any():
            picked = valid
        whole_clip = cfg["velocity_weight"] > 0 or cfg["contact_weight"] > 0
        if whole_clip:
            # the velocity and contact terms need every frame's joints: the joint term
            # takes its picked frames from them rather than from a second FK pass
            pred_all = forward_kinematics_matrix(out.rotmat, out.trans)
            true_all = forward_kinematics_matrix(true_rotmat, target_trans)
            joints, true_joints = pred_all[picked], true_all[picked]
        else:
            joints = forward_kinematics_matrix(out.rotmat[picked], out.trans[picked])
            true_joints = forward_kinematics_matrix(true_rotmat[picked], target_trans[picked])
        joint = position_error(joints, true_joints, kind).sum(-1).mean()
        terms = {"loss_rot": rot, "loss_trans": trans, "loss_joints": joint}
        total = cfg["rot_weight"] * rot + cfg["trans_weight"] * trans + cfg["joint_weight"] * joint
        if self.vertices is not None:
            vertices = self.vertices.to(joints.device)
            pred = vertices(out.rotmat[picked], out.trans[picked])
            true = vertices(true_rotmat[picked], target_trans[picked])
            terms["loss_vertices"] = position_error(pred, true, kind).mean()
            total = total + cfg["vertex_weight"] * terms["loss_vertices"]
        if cfg["velocity_weight"] > 0:
            terms["loss_velocity"] = joint_velocity_error(pred_all, true_all, valid)
            total = total + cfg["velocity_weight"] * terms["loss_velocity"]
        if cfg["contact_weight"] > 0:
            terms["loss_contact"] = foot_contact_error(
                pred_all, true_all, valid, batch.fps, cfg["contact_speed"]
            )
            total = total + cfg["contact_weight"] * terms["loss_contact"]
        total = total + out.quant.loss
        return {"loss": total, **terms, "loss_quant": out.quant.loss}

    def training_step(self, batch: MotionBatch, batch_idx: int) -> torch.Tensor:
        out = self(batch)
        terms = self.losses(batch, out)
        loss = terms.pop("loss")
        b = batch.batch_size
        self.log("train/loss", loss, prog_bar=True, batch_size=b)
        self.log_dict({f"train/{k}": v for k, v in terms.items()}, batch_size=b)
        self.log_dict(
            {"train/perplexity": out.quant.perplexity, "train/usage": out.quant.usage}, batch_size=b
        )
        return loss

    def validation_step(self, batch: MotionBatch, batch_idx: int) -> None:
        out = self(batch)
        terms = self.losses(batch, out)
        self.log(
            "val/loss", terms["loss"], prog_bar=True, batch_size=batch.batch_size, sync_dist=True
        )
        self._score_batch(batch, out)

    def on_validation_epoch_end(self) -> None:
        self._log_score("val")

    def report(
        self, results: dict[str, Any], class_names: Sequence[str], split: str
    ) -> tuple[str, dict[str, float]]:
        """The reconstruction errors per class, the codebook use and the foot skating of a
        test on ``split``, as metrics.md and scalars."""
        markdown = reconstruction_report(results, class_names, split)
        return markdown, {f"eval/{k}": v for k, v in reconstruction_scalars(results).items()}

    def check_data(self, datamodule: MotionDataModule, trained: dict[str, Any], what: str) -> None:
        """Refuse data this VQ (trained on the data config ``trained``; ``what`` names it)
        cannot score: without rotations, at another frame rate, or crops past its frames;
        warn when the crops differ from its training crops."""
        datamodule.require_rotations("a VQ")
        datamodule.require_fps(float(trained["fps"]), f"the VQ ({what})")
        if datamodule.seq_len > self.net.max_frames:
            raise ConfigError(
                f"data.seq_len={datamodule.seq_len} exceeds the VQ's "
                f"model.vq.max_frames={self.net.max_frames}"
            )
        if datamodule.seq_len != int(trained["seq_len"]):
            log.warning(
                "scoring crops of up to data.seq_len=%d frames; the VQ was trained and "
                "validated on %d (data.seq_len=%d scores those)",
                datamodule.seq_len,
                int(trained["seq_len"]),
                int(trained["seq_len"]),
            )

    def reconstruction_score(self, class_names: list[str]) -> ReconstructionScore:
        """An empty score for this VQ's codebooks and the data's classes."""
        q = self.net.quantizer
        return ReconstructionScore(class_names, q.num_codebooks, q.codebook_size).to(self.device)

    @torch.no_grad()
    def _score_batch(self, batch: MotionBatch, out: VQOutput) -> None:
        """Add a batch and its reconstruction to :attr:`score`."""
        pred = forward_kinematics_matrix(out.rotmat, out.trans)
        self.score.update(batch, pred, target_joints(batch), out.indices, out.latent_valid)

    def test_step(self, batch: MotionBatch, batch_idx: int) -> None:
        self._score_batch(batch, self(batch))

    def on_test_epoch_end(self) -> None:
        """Log the score's scalars and keep the whole score (:attr:`test_results`), with
        whether the quantizer is bypassed (``bypass``)."""
        self.test_results = {
            **self._log_score("test"),
            "bypass": bool(self.net.quantizer.bypass),
        }

    def _log_score(self, split: str) -> dict[str, Any]:
        """Log the epoch's score as ``{split}/...`` scalars, reset it; the results."""
        results = self.score.compute()
        scalars = reconstruction_scalars(results)
        shown = {"mpjpe_mm", "codebook_usage"}
        for key, value in scalars.items():
            self.log(f"{split}/{key}", value, prog_bar=key in shown and split == "val")
        self.score.reset()
        return results

    @torch.no_grad()
    def reconstruct(self, batch: MotionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Ground-truth and reconstructed joints (B, T, 24, 3), both ground-relative."""
        with evaluating(self.net):
            out = self(batch)
        true = target_joints(batch)
        return true, forward_kinematics_matrix(out.rotmat, out.trans)

    @torch.no_grad()
    def encode(self, batch: MotionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Indices (B, T/f, K) of a batch and their validity mask (B, T/f), in eval mode
        whatever the caller's (a frozen VQ inside another stage is put in train mode by
        Lightning; its dropout and codebook updates must stay off)."""
        with evaluating(self.net):
            return self.net.encode(batch.rot6d, batch.trans, batch.mask)

    @torch.no_grad()
    def decode(
        self, indices: torch.Tensor, mask: torch.Tensor, num_frames: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Indices (B, T/f, K) with their mask -> rotation matrices (B, T, 24, 3, 3), trans (B, T, 3)."""
        with evaluating(self.net):
            return self.net.decode(indices, mask, num_frames)
