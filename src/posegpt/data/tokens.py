"""The training set as VQ indices, encoded once and cached (``data.tokens=cache``).

A frozen VQ encoder turns each training clip into a (T/f, K) index grid; encoding it at
every step of the prior's training would cost more than the prior itself. The cache
holds ``copies`` encodings of every clip, each of its own random crop and augmentation
(drawn the way training crops are), and an epoch serves one copy of every clip, chosen by
the sampler's per-sample seed, so shuffling and resuming stay exact. Each copy keeps the
label of its crop (a mirrored copy of a sided class has its twin's label).

The cache file is named by a fingerprint of the VQ weights, the training clips and the
crop / augmentation settings: changing the VQ checkpoint or the data builds a new one.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.clips import fingerprint
from posegpt.data.datamodule import MotionDataset

log = logging.getLogger(__name__)

CACHE_VERSION = 2
Encoder = Callable[[MotionBatch], tuple[torch.Tensor, torch.Tensor]]


@dataclass
class TokenBatch:
    """A padded batch of index grids: indices (B, S, K), mask (B, S) True on valid steps,
    action (B,) ids or (B, C) multi-hot (or per step), length (B,) frames of the encoded
    crops, index (B,) clip positions in their dataset, style (B,) (or per step) style ids
    or None."""

    indices: torch.Tensor
    mask: torch.Tensor
    action: torch.Tensor
    length: torch.Tensor
    index: torch.Tensor
    style: torch.Tensor | None = None

    @property
    def batch_size(self) -> int:
        return self.indices.shape[0]

    def to(self, device: torch.device | str) -> TokenBatch:
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return TokenBatch(**{k: v if v is None else v.to(device) for k, v in values.items()})


def collate_tokens(items: list[dict]) -> TokenBatch:
    """Pad items (dicts with indices (S, K), action, length, index, and style on every
    item or none) to a batch."""
    steps = torch.tensor([item["indices"].shape[0] for item in items])
    longest = int(steps.max())
    indices = torch.zeros(len(items), longest, items[0]["indices"].shape[1], dtype=torch.long)
    for row, item in enumerate(items):
        indices[row, : item["indices"].shape[0]] = item["indices"]
    actions = [torch.as_tensor(item["action"]) for item in items]
    return TokenBatch(
        indices=indices,
        mask=torch.arange(longest)[None, :] < steps[:, None],
        action=torch.stack(actions).float() if actions[0].ndim else torch.stack(actions).long(),
        length=torch.tensor([int(item["length"]) for item in items]),
        index=torch.tensor([int(item["index"]) for item in items]),
        style=torch.tensor([int(item["style"]) for item in items]) if "style" in items[0] else None,
    )


class TokenDataset(Dataset):
    """``copies`` cached index grids per clip, keyed like :class:`MotionDataset`.

    Arrays are entry-major, entry = clip * copies + copy: indices (E, S, K) padded,
    steps (E,) valid steps, lengths (E,) frames, and labels (E,) or (E, C), each the
    label of its entry's crop; styles (E,) their style ids, or None.
    """

    def __init__(
        self,
        indices: np.ndarray,
        steps: np.ndarray,
        lengths: np.ndarray,
        labels: np.ndarray,
        copies: int,
        styles: np.ndarray | None = None,
    ) -> None:
        if len(indices) != len(labels) or len(indices) % copies:
            raise ValueError("TokenDataset: expected copies x clips index grids and labels")
        if styles is not None and len(styles) != len(labels):
            raise ValueError("TokenDataset: expected a style per index grid")
        self.indices, self.steps, self.lengths = indices, steps, lengths
        self.labels, self.copies, self.styles = labels, copies, styles

    def __len__(self) -> int:
        return len(self.labels) // self.copies

    def __getitem__(self, key: int | tuple[int, int | None]) -> dict:
        index, seed = key if isinstance(key, tuple) else (key, None)
        entry = index * self.copies + (seed % self.copies if seed is not None else 0)
        label = self.labels[entry]
        item = {
            "indices": torch.from_numpy(self.indices[entry, : self.steps[entry]].astype(np.int64)),
            "action": int(label) if np.ndim(label) == 0 else label.astype(np.float32),
            "length": int(self.lengths[entry]),
            "index": index,
        }
        if self.styles is not None:
            item["style"] = int(self.styles[entry])
        return item

    def save(self, path: Path, key: str) -> None:
        """Write atomically (an interrupted write leaves nothing) with the cache key."""
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        os.close(fd)
        try:
            with open(tmp, "wb") as f:
                np.savez(
                    f,
                    indices=self.indices,
                    steps=self.steps,
                    lengths=self.lengths,
                    labels=self.labels,
                    copies=np.int64(self.copies),
                    key=np.array(key),
                    **({} if self.styles is None else {"styles": self.styles}),
                )
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    @classmethod
    def load(cls, path: Path, key: str) -> TokenDataset | None:
        """The cache at ``path``, or None when it is missing, unreadable or not for ``key``."""
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
            if str(arrays["key"]) != key:
                raise ValueError(f"its key {arrays['key']} is not {key}")
            return cls(
                arrays["indices"],
                arrays["steps"],
                arrays["lengths"],
                arrays["labels"],
                int(arrays["copies"]),
                arrays.get("styles"),
            )
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
            log.warning("token cache %s is unusable (%s); rebuilding it", path, err)
            return None


def state_digest(module: torch.nn.Module) -> str:
    """A hash of a module's parameters and buffers (what its outputs depend on)."""
    h = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def clips_digest(dataset: MotionDataset) -> str:
    """A hash of a dataset's clips (poses, translations, labels, frame rates)."""
    h = hashlib.sha256()
    for clip in dataset.clips:
        for arr in (clip.poses, clip.trans, np.asarray(clip.label), np.asarray(clip.fps)):
            h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:16]


def cache_key(vq: torch.nn.Module, dataset: MotionDataset, copies: int, seed: int) -> str:
    """The fingerprint naming the token cache of ``dataset`` encoded by ``vq`` (transition
    crops' settings and the clips' styles only where they are on, so caches without them
    keep their names)."""
    transitions = (
        {"transitions": [dataset.transition_prob, dataset.transition_frames]}
        if dataset.transition_prob > 0
        else {}
    )
    if dataset.styles is not None:
        transitions["styles"] = hashlib.sha256(np.asarray(dataset.styles).tobytes()).hexdigest()[
            :16
        ]
    return fingerprint(
        {
            **transitions,
            "version": CACHE_VERSION,
            "vq": state_digest(vq),
            "clips": clips_digest(dataset),
            "seq_len": dataset.seq_len,
            "canonical": dataset.canonical,
            "random_yaw": dataset.random_yaw,
            "mirror_prob": dataset.mirror_prob,
            "mirror_labels": dataset.mirror_labels,
            "copies": copies,
            "seed": seed,
        }
    )


def copy_seed(seed: int, copy: int, index: int) -> int:
    """The crop / augmentation seed of one copy of one clip."""
    return int(np.random.SeedSequence([seed, copy, index]).generate_state(1)[0])


@torch.no_grad()
def encode_dataset(
    dataset: MotionDataset,
    encode: Encoder,
    copies: int,
    seed: int,
    device: torch.device | str = "cpu",
    batch_size: int = 256,
) -> TokenDataset:
    """Encode ``copies`` random crops of every clip of ``dataset`` with ``encode``."""
    if len(dataset) == 0 or copies < 1:
        raise ValueError("encode_dataset: needs clips and at least one copy")
    keys = [(i, copy_seed(seed, c, i)) for i in range(len(dataset)) for c in range(copies)]
    grids, steps, lengths, labels, styles = [], [], [], [], []
    for start in range(0, len(keys), batch_size):
        batch = collate_motion([dataset[k] for k in keys[start : start + batch_size]])
        indices, mask = encode(batch.to(device))
        grids.extend(indices.cpu().numpy())
        steps.append(mask.sum(1).cpu().numpy())
        lengths.append(batch.length.numpy())
        labels.append(batch.action.numpy())
        if batch.style is not None:
            styles.append(batch.style.numpy())
    longest = max(len(g) for g in grids)
    top = max(int(g.max()) for g in grids)
    dtype = np.int16 if top < 2**15 else np.int32
    padded = np.zeros((len(grids), longest, grids[0].shape[1]), dtype=dtype)
    for row, grid in enumerate(grids):
        padded[row, : len(grid)] = grid
    return TokenDataset(
        padded,
        np.concatenate(steps),
        np.concatenate(lengths),
        np.concatenate(labels),
        copies,
        np.concatenate(styles) if styles else None,
    )
