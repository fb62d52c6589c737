"""Generating motions: the prior samples index grids, the frozen VQ decodes them.

Three modes, one function (:func:`generate`):

- from scratch: an action and a length;
- from an initial pose: one observed frame;
- from N observed frames: they are put in the frame the VQ was trained in (canonicalised,
  when the data was), encoded into the first ceil(N / f) latent steps (when N is not a
  multiple of f, the frames that fill the last step are masked, as padding is in
  training, so that step encodes the observed frames only, not a frozen pose; a causal
  encoder makes these indices independent of what follows), the prior continues from
  them, and the decoded motion is put back where the observed frames were, which it then
  starts with verbatim.

The output has exactly the requested number of frames per sample (the decoder is cut to
it), padded to the longest with the last frame repeated.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cache

import torch

from posegpt.body.rotations import matrix_to_rot6d, rot6d_to_matrix
from posegpt.body.transforms import canonical_frame, rotate_global, uncanonicalize
from posegpt.errors import ConfigError
from posegpt.models.gpt import MotionGPT
from posegpt.models.vq import MotionVQ
from posegpt.sampling.indices import sample_indices
from posegpt.sampling.settings import DEFAULT_SAMPLING, SamplingSettings
from posegpt.utils.modes import evaluating

log = logging.getLogger(__name__)

GROUND = (1.0, 0.0, 1.0)


@dataclass
class Generated:
    """Motions padded to the longest: rotmat (B, T, 24, 3, 3) local rotations, trans
    (B, T, 3), length (B,) frames, indices (B, S, K) the sampled grids."""

    rotmat: torch.Tensor
    trans: torch.Tensor
    length: torch.Tensor
    indices: torch.Tensor


def latent_steps(frames: int, factor: int) -> int:
    """Latent steps covering ``frames`` frames at downsampling ``factor``."""
    return -(-frames // factor)


def _check_lengths(length: torch.Tensor, gpt: MotionGPT, vq: MotionVQ) -> None:
    if length.ndim != 1 or (length < 1).any():
        raise ConfigError("generate: lengths must be a (B,) tensor of positive frame counts")
    longest = int(length.max())
    limit = min(gpt.max_frames, vq.max_frames)
    if longest > limit:
        raise ConfigError(
            f"generate: length {longest} exceeds what the models cover ({limit} frames: "
            f"model.prior.max_frames={gpt.max_frames}, model.vq.max_frames={vq.max_frames})"
        )


@cache
def _warn_not_causal() -> None:
    """Once per process (sliding windows encode observed frames at every shift)."""
    log.warning(
        "the VQ encoder is not causal (model.vq.causal=false): the indices of the observed "
        "frames differ from those it produced for whole clips in training"
    )


@torch.inference_mode()
def generate(
    gpt: MotionGPT,
    vq: MotionVQ,
    action: torch.Tensor | None,
    length: torch.Tensor,
    *,
    observed: tuple[torch.Tensor, torch.Tensor] | None = None,
    canonical: bool = True,
    sampling: SamplingSettings = DEFAULT_SAMPLING,
    generator: torch.Generator | None = None,
    keep_observed: bool = True,
) -> Generated:
    """Sample motions of the given actions (B,) or (B, C) and lengths (B,) in frames.

    observed: (rot6d (B, N, 24, 6), trans (B, N, 3)), the first N frames of every sample
    (N = 1: an initial pose). canonical: the VQ's training data was canonicalised
    (``data.canonicalize``). ``sampling`` and ``generator`` go to
    :func:`posegpt.sampling.sample_indices`. ``keep_observed``: the first N frames are the
    observed ones as given (False: the VQ's decoding of them, which the sliding windows of
    :mod:`posegpt.sampling.long` blend with the motion they continue).
    """
    device = gpt.start.device
    length = length.to(device)
    _check_lengths(length, gpt, vq)
    factor = vq.downsample
    frames = int(length.max())
    steps = latent_steps(frames, factor)
    prefix = frame = None
    if observed is not None:
        rot6d, trans = (x.to(device) for x in observed)
        if rot6d.ndim != 4 or rot6d.shape[0] != length.shape[0] or rot6d.shape[1] < 1:
            raise ConfigError(
                "generate: observed rot6d must be (B, N, 24, 6) with N >= 1 for every sample"
            )
        if rot6d.shape[1] > int(length.min()):
            raise ConfigError(
                f"generate: {rot6d.shape[1]} observed frames exceed the shortest length "
                f"({int(length.min())})"
            )
        if not vq.causal:
            _warn_not_causal()
        prefix, frame = _encode_observed(vq, rot6d, trans, canonical)
    indices = sample_indices(
        gpt,
        steps,
        None if action is None else action.to(device),
        length,
        prefix,
        sampling=sampling,
        generator=generator,
    )
    valid = torch.arange(steps, device=device)[None] < -(-length[:, None] // factor)
    with evaluating(vq):
        rotmat, trans_out = vq.decode(indices, valid, frames)
    if observed is not None:
        rotmat, trans_out = _place_after(rotmat, trans_out, frame, canonical)
    if observed is not None and keep_observed:
        n = observed[0].shape[1]
        rotmat[:, :n] = rot6d_to_matrix(observed[0].to(device))
        trans_out[:, :n] = observed[1].to(device)
    last = torch.minimum(torch.arange(frames, device=device)[None], length[:, None] - 1)
    rotmat = rotmat.gather(1, last[..., None, None, None].expand_as(rotmat))
    trans_out = trans_out.gather(1, last[..., None].expand_as(trans_out))
    return Generated(rotmat, trans_out, length, indices)


def _encode_observed(
    vq: MotionVQ,
    rot6d: torch.Tensor,
    trans: torch.Tensor,
    canonical: bool,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The index prefix (B, ceil(N / f), K) of observed frames, and the frame they were
    encoded in (what puts the generated motion back beside them)."""
    b, n = rot6d.shape[:2]
    rotmat = rot6d_to_matrix(rot6d)
    frame: dict[str, torch.Tensor] = {}
    if canonical:
        rot, shift = canonical_frame(rotmat, trans)
        rotmat, trans = rotate_global(rotmat, trans, rot[:, None])
        trans = trans - shift[:, None]
        frame.update(rot=rot, shift=shift)
    frame["start"] = trans[:, 0] * trans.new_tensor(GROUND)
    padded = latent_steps(n, vq.downsample) * vq.downsample
    extra = padded - n
    rotmat = torch.cat([rotmat, rotmat[:, -1:].expand(b, extra, -1, -1, -1)], 1)
    trans = torch.cat([trans, trans[:, -1:].expand(b, extra, -1)], 1)
    # the frames filling the last step are padding, masked as in training (marked valid,
    # the last step would encode a pose frozen for them)
    mask = (torch.arange(padded, device=trans.device) < n).repeat(b, 1)
    with evaluating(vq):
        prefix, _ = vq.encode(matrix_to_rot6d(rotmat), trans, mask)
    return prefix, frame


def _place_after(
    rotmat: torch.Tensor, trans: torch.Tensor, frame: dict[str, torch.Tensor], canonical: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Decoded motion (ground-relative, in the encoding frame) -> the observed frames' world."""
    trans = trans + frame["start"][:, None]
    if canonical:
        rotmat, trans = uncanonicalize(rotmat, trans, frame["rot"], frame["shift"])
    return rotmat, trans
