"""MotionBatch, the one batch type every stage consumes, and the collate that builds it."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from posegpt.body.kinematics import forward_kinematics


@dataclass
class MotionBatch:
    """A padded batch of motions.

    rot6d (B, T, 24, 6) local rotations, trans (B, T, 3) metres, mask (B, T) True on valid
    frames, action (B,) class ids or (B, C) multi-hot floats, length (B,) valid frames,
    index (B,) positions of the clips in their dataset, fps the common frame rate.
    Padded frames repeat the last valid frame, so they are valid poses, and the mask says
    which frames count. A batch of joints-only data has ``rot6d = trans = None`` and its
    joint ``positions`` (B, T, 24, 3). ``frame_action`` (B, T) long or (B, T, C) float is
    the label of every frame (padding repeats the last valid frame's); left None, it is
    ``action`` repeated over time, so every batch has one. ``style`` (B,) and
    ``frame_style`` (B, T) are the second label's (``data.style_from``) ids, or None when
    the data has no style.
    """

    rot6d: torch.Tensor | None
    trans: torch.Tensor | None
    mask: torch.Tensor
    action: torch.Tensor
    length: torch.Tensor
    index: torch.Tensor
    fps: float
    positions: torch.Tensor | None = None
    frame_action: torch.Tensor | None = None
    style: torch.Tensor | None = None
    frame_style: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.frame_action is None:
            action = self.action.unsqueeze(1)
            self.frame_action = action.expand(-1, self.num_frames, *action.shape[2:]).contiguous()
        if self.style is not None and self.frame_style is None:
            self.frame_style = self.style[:, None].expand(-1, self.num_frames).contiguous()

    @property
    def batch_size(self) -> int:
        return self.mask.shape[0]

    @property
    def num_frames(self) -> int:
        return self.mask.shape[1]

    def joints(self) -> torch.Tensor:
        """(B, T, 24, 3) joint positions: by forward kinematics, or as given (joints-only data)."""
        if self.rot6d is None:
            return self.positions
        return forward_kinematics(self.rot6d, self.trans)

    def to(self, device: torch.device | str) -> MotionBatch:
        values = {
            f.name: getattr(self, f.name).to(device)
            if isinstance(getattr(self, f.name), torch.Tensor)
            else getattr(self, f.name)
            for f in fields(self)
        }
        return MotionBatch(**values)


def collate_motion(items: list[dict]) -> MotionBatch:
    """Pad items (dicts with rot6d (T, 24, 6), trans (T, 3), action, index, fps; or joints
    (T, 24, 3) in place of rot6d and trans; optionally frame_action, (T,) or (T, C), else
    the action of every frame; style and frame_style (T,), on every item or none) to a
    batch."""
    if not items:
        raise ValueError("collate_motion: empty batch")
    fps = {float(item["fps"]) for item in items}
    if len(fps) != 1:
        raise ValueError(f"collate_motion: items have different frame rates {sorted(fps)}")
    motion = ("joints",) if "joints" in items[0] else ("rot6d", "trans")
    lengths = torch.tensor([item[motion[0]].shape[0] for item in items])
    if (lengths == 0).any():
        raise ValueError("collate_motion: zero-length item")
    max_len = int(lengths.max())

    def pad(x: torch.Tensor) -> torch.Tensor:
        extra = max_len - x.shape[0]
        return torch.cat([x, x[-1:].expand(extra, *x.shape[1:])]) if extra else x

    actions = [torch.as_tensor(item["action"]) for item in items]
    padded = {key: torch.stack([pad(item[key]) for item in items]) for key in motion}
    multi = actions[0].ndim > 0
    frame_actions = [
        torch.as_tensor(item["frame_action"])
        if "frame_action" in item
        else action.expand(int(n), *action.shape)
        for item, action, n in zip(items, actions, lengths, strict=True)
    ]
    for frames, n in zip(frame_actions, lengths, strict=True):
        if frames.shape[0] != n:
            raise ValueError(
                f"collate_motion: frame_action has {frames.shape[0]} frames for {int(n)}"
            )
    frame_action = torch.stack([pad(f) for f in frame_actions])
    styled = ["style" in item for item in items]
    if any(styled) and not all(styled):
        raise ValueError("collate_motion: some items have a style and some do not")
    style = frame_style = None
    if all(styled):
        style = torch.tensor([int(item["style"]) for item in items])
        frame_style = torch.stack(
            [
                pad(torch.as_tensor(item["frame_style"]).long())
                if "frame_style" in item
                else torch.full((max_len,), int(item["style"]))
                for item in items
            ]
        )
    return MotionBatch(
        rot6d=padded.get("rot6d"),
        trans=padded.get("trans"),
        positions=padded.get("joints"),
        mask=torch.arange(max_len)[None, :] < lengths[:, None],
        action=torch.stack(actions).float() if multi else torch.stack(actions).long(),
        length=lengths,
        index=torch.tensor([int(item["index"]) for item in items]),
        fps=fps.pop(),
        frame_action=frame_action.float() if multi else frame_action.long(),
        style=style,
        frame_style=frame_style,
    )
