import pytest
import torch

from posegpt.body import matrix_to_rot6d
from posegpt.body.rotations import axis_angle_to_matrix, rot6d_to_matrix, yaw_matrix
from posegpt.body.transforms import rotate_global
from posegpt.models.transformer import attention_mask
from posegpt.models.vq import MotionVQ, ground_relative, heading_features, motion_features


def tiny(**kwargs):
    kwargs.setdefault("downsample", 2)
    quantizer = {"num_codebooks": 2, "codebook_size": 16, **kwargs.pop("quantizer", {})}
    return MotionVQ(
        width=32,
        num_blocks=3,
        layers_per_block=1,
        heads=2,
        head_dim=8,
        ff_dim=64,
        dropout=0.0,
        latent_dim=16,
        quantizer=quantizer,
        **kwargs,
    )


def motion(b=2, t=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    rot = matrix_to_rot6d(torch.linalg.qr(torch.randn(b, t, 24, 3, 3, generator=g))[0])
    return rot, torch.randn(b, t, 3, generator=g)


@pytest.mark.parametrize("factor", [1, 2, 4, 8])
def test_shapes_for_every_downsampling_factor(factor):
    model = tiny(downsample=factor).eval()
    rot, trans = motion(t=37)
    valid = torch.ones(2, 37, dtype=torch.bool)
    valid[1, 20:] = False
    out = model(rot, trans, valid)
    steps = -(-37 // factor)
    assert out.rot6d.shape == (2, 37, 24, 6) and out.rotmat.shape == (2, 37, 24, 3, 3)
    assert out.trans.shape == (2, 37, 3)
    assert out.indices.shape == (2, steps, 2) and out.latent_valid.shape == (2, steps)
    assert out.latent_valid[1].sum() == -(-20 // factor)
    rotmat, dec_trans = model.decode(out.indices, out.latent_valid, 37)
    assert torch.allclose(rotmat, out.rotmat, atol=1e-4) and torch.allclose(
        dec_trans, out.trans, atol=1e-4
    )
    idx, lv = model.encode(rot, trans, valid)
    assert torch.equal(idx, out.indices) and torch.equal(lv, out.latent_valid)


def test_causal_encoder_indices_of_a_prefix_ignore_later_frames():
    torch.manual_seed(0)
    model = tiny(downsample=4, causal=True).eval()
    rot, trans = motion(t=32)
    valid = torch.ones(2, 32, dtype=torch.bool)
    rot2, trans2 = rot.clone(), trans.clone()
    rot2[:, 16:], trans2[:, 16:] = motion(t=16, seed=1)
    a, _ = model.encode(rot, trans, valid)
    b, _ = model.encode(rot2, trans2, valid)
    assert torch.equal(a[:, :4], b[:, :4])  # frames 0..15 = latent steps 0..3
    z1, _ = model.encode_latent(motion_features(rot, trans), valid)
    z2, _ = model.encode_latent(motion_features(rot2, trans2), valid)
    assert torch.allclose(z1[:, :4], z2[:, :4], atol=1e-6) and not torch.allclose(
        z1[:, 4:], z2[:, 4:]
    )
    # the non-causal encoder does look ahead
    full = tiny(downsample=4, causal=False).eval()
    za, _ = full.encode_latent(motion_features(rot, trans), valid)
    zb, _ = full.encode_latent(motion_features(rot2, trans2), valid)
    assert not torch.allclose(za[:, :4], zb[:, :4], atol=1e-6)


def test_padding_does_not_change_valid_outputs():
    torch.manual_seed(0)
    model = tiny().eval()
    rot, trans = motion(b=1, t=20)
    padded_rot = torch.cat([rot, torch.randn(1, 8, 24, 6)], 1)
    padded_trans = torch.cat([trans, torch.randn(1, 8, 3)], 1)
    valid = torch.arange(28)[None] < 20
    a = model(rot, trans, torch.ones(1, 20, dtype=torch.bool))
    b = model(padded_rot, padded_trans, valid)
    assert torch.equal(a.indices, b.indices[:, :10])
    assert torch.allclose(a.rot6d, b.rot6d[:, :20], atol=1e-5)


def test_attention_mask_never_leaves_a_row_empty():
    valid = torch.tensor([[True, True, False, False]])
    mask = attention_mask(valid, 4, causal=True, device=torch.device("cpu"))
    assert mask.any(-1).all()
    assert not mask[0, 0, 1, 2] and mask[0, 0, 1, 0] and not mask[0, 0, 0, 1]


def test_features_and_ground_relative_translation():
    rot, trans = motion(t=5)
    rel = ground_relative(trans)
    assert torch.allclose(rel[:, 0, [0, 2]], torch.zeros(2, 2)) and torch.allclose(
        rel[..., 1], trans[..., 1]
    )
    feats = motion_features(rot, trans)
    assert feats.shape == (2, 5, 150)
    assert torch.allclose(feats[:, 1:, 147:], rel[:, 1:] - rel[:, :-1])
    assert torch.allclose(feats[:, 0, 147:], torch.zeros(2, 3))


def test_velocity_trajectory_integrates_the_ground_displacement():
    model = tiny(trajectory="velocity")
    feats = torch.randn(50, 150)
    model.set_feature_stats(feats)
    pos, vel = slice(144, 147), slice(147, 150)
    out = torch.randn(2, 6, 3)
    trans = model._trajectory(out)
    step = out * model.feat_std[vel] + model.feat_mean[vel]
    height = out * model.feat_std[pos] + model.feat_mean[pos]
    assert torch.allclose(trans[:, 0, [0, 2]], torch.zeros(2, 2))
    for t in range(1, 6):
        assert torch.allclose(trans[:, t, [0, 2]], step[:, 1 : t + 1, [0, 2]].sum(1), atol=1e-6)
    assert torch.allclose(trans[..., 1], height[..., 1])
    direct = tiny()  # trajectory='position', the default
    direct.set_feature_stats(feats)
    assert torch.allclose(direct._trajectory(out), height)
    with pytest.raises(ValueError, match="trajectory"):
        tiny(trajectory="speed")


def turning_motion(b=3, t=40, seed=0):
    """Random poses whose root turns more than a full circle about the vertical, walking."""
    g = torch.Generator().manual_seed(seed)
    aa = torch.randn(b, t, 24, 3, generator=g) * 0.3
    aa[:, :, 0, 1] = torch.linspace(0.0, 7.0, t)
    trans = (torch.randn(b, t, 3, generator=g) * 0.05).cumsum(1)
    return axis_angle_to_matrix(aa), trans


def test_heading_features_are_read_back_exactly_by_the_heading_read_out():
    """The decoder's read-out inverts the features: the heading summed from its changes turns
    the heading-free root and the local displacements back into the world."""
    rotmat, trans = turning_motion()
    rot6d = matrix_to_rot6d(rotmat)
    feats = heading_features(rot6d, trans)
    for decoder in ("conv", "transformer"):
        model = tiny(trajectory="heading", decoder=decoder)
        model.set_feature_stats(feats.reshape(-1, 150))
        normed = (feats - model.feat_mean) / model.feat_std
        # the read-out's channels: local x, height, local z, heading change
        channels = normed[..., [147, 145, 149, 148]]
        back6d, back_trans = model._headed(feats[..., :144].unflatten(-1, (24, 6)), channels)
        assert torch.allclose(rot6d_to_matrix(back6d), rotmat, atol=1e-5)
        assert torch.allclose(back_trans, ground_relative(trans), atol=1e-5)
        out = model(rot6d, trans, torch.ones(3, 40, dtype=torch.bool))
        assert out.rotmat.shape == (3, 40, 24, 3, 3) and out.trans.shape == (3, 40, 3)


def test_heading_features_do_not_depend_on_the_way_the_motion_faces():
    """The same motion turned by 1 rad about the vertical: the same features at every frame
    but the first's heading (which carries the turn), where motion_features all differ."""
    rotmat, trans = turning_motion(b=1)
    turned_rotmat, turned_trans = rotate_global(rotmat[0], trans[0], yaw_matrix(torch.tensor(1.0)))
    a = heading_features(matrix_to_rot6d(rotmat), trans)
    b = heading_features(matrix_to_rot6d(turned_rotmat)[None], turned_trans[None])
    assert torch.allclose(a[:, 1:], b[:, 1:], atol=1e-5)
    assert torch.allclose(a[:, 0, :148], b[:, 0, :148], atol=1e-5)
    assert torch.allclose(b[0, 0, 148] - a[0, 0, 148], torch.tensor(1.0), atol=1e-5)
    plain_a = motion_features(matrix_to_rot6d(rotmat), trans)
    plain_b = motion_features(matrix_to_rot6d(turned_rotmat)[None], turned_trans[None])
    assert not torch.allclose(plain_a[:, 1:, :6], plain_b[:, 1:, :6], atol=1e-2)


def test_bad_structure_is_refused():
    with pytest.raises(ValueError, match="downsample"):
        tiny(downsample=3)
    with pytest.raises(ValueError, match="at least 3 blocks"):
        MotionVQ(num_blocks=2, downsample=8)
    with pytest.raises(ValueError, match="layers_per_block"):
        MotionVQ(num_blocks=3, layers_per_block=[1, 2])


@pytest.mark.parametrize("factor", [2, 4, 8])
def test_latent_does_not_depend_on_padding_for_any_length(factor):
    torch.manual_seed(0)
    model = tiny(downsample=factor).eval()
    rot, trans = motion(b=1, t=21)
    alone = model.encode_latent(motion_features(rot, trans), torch.ones(1, 21, dtype=torch.bool))[0]
    padded_rot = torch.cat([rot, rot[:, -1:].expand(1, 11, 24, 6)], 1)
    padded_trans = torch.cat([trans, trans[:, -1:].expand(1, 11, 3)], 1)
    valid = torch.arange(32)[None] < 21
    batched = model.encode_latent(motion_features(padded_rot, padded_trans), valid)[0]
    steps = alone.shape[1]
    assert torch.allclose(alone, batched[:, :steps], atol=1e-5)


def test_quantizer_and_outputs_stay_float32_under_autocast():
    model = tiny()
    rot, trans = motion(t=16)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(rot, trans, torch.ones(2, 16, dtype=torch.bool))
    assert torch.isfinite(out.quant.loss) and out.quant.loss.dtype == torch.float32
    assert out.rotmat.dtype == torch.float32 and out.trans.dtype == torch.float32
    with pytest.raises(ValueError, match="indices"):
        model.quantizer.decode(torch.full((1, 2, 2), -1))


def test_encoding_under_bf16_autocast_gives_the_float32_indices():
    """Validation and data.tokens=online encode under the trainer's autocast; the token
    cache encodes in float32: both must give the same indices."""
    torch.manual_seed(0)
    model = tiny(quantizer={"codebook_size": 64})
    rot, trans = motion(b=8, t=64)
    valid = torch.ones(8, 64, dtype=torch.bool)
    model(rot, trans, valid)  # codebooks initialised from these latents: close codes
    model.eval()
    expected, mask = model.encode(rot, trans, valid)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        indices, bf16_mask = model.encode(rot, trans, valid)
    assert torch.equal(bf16_mask, mask)
    assert torch.equal(indices, expected)


@pytest.mark.parametrize("factor", [1, 2, 4, 8])
def test_the_conv_decoder_decodes_every_factor_and_ignores_padding(factor):
    torch.manual_seed(0)
    model = tiny(downsample=factor, decoder="conv", conv_width=24, conv_depth=2).eval()
    rot, trans = motion(b=1, t=21)
    out = model(rot, trans, torch.ones(1, 21, dtype=torch.bool))
    assert out.rot6d.shape == (1, 21, 24, 6) and out.trans.shape == (1, 21, 3)
    rotmat, dec_trans = model.decode(out.indices, out.latent_valid, 21)
    assert torch.allclose(rotmat, out.rotmat, atol=1e-5) and torch.allclose(
        dec_trans, out.trans, atol=1e-5
    )
    padded = model(
        torch.cat([rot, torch.randn(1, 11, 24, 6)], 1),
        torch.cat([trans, torch.randn(1, 11, 3)], 1),
        torch.arange(32)[None] < 21,
    )
    assert torch.equal(out.indices, padded.indices[:, : out.indices.shape[1]])
    assert torch.allclose(out.rot6d, padded.rot6d[:, :21], atol=1e-5)


def test_a_causal_conv_decoder_decodes_a_prefix_from_its_own_steps():
    torch.manual_seed(0)
    model = tiny(
        downsample=4, decoder="conv", causal=True, causal_decoder=True, conv_width=24
    ).eval()
    rot, trans = motion(b=1, t=32)
    valid = torch.ones(1, 32, dtype=torch.bool)
    indices, latent_valid = model.encode(rot, trans, valid)
    later = indices.clone()
    later[:, 4:] = (later[:, 4:] + 1) % 16  # other codes after step 3
    a, _ = model.decode(indices, latent_valid, 32)
    b, _ = model.decode(later, latent_valid, 32)
    assert torch.equal(a[:, :16], b[:, :16]) and not torch.allclose(a[:, 16:], b[:, 16:])


def test_transformer_checkpoints_keep_their_keys_and_conv_ones_have_no_transformer_decoder():
    plain = set(tiny().state_dict())
    assert plain == set(tiny(decoder="transformer").state_dict())
    assert not any(k.startswith("conv_decoder") for k in plain)
    conv = set(tiny(decoder="conv").state_dict())
    assert {k for k in conv if k.startswith("conv_decoder")}
    assert not any(
        k.startswith(("dec_blocks", "ups", "head", "from_latent", "dec_pos")) for k in conv
    )


def test_a_stored_config_from_before_the_decoder_choice_builds_the_transformer_decoder():
    """A checkpoint keeps its model config; one written before ``decoder`` existed has no
    such key, and must rebuild (and load into) the transformer decoder it was trained with."""
    old = tiny()
    config = {"width": 32, "num_blocks": 3, "layers_per_block": 1, "heads": 2, "head_dim": 8}
    config |= {"ff_dim": 64, "dropout": 0.0, "latent_dim": 16, "downsample": 2}
    config["quantizer"] = {"num_codebooks": 2, "codebook_size": 16}
    rebuilt = MotionVQ(**config)
    assert rebuilt.decoder == "transformer"
    rebuilt.load_state_dict(old.state_dict())  # strict: the same keys and shapes


def test_bad_decoder_settings_are_refused():
    with pytest.raises(ValueError, match="model.vq.decoder must be one of transformer, conv"):
        tiny(decoder="lstm")
    with pytest.raises(ValueError, match="model.vq.conv_depth must be a positive integer"):
        tiny(decoder="conv", conv_depth=0)
