"""The motion auto-encoder: transformer encoder E, product quantizer q, mirrored decoder D.

Input per frame: the 24 joints' 6D rotations, the root translation relative to the first
frame in the ground plane (height kept, so the floor stays), and the root velocity.
E is ``num_blocks`` blocks of transformer layers; time is downsampled x2 after the first
block, and after each following block while the factor is not reached (f in 1, 2, 4, 8).
A downsampling step merges two consecutive steps (concatenation and a linear map), so a
causal encoder stays causal: the indices of a prefix never depend on later frames.
D (``decoder='transformer'``, PoseGPT's) runs the blocks in reverse order with the mirrored
upsampling, and its head maps back to 6D rotations (through Gram-Schmidt) and the
ground-relative translation, in the units of the input normalisation (per-feature mean and
std of the training data, kept in buffers). ``decoder='conv'`` replaces it with
:class:`~posegpt.models.conv_decoder.ConvDecoder` (nearest-neighbour upsampling and dilated
residual 1D convolutions, T2M-GPT's and MoMask's design), whose frames cannot disagree
with their neighbours the way a per-step linear read-out's can (decoded jitter, sliding
feet); same outputs, same units.
``trajectory='position'`` (the default) predicts the translation directly; with
``trajectory='velocity'`` the head gives the root's height and its ground-plane
displacement per frame, summed over time into the trajectory (a code then describes local
motion rather than a position that grows along the clip, and the first frame sits at the
origin by construction; on the synthetic data the two end level at 600 steps).
``trajectory='heading'`` makes the codes independent of the way the body faces, as
HumanML3D's representation does: the root's rotation with its heading (yaw) taken out, the
ground-plane displacement in the heading frame of its frame, the height and the heading's
change per frame (the first frame's the heading itself, 0 for canonicalised data); the
decoder's heading changes are summed into the heading, which turns the root and the
displacements back into the world (:func:`heading_features`). A turning walk is then the
same codes whatever way it set off; the heading, being a sum, can drift (the comparison with
'velocity': benchmarks/RESULTS.md, "where the remaining skating is").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from posegpt.body.rotations import rot6d_to_matrix, yaw_matrix
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.body.transforms import heading_angle
from posegpt.errors import ConfigError
from posegpt.models.conv_decoder import ConvDecoder
from posegpt.models.quantizer import ProductQuantizer, QuantizerOutput
from posegpt.models.transformer import TransformerBlock

FEATURES = NUM_JOINTS * 6 + 3 + 3  # rot6d, translation, root velocity
OUTPUTS = NUM_JOINTS * 6 + 3
POS = slice(NUM_JOINTS * 6, NUM_JOINTS * 6 + 3)  # the features' translation
VEL = slice(NUM_JOINTS * 6 + 3, FEATURES)  # the features' root displacement per frame
TRAJECTORIES = ("position", "velocity", "heading")
DECODERS = ("transformer", "conv")


def ground_relative(trans: torch.Tensor) -> torch.Tensor:
    """(B, T, 3) translation relative to the first frame in the ground plane (height kept)."""
    return trans - trans[:, :1] * torch.tensor(
        [1.0, 0.0, 1.0], device=trans.device, dtype=trans.dtype
    )


def motion_features(rot6d: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """(B, T, 24, 6) and (B, T, 3) -> (B, T, 150): rotations, translation, and the root's
    displacement since the previous frame (metres per frame: a model works at one frame rate,
    the data's ``fps``, stored with its checkpoint's config)."""
    rel = ground_relative(trans)
    velocity = torch.cat([torch.zeros_like(rel[:, :1]), rel[:, 1:] - rel[:, :-1]], dim=1)
    return torch.cat([rot6d.flatten(2), rel, velocity], dim=-1)


def turned(rot6d: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """6D rotations (..., 6) turned about the vertical by ``angle`` (...) radians: the
    6D of ``yaw_matrix(angle) @ R`` (its two columns rotated; Gram-Schmidt commutes with a
    rotation, so an unnormalised 6D turns as its rotation does)."""
    columns = rot6d.unflatten(-1, (3, 2))
    return (yaw_matrix(angle).to(rot6d.dtype) @ columns).flatten(-2)


def heading_features(rot6d: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """(B, T, 24, 6) and (B, T, 3) -> (B, T, 150) without the heading, in
    :func:`motion_features`' layout: the rotations with the root's heading psi_t taken out
    (``yaw_matrix(-psi_t) @ R_root``); in the translation's slot (0, height, 0); in the
    velocity's slot the ground-plane displacement since the previous frame turned into the
    frame's heading (x, z; zero at the first frame) and, as its y, the heading's change
    since the previous frame (radians, wrapped into (-pi, pi]; the first frame's: psi_0)."""
    plain = motion_features(rot6d, trans)
    root = rot6d[:, :, 0]
    heading = heading_angle(rot6d_to_matrix(root))
    change = torch.cat([heading[:, :1], heading.diff(dim=1)], dim=1)
    change = torch.atan2(change.sin(), change.cos())
    step = plain[..., VEL]
    local = (yaw_matrix(-heading).to(trans.dtype) @ step.unsqueeze(-1)).squeeze(-1)
    zero = torch.zeros_like(heading)
    free = torch.cat([turned(root, -heading)[:, :, None], rot6d[:, :, 1:]], dim=2)
    return torch.cat(
        [
            free.flatten(2),
            torch.stack([zero, plain[..., POS][..., 1], zero], dim=-1),
            torch.stack([local[..., 0], change, local[..., 2]], dim=-1),
        ],
        dim=-1,
    )


@dataclass
class VQOutput:
    """Reconstruction (rot6d (B, T, 24, 6), rotmat (B, T, 24, 3, 3), trans (B, T, 3) relative
    to the first frame in the ground plane, as :func:`ground_relative`),
    indices (B, T/f, K), the latent validity mask (B, T/f), and the quantizer's output."""

    rot6d: torch.Tensor
    rotmat: torch.Tensor
    trans: torch.Tensor
    indices: torch.Tensor
    latent_valid: torch.Tensor
    quant: QuantizerOutput


class Resample(nn.Module):
    """x2 in time: merge two consecutive steps (down) or split one into two (up)."""

    def __init__(self, width: int, down: bool) -> None:
        super().__init__()
        self.down = down
        self.proj = nn.Linear(2 * width, width) if down else nn.Linear(width, 2 * width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, w = x.shape
        if self.down:
            return self.proj(x.reshape(b, t // 2, 2 * w))
        return self.proj(x).reshape(b, 2 * t, w)


class MotionVQ(nn.Module):
    """Transformer VQ auto-encoder over SMPL motion.

    Args:
        width: model width of E and D.
        num_blocks: blocks in E (and D).
        layers_per_block: layers in each block (an int, or one per block; 0 is allowed).
        heads, head_dim: attention heads and their dimension (attention width heads x head_dim).
        ff_dim: feed-forward width; dropout: attention and feed-forward dropout.
        downsample: temporal factor f in {1, 2, 4, 8}.
        causal: causal encoder (for forecasting); causal_decoder: causal decoder.
        latent_dim: quantized latent width D (split into the quantizer's K chunks).
        quantizer: keyword arguments of :class:`ProductQuantizer`.
        max_frames: longest input; learned position embeddings cover it.
        trajectory: 'velocity' (height and integrated ground-plane displacement),
            'position' (the ground-relative translation itself) or 'heading' (velocity's,
            with the heading taken out of the codes: :func:`heading_features`).
        decoder: 'transformer' (the mirrored encoder and a per-frame head; the default of
            checkpoints that predate the choice) or 'conv' (:class:`ConvDecoder`).
        conv_width, conv_depth, conv_dilation_growth: the conv decoder's channels,
            residual blocks per level and dilation growth.
    """

    def __init__(
        self,
        width: int = 256,
        num_blocks: int = 3,
        layers_per_block: int | list[int] = 2,
        heads: int = 4,
        head_dim: int = 64,
        ff_dim: int = 1024,
        dropout: float = 0.1,
        downsample: int = 2,
        causal: bool = False,
        causal_decoder: bool = False,
        latent_dim: int = 256,
        quantizer: dict | None = None,
        max_frames: int = 1024,
        trajectory: str = "position",
        decoder: str = "transformer",
        conv_width: int = 256,
        conv_depth: int = 3,
        conv_dilation_growth: int = 3,
    ) -> None:
        super().__init__()
        if decoder not in DECODERS:
            raise ConfigError(
                f"model.vq.decoder must be one of {', '.join(DECODERS)}, got {decoder!r}"
            )
        for key, value in (
            ("conv_width", conv_width),
            ("conv_depth", conv_depth),
            ("conv_dilation_growth", conv_dilation_growth),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"model.vq.{key} must be a positive integer, got {value!r}")
        self.decoder = decoder
        if trajectory not in TRAJECTORIES:
            raise ConfigError(
                f"model.vq.trajectory must be one of {', '.join(TRAJECTORIES)}, got {trajectory!r}"
            )
        self.trajectory = trajectory
        # the decoder's outputs per frame: 6D rotations and 3 trajectory channels, and with
        # the heading its change per frame
        outputs = OUTPUTS + (trajectory == "heading")
        layers = (
            [layers_per_block] * num_blocks
            if isinstance(layers_per_block, int)
            else list(layers_per_block)
        )
        if len(layers) != num_blocks:
            raise ConfigError(
                f"model.vq.layers_per_block has {len(layers)} entries for {num_blocks} blocks"
            )
        if downsample not in (1, 2, 4, 8):
            raise ConfigError(f"model.vq.downsample must be 1, 2, 4 or 8, got {downsample}")
        self.num_down = int(math.log2(downsample))
        if self.num_down > num_blocks:
            raise ConfigError(
                f"model.vq.downsample={downsample} needs at least {self.num_down} blocks, got {num_blocks}"
            )
        self.downsample = downsample
        self.causal = causal

        def block(n: int, is_causal: bool) -> TransformerBlock:
            return TransformerBlock(n, width, heads, head_dim, ff_dim, dropout, is_causal)

        self.max_frames = max_frames
        # Per-feature statistics of the training data (set once by the stage before
        # training): rotations vary by a few hundredths where translations vary by metres.
        self.register_buffer("feat_mean", torch.zeros(FEATURES))
        self.register_buffer("feat_std", torch.ones(FEATURES))
        self.register_buffer("stats_ready", torch.tensor(False))
        self.input = nn.Linear(FEATURES, width)
        self.enc_pos = nn.Parameter(torch.randn(max_frames, width) * 0.02)
        if decoder == "transformer":
            self.dec_pos = nn.Parameter(torch.randn(-(-max_frames // downsample), width) * 0.02)
        self.enc_blocks = nn.ModuleList(block(n, causal) for n in layers)
        self.downs = nn.ModuleList(Resample(width, down=True) for _ in range(self.num_down))
        self.to_latent = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, latent_dim))
        self.quantizer = ProductQuantizer(latent_dim, **(quantizer or {}))
        if decoder == "conv":
            self.conv_decoder = ConvDecoder(
                latent_dim,
                conv_width,
                outputs,
                self.num_down,
                conv_depth,
                conv_dilation_growth,
                causal_decoder,
            )
        else:
            self.from_latent = nn.Linear(latent_dim, width)
            self.dec_blocks = nn.ModuleList(block(n, causal_decoder) for n in reversed(layers))
            self.ups = nn.ModuleList(Resample(width, down=False) for _ in range(self.num_down))
            self.head = nn.Sequential(
                nn.LayerNorm(width), nn.Linear(width, width), nn.GELU(), nn.Linear(width, outputs)
            )

    @torch.no_grad()
    def set_feature_stats(self, features: torch.Tensor, min_std: float = 0.01) -> None:
        """Normalise inputs with the mean and std of (N, 150) training features."""
        self.feat_mean.copy_(features.mean(0))
        self.feat_std.copy_(features.std(0).clamp(min=min_std))
        self.stats_ready.fill_(True)

    def features(self, rot6d: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
        """The encoder's input features (B, T, 150) of a motion: :func:`motion_features`,
        or :func:`heading_features` with ``trajectory='heading'``."""
        if self.trajectory == "heading":
            return heading_features(rot6d, trans)
        return motion_features(rot6d, trans)

    def _check_length(self, num_frames: int) -> None:
        if num_frames > self.max_frames:
            raise ValueError(
                f"MotionVQ: {num_frames} frames exceed model.vq.max_frames={self.max_frames}"
            )

    def encode_latent(
        self, features: torch.Tensor, valid: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Features (B, T, 150), mask (B, T) -> continuous latents (B, T/f, D) and their mask."""
        b, t, _ = features.shape
        pad = -t % self.downsample
        if pad:
            features = torch.cat([features, features[:, -1:].expand(b, pad, -1)], 1)
            valid = torch.cat([valid, valid.new_zeros(b, pad)], 1)
        self._check_length(t + pad)
        # Padded frames are zeroed wherever they could leak: a merged step may hold a
        # valid frame and a padded one, and the latent must not depend on the padding.
        normed = ((features - self.feat_mean) / self.feat_std).masked_fill(~valid[..., None], 0.0)
        x = self.input(normed) + self.enc_pos[: t + pad]
        for i, blk in enumerate(self.enc_blocks):
            x = blk(x, valid)
            if i < self.num_down:
                x = self.downs[i](x.masked_fill(~valid[..., None], 0.0))
                valid = valid.view(b, -1, 2).any(-1)
        return self.to_latent(x), valid

    def decode_latent(
        self, z: torch.Tensor, latent_valid: torch.Tensor, num_frames: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Quantized latents (B, T/f, D) -> rot6d (B, T, 24, 6) and ground-relative trans (B, T, 3)."""
        self._check_length(num_frames)
        if self.decoder == "conv":
            out = self.conv_decoder(z, latent_valid)[:, :num_frames]
        else:
            out = self._transformer_decode(z, latent_valid)[:, :num_frames]
        b, t, _ = out.shape
        rot6d = out[..., : NUM_JOINTS * 6].reshape(b, t, NUM_JOINTS, 6)
        if self.trajectory == "heading":
            return self._headed(rot6d, out[..., NUM_JOINTS * 6 :])
        return rot6d, self._trajectory(out[..., NUM_JOINTS * 6 :])

    def _transformer_decode(self, z: torch.Tensor, latent_valid: torch.Tensor) -> torch.Tensor:
        """The mirrored transformer blocks and the per-frame head: (B, T, OUTPUTS)."""
        x = self.from_latent(z) + self.dec_pos[: z.shape[1]]
        valid = latent_valid
        n = len(self.dec_blocks)
        for j, blk in enumerate(self.dec_blocks):
            level = n - 1 - j  # the encoder block this one mirrors
            if level < self.num_down:
                x = self.ups[level](x)
                valid = valid.repeat_interleave(2, dim=1)
            x = blk(x, valid)
        return self.head(x)

    def _trajectory(self, out: torch.Tensor, heading: torch.Tensor | None = None) -> torch.Tensor:
        """The head's 3 trajectory channels (normalised units) -> ground-relative trans (B, T, 3);
        with ``heading`` (B, T) radians, the displacements are in each frame's heading and
        are turned into the world before they are summed."""
        trans = out * self.feat_std[POS] + self.feat_mean[POS]
        if self.trajectory == "position":
            return trans
        # metres per frame; the first frame's displacement is zero (it is the origin)
        step = out * self.feat_std[VEL] + self.feat_mean[VEL]
        if heading is not None:
            step = (yaw_matrix(heading).to(step.dtype) @ step.unsqueeze(-1)).squeeze(-1)
        step = torch.cat([torch.zeros_like(step[:, :1]), step[:, 1:]], dim=1)
        ground = step.cumsum(1)
        return torch.stack([ground[..., 0], trans[..., 1], ground[..., 2]], dim=-1)

    def _headed(self, rot6d: torch.Tensor, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``trajectory='heading'``: the heading-free rotations (B, T, 24, 6) and the 4
        trajectory channels (local x, z displacement, height, heading change; normalised
        units) -> world rotations and ground-relative trans (B, T, 3): the heading is the
        sum of its changes, and turns the root and each displacement into the world."""
        change = out[..., 3] * self.feat_std[VEL][1] + self.feat_mean[VEL][1]
        heading = change.cumsum(1)
        trans = self._trajectory(out[..., :3], heading)
        root = turned(rot6d[:, :, 0], heading)
        return torch.cat([root[:, :, None], rot6d[:, :, 1:]], dim=2), trans

    def forward(self, rot6d: torch.Tensor, trans: torch.Tensor, valid: torch.Tensor) -> VQOutput:
        """Encode, quantize and decode a motion batch."""
        z, latent_valid = self.encode_latent(self.features(rot6d, trans), valid)
        quant = self.quantizer(z, latent_valid)
        out6d, out_trans = self.decode_latent(quant.quantized, latent_valid, rot6d.shape[1])
        out6d, out_trans = out6d.float(), out_trans.float()  # Gram-Schmidt and FK in fp32
        rotmat = rot6d_to_matrix(out6d)
        return VQOutput(out6d, rotmat, out_trans, quant.indices, latent_valid, quant)

    @torch.no_grad()
    def encode(
        self, rot6d: torch.Tensor, trans: torch.Tensor, valid: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Indices (B, T/f, K) (code 0 at padded steps) and their mask (B, T/f), from
        :meth:`ProductQuantizer.encode`, in float32 whatever the autocast context:
        validation and ``data.tokens=online`` encode under the trainer's autocast, the
        token cache outside it, and both must give the same tokens."""
        with torch.autocast(rot6d.device.type, enabled=False):
            z, latent_valid = self.encode_latent(self.features(rot6d.float(), trans.float()), valid)
            return self.quantizer.encode(z, latent_valid), latent_valid

    def decode(
        self, indices: torch.Tensor, latent_valid: torch.Tensor, num_frames: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Indices (B, T/f, K) -> rotation matrices (B, T, 24, 3, 3) and trans (B, T, 3),
        from the codes of :meth:`ProductQuantizer.decode`."""
        out6d, trans = self.decode_latent(self.quantizer.decode(indices), latent_valid, num_frames)
        return rot6d_to_matrix(out6d.float()), trans.float()
