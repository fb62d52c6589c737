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
    which frames count.
    """

    rot6d: torch.Tensor
    trans: torch.Tensor
    mask: torch.Tensor
    action: torch.Tensor
    length: torch.Tensor
    index: torch.Tensor
    fps: float

    @property
    def batch_size(self) -> int:
        return self.rot6d.shape[0]

    @property
    def num_frames(self) -> int:
        return self.rot6d.shape[1]

    def joints(self) -> torch.Tensor:
        """(B, T, 24, 3) joint positions by forward kinematics."""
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
    """Pad items (dicts with rot6d (T, 24, 6), trans (T, 3), action, index, fps) to a batch."""
    if not items:
        raise ValueError("collate_motion: empty batch")
    fps = {float(item["fps"]) for item in items}
    if len(fps) != 1:
        raise ValueError(f"collate_motion: items have different frame rates {sorted(fps)}")
    lengths = torch.tensor([item["rot6d"].shape[0] for item in items])
    if (lengths == 0).any():
        raise ValueError("collate_motion: zero-length item")
    max_len = int(lengths.max())

    def pad(x: torch.Tensor) -> torch.Tensor:
        extra = max_len - x.shape[0]
        return torch.cat([x, x[-1:].expand(extra, *x.shape[1:])]) if extra else x

    actions = [torch.as_tensor(item["action"]) for item in items]
    return MotionBatch(
        rot6d=torch.stack([pad(item["rot6d"]) for item in items]),
        trans=torch.stack([pad(item["trans"]) for item in items]),
        mask=torch.arange(max_len)[None, :] < lengths[:, None],
        action=torch.stack(actions).float() if actions[0].ndim else torch.stack(actions).long(),
        length=lengths,
        index=torch.tensor([int(item["index"]) for item in items]),
        fps=fps.pop(),
    )
