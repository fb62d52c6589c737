"""stage=vq: trains the motion auto-encoder with product quantization.

Losses (weights configurable): L2 on rotations (rotation matrices or 6D); on the
ground-relative translation over valid frames, on forward-kinematics joints for a random
``joint_frame_fraction`` of the valid frames (and on SMPL mesh vertices for the same frames
when ``smpl_model`` names a model file) the squared error or, with
``position_loss='euclidean'``, the distance; optionally (``velocity_weight`` > 0) the
squared error of every joint's frame-to-frame displacement over all valid frame pairs,
which keeps planted feet still (decoded frames otherwise jitter: feet skate); and the
quantizer's commitment (and, when
codebooks are learned by loss, codebook) term. The prior stage uses :meth:`VQStage.encode`
and :meth:`VQStage.decode`.

Its test step (``train.py test=true``) logs what ``eval.py ckpt=<vq ckpt> split=test``
reports, through the same :meth:`VQStage.add_to_score`: ``test/mpjpe_mm``,
``test/mpjpe_aligned_mm``, ``test/root_mm``, ``test/codebook_usage``, ``test/perplexity``
and the foot skating of the reconstructions and of the clips (``test/foot_skating_cm_s``,
``test/real_foot_skating_cm_s``, ...).
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from hydra.utils import instantiate

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import rot6d_to_matrix
from posegpt.body.smpl import SMPLVertices
from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.errors import ConfigError
from posegpt.metrics.codebook import CodebookUsage
from posegpt.metrics.reconstruction import (
    ReconstructionScore,
    joint_errors,
    reconstruction_scalars,
)
from posegpt.models.fast_cpu import cheap_dropout
from posegpt.models.vq import MotionVQ, VQOutput, ground_relative, motion_features
from posegpt.utils.modes import evaluating
from posegpt.utils.optim import FusedClipping, adam_with_schedule, parameter_groups

LOSS_KEYS = {
    "rot_weight",
    "trans_weight",
    "joint_weight",
    "vertex_weight",
    "joint_frame_fraction",
    "rot_space",
    "position_loss",
    "velocity_weight",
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
    out: VQOutput, rot6d: torch.Tensor, target_trans: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """Squared error of the joints' frame-to-frame displacement (metres per frame), summed
    over joints and coordinates, averaged over the pairs of consecutive valid frames."""
    pred = forward_kinematics_matrix(out.rotmat, out.trans)
    true = forward_kinematics_matrix(rot6d_to_matrix(rot6d), target_trans)
    step = (pred.diff(dim=1) - true.diff(dim=1)).pow(2).sum(-1)
    return masked_mean(step, valid[:, 1:] & valid[:, :-1])


def masked_mean(err: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over the valid (B, T) frames of err (B, T, ...) summed within each frame.

    Summing within a frame (over joints and coordinates) keeps the reconstruction terms
    on a scale where the quantizer's per-dimension commitment term stays a regulariser.
    """
    weight = valid.to(err.dtype).view(*valid.shape, *([1] * (err.ndim - 2)))
    return (err * weight).sum() / weight.sum().clamp(min=1)


class VQStage(FusedClipping, L.LightningModule):
    """Lightning wrapper of :class:`posegpt.models.vq.MotionVQ`.

    Args:
        net: the model config (plain dict with ``_target_``), saved in hparams.
        lr, betas, weight_decay: Adam settings; warmup_steps and schedule
            ('constant' or 'cosine', over the trainer's total steps) shape the learning rate.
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
        lr: float = 5e-5,
        betas: tuple[float, float] = (0.9, 0.999),
        weight_decay: float = 0.0,
        warmup_steps: int = 0,
        schedule: str = "constant",
        loss: dict[str, Any] | None = None,
        smpl_model: str | None = None,
        vertex_stride: int = 1,
    ) -> None:
        super().__init__()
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
        if not loss["velocity_weight"] >= 0:
            raise ConfigError(
                f"stage.module.loss.velocity_weight must be >= 0, got {loss['velocity_weight']}"
            )
        if not 0 < loss["joint_frame_fraction"] <= 1:
            raise ConfigError("stage.module.loss.joint_frame_fraction must be in (0, 1]")
        self.loss_cfg = loss
        self.net: MotionVQ = instantiate(net)
        cheap_dropout(self.net)  # opt-in: CPU dropout masks
        q = self.net.quantizer
        self.val_usage = CodebookUsage(q.num_codebooks, q.codebook_size)
        self.vertices: SMPLVertices | None = None
        # built when testing starts, for the test data's classes
        self.test_score: ReconstructionScore | None = None

    def setup(self, stage: str) -> None:
        """At fit start, the SMPL vertices of the vertex loss (if configured); at test
        start, the score of the test clips."""
        if stage == "fit" and self.hparams.smpl_model and self.vertices is None:
            self.vertices = SMPLVertices(self.hparams.smpl_model, self.hparams.vertex_stride)
        if stage == "test":
            class_names = getattr(self.trainer.datamodule, "class_names", None)
            if class_names is None:
                raise ConfigError(
                    "stage=vq: testing needs a datamodule with class_names (a "
                    "MotionDataModule) to report the score per class"
                )
            self.test_score = self.reconstruction_score(class_names)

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
            feats.append(motion_features(batch.rot6d, batch.trans)[batch.mask])
        self.net.set_feature_stats(torch.cat(feats).to(self.device))

    def forward(self, batch: MotionBatch) -> VQOutput:
        return self.net(batch.rot6d, batch.trans, batch.mask)

    def losses(self, batch: MotionBatch, out: VQOutput) -> dict[str, torch.Tensor]:
        """The loss terms and their weighted sum (``loss``)."""
        cfg, valid = self.loss_cfg, batch.mask
        target_trans = ground_relative(batch.trans)
        if cfg["rot_space"] == "rotmat":
            rot = masked_mean((out.rotmat - rot6d_to_matrix(batch.rot6d)).pow(2), valid)
        else:
            rot = masked_mean((out.rot6d - batch.rot6d).pow(2), valid)
        kind = cfg["position_loss"]
        trans = masked_mean(position_error(out.trans, target_trans, kind), valid)
        picked = valid & (
            torch.rand(valid.shape, device=valid.device) < cfg["joint_frame_fraction"]
        )
        if not picked.any():
            picked = valid
        true_rotmat = rot6d_to_matrix(batch.rot6d[picked])
        joints = forward_kinematics_matrix(out.rotmat[picked], out.trans[picked])
        true_joints = forward_kinematics_matrix(true_rotmat, target_trans[picked])
        joint = position_error(joints, true_joints, kind).sum(-1).mean()
        terms = {"loss_rot": rot, "loss_trans": trans, "loss_joints": joint}
        total = cfg["rot_weight"] * rot + cfg["trans_weight"] * trans + cfg["joint_weight"] * joint
        if self.vertices is not None:
            vertices = self.vertices.to(joints.device)
            pred = vertices(out.rotmat[picked], out.trans[picked])
            true = vertices(true_rotmat, target_trans[picked])
            terms["loss_vertices"] = position_error(pred, true, kind).mean()
            total = total + cfg["vertex_weight"] * terms["loss_vertices"]
        if cfg["velocity_weight"] > 0:
            terms["loss_velocity"] = joint_velocity_error(out, batch.rot6d, target_trans, valid)
            total = total + cfg["velocity_weight"] * terms["loss_velocity"]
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

    @torch.no_grad()
    def errors_mm(self, batch: MotionBatch, out: VQOutput) -> dict[str, torch.Tensor]:
        """The :func:`~posegpt.metrics.reconstruction.joint_errors` of the reconstruction
        (mm), averaged over valid frames: mean per-joint position error with the trajectory
        (``mpjpe``), with each frame's pelvis aligned (``mpjpe_aligned``, the pose alone),
        and of the pelvis (``root``, the trajectory alone)."""
        joints = forward_kinematics_matrix(out.rotmat, out.trans)
        errors = joint_errors(joints, target_joints(batch))
        return {k: masked_mean(v, batch.mask) * 1000.0 for k, v in errors.items()}

    def validation_step(self, batch: MotionBatch, batch_idx: int) -> None:
        out = self(batch)
        terms = self.losses(batch, out)
        b = batch.batch_size
        self.log("val/loss", terms["loss"], prog_bar=True, batch_size=b, sync_dist=True)
        errors = self.errors_mm(batch, out)
        frames = int(batch.mask.sum())  # the epoch value is a mean over frames, not clips
        self.log("val/mpjpe_mm", errors["mpjpe"], prog_bar=True, batch_size=frames, sync_dist=True)
        self.log("val/mpjpe_aligned_mm", errors["mpjpe_aligned"], batch_size=frames, sync_dist=True)
        self.log("val/root_mm", errors["root"], batch_size=frames, sync_dist=True)
        self.val_usage.update(out.indices, out.latent_valid)

    def on_validation_epoch_end(self) -> None:
        stats = self.val_usage.compute()
        self.log("val/codebook_usage", stats.usage, prog_bar=True)
        self.log("val/perplexity", stats.perplexity)
        self.val_usage.reset()

    def reconstruction_score(self, class_names: list[str]) -> ReconstructionScore:
        """An empty score for this VQ's codebooks and the data's classes."""
        q = self.net.quantizer
        return ReconstructionScore(class_names, q.num_codebooks, q.codebook_size).to(self.device)

    @torch.no_grad()
    def add_to_score(self, score: ReconstructionScore, batch: MotionBatch) -> None:
        """Reconstruct ``batch`` (in eval mode) and add it to ``score``: the one
        implementation of what eval.py reports for a VQ and the test step logs."""
        with evaluating(self.net):
            out = self(batch)
        pred = forward_kinematics_matrix(out.rotmat, out.trans)
        score.update(batch, pred, target_joints(batch), out.indices, out.latent_valid)

    def test_step(self, batch: MotionBatch, batch_idx: int) -> None:
        self.add_to_score(self.test_score, batch)

    def on_test_epoch_end(self) -> None:
        results = self.test_score.compute()
        self.log_dict({f"test/{k}": v for k, v in reconstruction_scalars(results).items()})
        self.test_score.reset()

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

    def configure_optimizers(self) -> dict:
        hp = self.hparams
        return adam_with_schedule(
            parameter_groups(self, hp.weight_decay),
            self._trainer,
            lr=hp.lr,
            betas=hp.betas,
            weight_decay=hp.weight_decay,
            warmup_steps=hp.warmup_steps,
            schedule=hp.schedule,
        )
