"""Motion of any length, and sequences of actions, from a prior trained on short crops.

The prior and the VQ cover ``window`` frames (the prior's training crops). Past that,
generation goes on in sliding windows, each one a forecast of the motion so far:

1. the first window is generated as usual (or continues the ``observed`` frames);
2. each later window takes the last ``context`` frames made so far as observed frames:
   they are put in the VQ's canonical frame (first frame at the origin facing +z, as every
   training crop was), encoded into an index prefix, and the prior samples the window's
   remaining steps after it; the decoded window is placed back where the context was;
3. over the last ``blend`` context frames the motion so far fades into the new window's
   decoding of them (6D rotations and translations interpolated, then re-orthonormalised),
   so the shift leaves no seam: the two agree up to the VQ's reconstruction error, which is
   spread over ``blend`` frames instead of one. Observed frames are never faded: they
   stay as given, and the first window continues them as a forecast does.

What is recomputed at a shift: the context's indices (encoded anew in the window's frame)
and the prior's keys and values for them (a prefill of ``context / f`` steps); within a
window every step reuses the KV cache. Re-anchoring is what keeps the windows in the
prior's training distribution: with learned absolute positions and a trajectory measured
from each crop's first frame, indices kept from an earlier window would carry positions and
displacements no training crop began with.

Action sequences: ``frame_action`` gives the label of every frame (``(B, T)`` ids or
``(B, T, C)`` multi-hot). A window begins at every switch (one shared by the whole batch:
the switches of all samples are used), conditioned on the new action with the previous
action's last ``context`` frames as its start, so the prior makes the transition from real
context whatever its conditioning strategy (``token`` included: the window's start token
carries the new action).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from posegpt.body.rotations import matrix_to_rot6d, rot6d_to_matrix
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.errors import ConfigError
from posegpt.models.gpt import MotionGPT
from posegpt.models.vq import MotionVQ
from posegpt.sampling.motion import Generated, generate
from posegpt.sampling.settings import DEFAULT_SAMPLING, SamplingSettings

DEFAULT_BLEND = 8  # frames over which a window fades into the next
# frames a window makes past the ones it keeps, unless it reaches the end: the prior's last
# steps of a crop learned how clips end (a minute of running slowed to 0.6x its speed,
# benchmarks/RESULTS.md, "long motion on real data")
DEFAULT_TAIL = 4


def check_windows(
    window: int, context: int, switch_context: int | None = None, tail: int = 0
) -> None:
    """Refuse a context outside the window, a tail that leaves a window nothing to add,
    and a switch context a window cannot hold: a window that begins at a switch adds up
    to ``window - context`` frames after its ``switch_context``, so more than ``context``
    would take it past the ``window`` frames the prior covers, and none would start the
    new action at the origin, facing +z."""
    if not 0 < context < window:
        raise ConfigError(f"the context ({context} frames) must be within the window ({window})")
    if isinstance(tail, bool) or not isinstance(tail, int) or not 0 <= tail < window - context:
        raise ConfigError(
            f"tail={tail} must be from 0 to less than the {window - context} frames a window "
            f"adds after its {context} context frames"
        )
    if switch_context is not None and not 0 < switch_context <= context:
        raise ConfigError(
            f"switch_context={switch_context} must be from 1 to the context ({context} "
            f"frames): a window at a switch adds up to {window - context} frames to it and "
            f"must fit in the {window}-frame window (null: the context)"
        )


def window_plan(
    total: int,
    window: int,
    context: int,
    switches: list[int],
    start: int = 0,
    tail: int = 0,
) -> list[tuple[int, int]]:
    """The frames [begin, end) each window adds to a motion of ``total`` frames that has
    ``start`` frames already: the first window (``start = 0``) adds up to ``window``
    frames, each later one up to ``window - context`` after its context, less the
    ``tail`` frames a window makes and drops unless it reaches the end, and a window
    begins at every switch."""
    check_windows(window, context, tail=tail)
    cuts = sorted({s for s in switches if start < s < total})
    plan = []
    begin = start
    while begin < total:
        full = begin + (window if begin == 0 else window - context)
        end = total if full >= total else full - tail
        later = [c for c in cuts if c > begin]
        if later:
            end = min(end, later[0])
        plan.append((begin, end))
        begin = end
    return plan


def switch_frames(frame_action: torch.Tensor) -> list[int]:
    """The frames where any sample's label changes (for ``(B, T)`` or ``(B, T, C)``)."""
    changed = frame_action[:, 1:] != frame_action[:, :-1]
    if changed.ndim == 3:
        changed = changed.any(-1)
    return (changed.any(0).nonzero().flatten() + 1).tolist()


def _fade(
    rotmat: torch.Tensor,
    trans: torch.Tensor,
    new_rotmat: torch.Tensor,
    new_trans: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, n, ...) frames of two versions of the same stretch, the first fading into the
    second (weights 1/(n+1) .. n/(n+1) of the second)."""
    n = rotmat.shape[1]
    w = torch.arange(1, n + 1, device=rotmat.device, dtype=trans.dtype) / (n + 1)
    six = torch.lerp(matrix_to_rot6d(rotmat), matrix_to_rot6d(new_rotmat), w[None, :, None, None])
    return rot6d_to_matrix(six), torch.lerp(trans, new_trans, w[None, :, None])


@torch.inference_mode()
def generate_long(
    gpt: MotionGPT,
    vq: MotionVQ,
    frame_action: torch.Tensor | None,
    total: int,
    *,
    window: int,
    context: int,
    batch: int | None = None,
    blend: int = DEFAULT_BLEND,
    observed: tuple[torch.Tensor, torch.Tensor] | None = None,
    per_step: bool = False,
    switch_context: int | None = None,
    tail: int = DEFAULT_TAIL,
    progress: Callable[[int, int], None] | None = None,
    canonical: bool = True,
    sampling: SamplingSettings = DEFAULT_SAMPLING,
    generator: torch.Generator | None = None,
) -> Generated:
    """Motions (B, total frames) in sliding windows (see the module docstring).

    frame_action: (B, total) ids, (B, total, C) multi-hot, or None for an unconditioned
    prior (then ``batch`` gives B); window: frames a window covers (the prior's trained
    length); context: frames of the motion so far each later window starts from; blend:
    frames faded at each shift (at most ``context``); observed: (rot6d (B, N, 24, 6),
    trans (B, N, 3)) frames the motion starts with; per_step: condition a prior trained on
    per-step labels on the label of every latent step of a window (its context's
    included), else each window on the action at its first new frame. switch_context: the
    context frames of a window that begins at a switch of action, 1 to ``context`` (None:
    ``context``): fewer let the new action take over sooner. tail: frames each window
    that does not reach the end makes past the ones it keeps, and drops (the next window
    makes them again from context): the prior's last steps of a crop learned how clips
    end, which a motion that goes on should not take up. progress: called with
    (frames made, ``total``) after each window (a server's progress bar). canonical,
    sampling, generator: as :func:`posegpt.sampling.generate`. The returned indices are
    the windows' grids, each in its own window's frame (its context's and dropped steps
    included), one after the other.
    """
    check_windows(window, context, switch_context, tail)
    if frame_action is not None and frame_action.shape[1] != total:
        raise ConfigError(f"frame_action covers {frame_action.shape[1]} frames, not {total}")
    b = frame_action.shape[0] if frame_action is not None else batch
    if b is None:
        raise ConfigError("generate_long: give frame_action or batch")
    device = gpt.start.device
    switches = switch_frames(frame_action) if frame_action is not None else []
    rotmat = torch.zeros(b, 0, NUM_JOINTS, 3, 3, device=device)
    trans = torch.zeros(b, 0, 3, device=device)
    if observed is not None:
        rotmat = rot6d_to_matrix(observed[0].to(device))
        trans = observed[1].to(device).float().clone()
    grids = []
    given = rotmat.shape[1]
    for begin, end in window_plan(total, window, context, switches, start=given, tail=tail):
        c = min(
            context if begin not in switches or switch_context is None else switch_context, begin
        )
        dropped = min(tail, total - end)  # made and dropped: the next window remakes them
        action = None
        if frame_action is not None and per_step:  # a label per step, the context's too
            action = frame_action[:, begin - c : end + dropped : vq.downsample].to(device)
        elif frame_action is not None:
            action = frame_action[:, begin].to(device)
        start = None
        if c:
            start = (
                matrix_to_rot6d(rotmat[:, begin - c : begin]),
                trans[:, begin - c : begin].clone(),
            )
        length = torch.full((b,), c + end - begin + dropped, device=device)
        out = generate(
            gpt,
            vq,
            action,
            length,
            observed=start,
            canonical=canonical,
            sampling=sampling,
            generator=generator,
            keep_observed=False,
        )
        grids.append(out.indices)
        if c and begin > given:
            k = min(blend, c, begin - given)  # the observed frames stay as given
            faded = _fade(
                rotmat[:, begin - k : begin],
                trans[:, begin - k : begin],
                out.rotmat[:, c - k : c],
                out.trans[:, c - k : c],
            )
            rotmat[:, begin - k : begin], trans[:, begin - k : begin] = faded
        keep = c + end - begin
        rotmat = torch.cat([rotmat, out.rotmat[:, c:keep]], 1)
        trans = torch.cat([trans, out.trans[:, c:keep]], 1)
        if progress is not None:
            progress(end, total)
    length = torch.full((b,), total, device=device)
    return Generated(rotmat, trans, length, torch.cat(grids, 1))
