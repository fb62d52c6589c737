"""generate() from observed frames that do not fill the VQ's last latent step: the frames
padding it reach the encoder masked, as padding is in training."""

import pytest
import torch
from hydra.utils import instantiate

from posegpt.body import axis_angle_to_rot6d
from posegpt.models.gpt import MotionGPT
from posegpt.sampling import generate

NET = {
    "_target_": "posegpt.models.vq.MotionVQ",
    "width": 32,
    "num_blocks": 3,
    "layers_per_block": 1,
    "heads": 2,
    "head_dim": 8,
    "ff_dim": 64,
    "dropout": 0.0,
    "downsample": 4,
    "causal": True,
    "latent_dim": 16,
    "quantizer": {"num_codebooks": 2, "codebook_size": 16},
}


@pytest.mark.parametrize("observed", [9, 10, 11, 12])
def test_observed_frames_padding_the_last_step_reach_the_encoder_masked(observed):
    torch.manual_seed(0)
    vq = instantiate(NET).eval()
    gpt = MotionGPT(2, 16, 3, width=32, num_layers=1, heads=2, head_dim=8, ff_dim=64).eval()
    seen = []
    encode = vq.encode

    def spying(rot6d, trans, valid):
        seen.append(valid.clone())
        return encode(rot6d, trans, valid)

    vq.encode = spying
    g = torch.Generator().manual_seed(0)
    rot6d = axis_angle_to_rot6d(0.3 * torch.randn(2, observed, 24, 3, generator=g))
    trans = 0.1 * torch.randn(2, observed, 3, generator=g).cumsum(1)
    motion = generate(
        gpt,
        vq,
        torch.tensor([0, 2]),
        torch.tensor([24, 24]),
        observed=(rot6d, trans),
        generator=torch.Generator().manual_seed(0),
    )
    (valid,) = seen
    steps = -(-observed // 4)
    assert valid.shape == (2, steps * 4)
    assert valid.sum(1).tolist() == [observed, observed]  # the padding is never valid
    assert valid[:, :observed].all()
    assert motion.rotmat.shape == (2, 24, 24, 3, 3)
