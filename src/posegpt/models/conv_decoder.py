"""A convolutional VQ decoder: latent steps to frames by interpolation and 1D convolutions.

The transformer decoder reads each latent step out as ``f`` frames through one linear
layer, so nothing ties a frame to its neighbours: decoded motion jitters and feet slide.
This decoder is the design of T2M-GPT (Zhang et al., CVPR 2023) and MoMask (Guo et al.,
CVPR 2024): per upsampling level, residual blocks of dilated 1D convolutions (dilation
growing by ``dilation_growth``, reversed, so the widest context comes first), then x2
nearest-neighbour upsampling and a convolution of kernel 3; a last convolution maps to the
output channels. Every output frame is a smooth function of a window of latent steps.

``causal=True`` pads every convolution on the left only, so frame t depends on latent
steps up to the one holding t (a causal decoder, as ``model.vq.causal_decoder``).
Padded latent steps are zeroed before every convolution, so valid frames never depend
on what the padding held.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class CausalConv1d(nn.Conv1d):
    """A 1D convolution padded to keep the length: centred, or on the left only."""

    def __init__(
        self, c_in: int, c_out: int, kernel: int, dilation: int = 1, causal: bool = False
    ) -> None:
        super().__init__(c_in, c_out, kernel, dilation=dilation)
        reach = dilation * (kernel - 1)
        self.pad = (reach, 0) if causal else (reach // 2, reach - reach // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(F.pad(x, self.pad))


class ResidualBlock(nn.Module):
    """x + conv1(relu(conv_d(relu(x)))): one dilated residual unit."""

    def __init__(self, width: int, dilation: int, causal: bool) -> None:
        super().__init__()
        self.conv = CausalConv1d(width, width, 3, dilation, causal)
        self.mix = nn.Conv1d(width, width, 1)

    def forward(self, x: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        return x + self.mix(F.relu(self.conv(F.relu(x) * keep)))


class ConvDecoder(nn.Module):
    """Latents (B, S, D) with their mask (B, S) -> outputs (B, S * 2^levels, out_dim).

    Args:
        latent_dim: D; width: the channels; out_dim: output channels per frame.
        levels: x2 upsampling steps (log2 of the VQ's downsampling factor, 0 for f = 1).
        depth: residual blocks per level (and after the input when ``levels`` is 0).
        dilation_growth: the dilations are growth^0 .. growth^(depth - 1), reversed.
        causal: left-padded convolutions.
    """

    def __init__(
        self,
        latent_dim: int,
        width: int,
        out_dim: int,
        levels: int,
        depth: int = 3,
        dilation_growth: int = 3,
        causal: bool = False,
    ) -> None:
        super().__init__()
        self.levels = levels
        dilations = [dilation_growth**i for i in reversed(range(depth))]
        self.input = CausalConv1d(latent_dim, width, 3, causal=causal)
        self.stages = nn.ModuleList(
            nn.ModuleList(ResidualBlock(width, d, causal) for d in dilations)
            for _ in range(max(levels, 1))
        )
        self.smooth = nn.ModuleList(
            CausalConv1d(width, width, 3, causal=causal) for _ in range(levels)
        )
        self.out = nn.ModuleList(
            [
                CausalConv1d(width, width, 3, causal=causal),
                CausalConv1d(width, out_dim, 3, causal=causal),
            ]
        )

    def forward(self, z: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        keep = valid[:, None].to(z.dtype)  # (B, 1, S)
        x = F.relu(self.input(z.transpose(1, 2) * keep))
        for i, blocks in enumerate(self.stages):
            for block in blocks:
                x = block(x, keep)
            if i < self.levels:
                x = F.interpolate(x * keep, scale_factor=2.0, mode="nearest")
                keep = keep.repeat_interleave(2, dim=2)
                x = self.smooth[i](x * keep)
        x = F.relu(self.out[0](x * keep))
        return self.out[1](x * keep).transpose(1, 2)
