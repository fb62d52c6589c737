"""The VQ stage's position losses against a direct numpy computation, and their config."""

import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_rot6d, forward_kinematics_matrix, rot6d_to_matrix
from posegpt.data.batch import MotionBatch
from posegpt.errors import ConfigError
from posegpt.models.vq import ground_relative
from posegpt.stages.vq import VQStage, position_error

NET = {
    "_target_": "posegpt.models.vq.MotionVQ",
    "width": 32,
    "num_blocks": 2,
    "layers_per_block": 1,
    "heads": 2,
    "head_dim": 8,
    "ff_dim": 64,
    "dropout": 0.0,
    "latent_dim": 16,
    "quantizer": {"num_codebooks": 2, "codebook_size": 16},
}


def random_batch(valid: torch.Tensor) -> MotionBatch:
    """A batch of random smooth-ish motions with the given (B, T) validity mask."""
    b, t = valid.shape
    return MotionBatch(
        axis_angle_to_rot6d(0.3 * torch.randn(b, t, 24, 3)),
        0.1 * torch.randn(b, t, 3).cumsum(1),
        valid,
        torch.zeros(b, dtype=torch.long),
        valid.sum(1),
        torch.arange(b),
        20.0,
    )


def decoded_terms(stage: VQStage, batch: MotionBatch) -> tuple[dict, np.ndarray, np.ndarray]:
    """A stage's loss terms on a batch, with the decoded and the real joints (B, T, 24, 3)."""
    with torch.no_grad():
        out = stage(batch)
        terms = stage.losses(batch, out)
    pred = forward_kinematics_matrix(out.rotmat, out.trans).numpy()
    true = forward_kinematics_matrix(rot6d_to_matrix(batch.rot6d), ground_relative(batch.trans))
    return terms, pred, true.numpy()


def test_position_error_squared_and_euclidean_against_numpy() -> None:
    rng = np.random.default_rng(0)
    pred, true = rng.normal(size=(2, 5, 24, 3)), rng.normal(size=(2, 5, 24, 3))
    squared = ((pred - true) ** 2).sum(-1)
    p, t = torch.from_numpy(pred), torch.from_numpy(true)
    np.testing.assert_allclose(position_error(p, t, "squared").numpy(), squared, rtol=1e-12)
    np.testing.assert_allclose(
        position_error(p, t, "euclidean").numpy(), np.sqrt(squared), rtol=1e-6
    )
    # a zero error has a finite gradient (the distance's is undefined at 0)
    zero = torch.zeros(4, 3, requires_grad=True)
    position_error(zero, torch.zeros(4, 3), "euclidean").sum().backward()
    assert torch.isfinite(zero.grad).all()


def test_euclidean_translation_loss_is_the_mean_root_distance() -> None:
    torch.manual_seed(0)
    b, t = 3, 8
    valid = torch.ones(b, t, dtype=torch.bool)
    valid[0, 6:] = False
    batch = random_batch(valid)
    stage = VQStage(NET, loss={"position_loss": "euclidean"})
    with torch.no_grad():
        out = stage(batch)
        terms = stage.losses(batch, out)
    dist = (out.trans - ground_relative(batch.trans)).norm(dim=-1)
    torch.testing.assert_close(terms["loss_trans"], dist[valid].mean())
    with pytest.raises(ConfigError, match="position_loss"):
        VQStage(NET, loss={"position_loss": "l1"})
    with pytest.raises(ValueError, match="kind"):
        position_error(out.trans, out.trans, "l1")
    # the squared default: the squared root distance summed within a frame, as before
    squared = VQStage(NET).losses(batch, out)["loss_trans"]
    torch.testing.assert_close(squared, dist[valid].pow(2).mean())


def test_velocity_loss_is_the_frame_to_frame_joint_error_over_valid_pairs() -> None:
    """loss.velocity_weight adds the squared error of every joint's displacement between
    consecutive valid frames (summed over joints and coordinates), against numpy; off by
    default."""
    torch.manual_seed(1)
    b, t = 2, 7
    valid = torch.ones(b, t, dtype=torch.bool)
    valid[1, 4:] = False
    batch = random_batch(valid)
    assert "loss_velocity" not in VQStage(NET).losses(batch, VQStage(NET)(batch))
    stage = VQStage(NET, loss={"velocity_weight": 2.0})
    terms, pred, true = decoded_terms(stage, batch)
    errors = []
    for i in range(b):
        for f in range(t - 1):
            if valid[i, f] and valid[i, f + 1]:
                step = (pred[i, f + 1] - pred[i, f]) - (true[i, f + 1] - true[i, f])
                errors.append((step**2).sum())
    assert len(errors) == 6 + 3
    np.testing.assert_allclose(float(terms["loss_velocity"]), np.mean(errors), rtol=1e-5)
    with pytest.raises(ConfigError, match="velocity_weight must be a number >= 0"):
        VQStage(NET, loss={"velocity_weight": -1.0})


def test_contact_loss_pins_the_decoded_feet_where_the_real_ones_are_planted() -> None:
    """loss.contact_weight adds the squared decoded displacement of the ankles and toes
    over the valid frame pairs in which the real joint moves slower than contact_speed
    (m/s at the batch's frame rate), averaged over the valid pairs, against numpy."""
    torch.manual_seed(2)
    b, t = 2, 9
    valid = torch.ones(b, t, dtype=torch.bool)
    valid[0, 6:] = False
    batch = random_batch(valid)
    batch.rot6d[:, 3:6] = batch.rot6d[:, 3:4]  # a still stretch: the real feet planted
    batch.trans[:, 3:6] = batch.trans[:, 3:4]
    assert "loss_contact" not in VQStage(NET).losses(batch, VQStage(NET)(batch))
    stage = VQStage(NET, loss={"contact_weight": 3.0, "contact_speed": 0.2})
    terms, pred, true = decoded_terms(stage, batch)
    total, pairs, planted = 0.0, 0, 0
    for i in range(b):
        for f in range(t - 1):
            if not (valid[i, f] and valid[i, f + 1]):
                continue
            pairs += 1
            for j in (7, 8, 10, 11):
                if np.linalg.norm(true[i, f + 1, j] - true[i, f, j]) * batch.fps < 0.2:
                    planted += 1
                    total += ((pred[i, f + 1, j] - pred[i, f, j]) ** 2).sum()
    assert planted >= 4 * 2 * 2  # the still stretch counts, in both clips
    np.testing.assert_allclose(float(terms["loss_contact"]), total / pairs, rtol=1e-5)
    for bad in ({"contact_weight": -1.0}, {"contact_speed": 0.0}, {"contact_weight": True}):
        with pytest.raises(ConfigError, match="stage.module.loss.contact_"):
            VQStage(NET, loss=bad)
