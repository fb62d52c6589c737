"""MotionDataModule, the base of every dataset, and the per-clip dataset it serves.

A subclass only says how to get its clips (:meth:`MotionDataModule.load_split`, plus
:meth:`MotionDataModule.prepare_data` for one-off conversion); the base validates them,
resamples them to ``fps``, and serves crops (random in training, centred in evaluation)
that are canonicalised (first frame facing +z above the origin), augmented in training
(random yaw, mirror with left/right swap, and the label of a sided class swapped with
its twin's), converted to 6D and collated into
:class:`~posegpt.data.batch.MotionBatch` with a validity mask. Per-frame labels go along:
cropped, resampled (nearest frame) and mirrored with the motion. Joints-only clips get the
same crops, canonicalisation and augmentation on their joint positions.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from torch.utils.data import DataLoader, Dataset

from posegpt.body.rotations import (
    axis_angle_to_matrix,
    matrix_to_rot6d,
    yaw_matrix,
)
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.body.transforms import (
    canonicalize,
    canonicalize_joints,
    mirror,
    mirror_joints,
    resample,
    resample_joints,
    rotate_global,
    rotate_joints,
)
from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.clips import Clip, SkipReport, validate_clips
from posegpt.data.sampler import SeededSampler
from posegpt.data.transitions import join, switch_frame
from posegpt.errors import BadInputError, ConfigError

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
SIDES = ("left", "right")


def mirror_label_map(
    pairs: Mapping[str, str] | None, class_names: Sequence[str], mirror_prob: float
) -> list[int]:
    """The class each class becomes when its clip is mirrored, from name pairs
    (``data.augment.mirror_labels``), made symmetric: ``{a: b}`` maps b to a too.

    Refuses unknown names, a class paired with two others, and, when clips get mirrored
    (``mirror_prob > 0``), a class whose name says a side ("left" or "right") that is not
    in the map: its mirrored clips would keep a wrong label. A class that is its own
    mirror image despite its name is mapped to itself.
    """
    key = "data.augment.mirror_labels"
    if not isinstance(pairs, Mapping | None):
        raise ConfigError(f"{key} must map class names to class names, got {pairs!r}")
    index = {name: i for i, name in enumerate(class_names)}
    twin = list(range(len(class_names)))
    paired: set[int] = set()
    for a, b in (pairs or {}).items():
        for name in (a, b):
            if not isinstance(name, str):
                raise ConfigError(f"{key}: {name!r} is not a class name (map names to names)")
            if name not in index:
                raise ConfigError(
                    f"{key}: unknown class {name!r} (classes: {', '.join(class_names)})"
                )
        i, j = index[a], index[b]
        for x, y in ((i, j), (j, i)):
            if x in paired and twin[x] != y:
                raise ConfigError(
                    f"{key}: {class_names[x]!r} is paired with both "
                    f"{class_names[twin[x]]!r} and {class_names[y]!r}"
                )
        twin[i], twin[j] = j, i
        paired.update((i, j))
    if mirror_prob > 0:
        sided = [
            name
            for i, name in enumerate(class_names)
            if i not in paired and any(side in name.lower() for side in SIDES)
        ]
        if sided:
            raise ConfigError(
                f"data.augment.mirror_prob={mirror_prob:g} mirrors training clips, but the "
                f"classes {', '.join(map(repr, sided))} name a side and are not in {key}: "
                "pair each with its mirrored class (a class that is its own mirror image "
                "with itself), or set data.augment.mirror_prob=0"
            )
    return twin


class MotionDataset(Dataset):
    """Crops of clips, as dicts for :func:`collate_motion`.

    Indexed by ``(clip index, sample seed)`` from :class:`SeededSampler`: a seed means a
    training sample (random crop and augmentation drawn from it), None an evaluation
    sample (centre crop, no augmentation). A plain int index is an evaluation sample.
    ``mirror_labels`` (from :func:`mirror_label_map`) gives a mirrored crop's label,
    and its frames' labels (``frame_action``: the clip's per-frame labels, or its label
    repeated).

    With ``transition_prob``, that fraction of training samples is a transition: a crop
    of the clip joined to a crop of a clip of another label
    (:func:`posegpt.data.transitions.join`, blended over ``transition_frames`` frames),
    ``seq_len`` frames in all where the two clips have them, at least twice the blend
    from each, the frames' labels switching at the blend's middle (to the label in force
    in the second crop: for clips with per-frame labels, the partner is chosen by clip
    label), the sample's label the first clip's. Clips shorter than twice the blend are
    never joined (their samples stay plain crops).
    """

    def __init__(
        self,
        clips: Sequence[Clip],
        seq_len: int,
        canonical: bool = True,
        random_yaw: bool = False,
        mirror_prob: float = 0.0,
        mirror_labels: Sequence[int] | None = None,
        transition_prob: float = 0.0,
        transition_frames: int = 8,
        styles: Sequence[int] | None = None,
    ) -> None:
        self.clips = list(clips)
        if styles is not None and len(styles) != len(self.clips):
            raise ValueError(
                f"MotionDataset: {len(styles)} styles for {len(self.clips)} clips (one per clip)"
            )
        self.styles = None if styles is None else [int(s) for s in styles]
        self.seq_len = seq_len
        self.canonical = canonical
        self.random_yaw = random_yaw
        self.mirror_prob = mirror_prob
        self.mirror_labels = None if mirror_labels is None else [int(i) for i in mirror_labels]
        self.transition_prob = float(transition_prob)
        self.transition_frames = int(transition_frames)
        if self.transition_prob > 0 and 3 * self.transition_frames > seq_len:
            raise ValueError(
                f"MotionDataset: transition_frames={transition_frames} needs seq_len >= "
                f"{3 * self.transition_frames} (each clip gives at least twice the blend)"
            )
        self.partners = self._transition_partners() if self.transition_prob > 0 else {}

    def __len__(self) -> int:
        return len(self.clips)

    def labels(self) -> list:
        return [clip.label for clip in self.clips]

    def __getitem__(self, key: int | tuple[int, int | None]) -> dict:
        index, seed = key if isinstance(key, tuple) else (key, None)
        clip = self.clips[index]
        rng = np.random.default_rng(seed) if seed is not None else None
        if (
            rng is not None
            and self.transition_prob > 0
            and self._joinable(clip)
            and int(clip.label) in self.partners
            and rng.random() < self.transition_prob
        ):
            return self._transition_item(index, rng)
        n = clip.num_frames
        length = min(n, self.seq_len)
        start = int(rng.integers(0, n - length + 1)) if rng is not None else (n - length) // 2
        mirrored = rng is not None and rng.random() < self.mirror_prob
        meta = self._meta(index, self._frame_labels(clip, start, length), mirrored)
        if self.styles is not None:
            meta.update(self._style_meta([(index, length)]))
        if clip.joints_only:
            joints = self._joints_item(clip.joints[start : start + length], rng, mirrored)
            return {"joints": joints, **meta}
        aa, trans = self._piece(clip, start, length, mirrored)
        return {**self._posed(axis_angle_to_matrix(aa), trans, rng), **meta}

    def _transition_partners(self) -> dict[int, np.ndarray]:
        """For each label, the clips a transition from it may go to: those of other
        labels that can be joined (:meth:`_joinable`). Single labels only."""
        if any(np.ndim(clip.label) for clip in self.clips):
            raise ValueError("MotionDataset: transitions need one label per clip, not multi-hot")
        labels = np.array([int(clip.label) for clip in self.clips], dtype=np.int64)
        joinable = np.array([self._joinable(clip) for clip in self.clips], dtype=bool)
        partners = {}
        for label in np.unique(labels).tolist():
            pool = np.flatnonzero((labels != label) & joinable)
            if len(pool):
                partners[label] = pool
        return partners

    def _joinable(self, clip: Clip) -> bool:
        """Whether a clip can take part in a transition: rotations, and at least twice
        the blend's frames."""
        return not clip.joints_only and clip.num_frames >= 2 * self.transition_frames

    def _transition_item(self, index: int, rng: np.random.Generator) -> dict:
        """A training sample that goes from this (joinable) clip's action to another's
        (see the class docstring)."""
        clip, blend_frames = self.clips[index], self.transition_frames
        other_index = int(rng.choice(self.partners[int(clip.label)]))
        other = self.clips[other_index]
        # the first clip's frames: at least twice the blend from each clip, and seq_len in
        # all where the two clips have them (else as many as they have)
        top = min(clip.num_frames, self.seq_len - blend_frames)
        low = max(2 * blend_frames, self.seq_len + blend_frames - other.num_frames)
        first = int(rng.integers(low, top + 1)) if low <= top else top
        second = min(self.seq_len - first + blend_frames, other.num_frames)
        start_a = int(rng.integers(0, clip.num_frames - first + 1))
        start_b = int(rng.integers(0, other.num_frames - second + 1))
        mirrored = rng.random() < self.mirror_prob
        aa_a, trans_a = self._piece(clip, start_a, first, mirrored)
        aa_b, trans_b = self._piece(other, start_b, second, mirrored)
        rotmat, trans = join(
            axis_angle_to_matrix(aa_a.double()),
            trans_a.double(),
            axis_angle_to_matrix(aa_b.double()),
            trans_b.double(),
            blend_frames,
        )
        switch = switch_frame(first, blend_frames)
        frames = np.concatenate(
            [
                self._frame_labels(clip, start_a, first)[:switch],
                self._frame_labels(other, start_b, second)[blend_frames // 2 :],
            ]
        )
        meta = self._meta(index, frames, mirrored)
        if self.styles is not None:
            meta.update(self._style_meta([(index, switch), (other_index, len(frames) - switch)]))
        return {**self._posed(rotmat.to(trans_a.dtype), trans.to(trans_a.dtype), rng), **meta}

    def _style_meta(self, pieces: list[tuple[int, int]]) -> dict:
        """A sample's ``style`` (its first piece's clip's) and ``frame_style``: each piece
        (clip index, frames) in turn."""
        frames = np.concatenate([np.full(n, self.styles[i], dtype=np.int64) for i, n in pieces])
        return {"style": self.styles[pieces[0][0]], "frame_style": torch.from_numpy(frames)}

    def _frame_labels(self, clip: Clip, start: int, length: int) -> np.ndarray:
        """The labels of ``length`` frames of a clip from ``start``: its per-frame labels,
        or its label repeated."""
        if clip.frame_labels is None:
            label = np.asarray(clip.label)
            return np.broadcast_to(label, (length, *label.shape))
        return clip.frame_labels[start : start + length]

    def _meta(self, index: int, frames: np.ndarray, mirrored: bool) -> dict:
        """A sample's labels (the clip's, its frames'), clip index and frame rate."""
        clip = self.clips[index]
        multi = np.ndim(clip.label) > 0
        return {
            "action": self._label(clip.label, mirrored),
            "frame_action": torch.as_tensor(
                np.ascontiguousarray(self._label(frames, mirrored, multi=multi))
            ),
            "index": index,
            "fps": clip.fps,
        }

    @staticmethod
    def _piece(
        clip: Clip, start: int, length: int, mirrored: bool
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Axis-angle poses (length, 24, 3) and translation (length, 3) of a clip's
        frames, mirrored if asked."""
        aa = torch.from_numpy(np.ascontiguousarray(clip.poses[start : start + length])).view(
            length, NUM_JOINTS, 3
        )
        trans = torch.from_numpy(np.ascontiguousarray(clip.trans[start : start + length]))
        if mirrored:
            aa, trans = mirror(aa, trans)
        return aa, trans

    def _posed(
        self, rotmat: torch.Tensor, trans: torch.Tensor, rng: np.random.Generator | None
    ) -> dict:
        """A crop's model inputs: canonicalised, turned at random in training if asked."""
        if self.canonical:
            rotmat, trans = canonicalize(rotmat, trans)
        if rng is not None and self.random_yaw:
            angle = torch.tensor(rng.uniform(-np.pi, np.pi), dtype=trans.dtype)
            rotmat, trans = rotate_global(rotmat, trans, yaw_matrix(angle))
        return {"rot6d": matrix_to_rot6d(rotmat), "trans": trans}

    def _label(
        self, label: int | np.ndarray, mirrored: bool, multi: bool | None = None
    ) -> int | np.ndarray:
        """The label of a crop, or its frames' labels (``multi``: whether they are
        multi-hot, by default when ``label`` has a dimension): a mirrored crop of a sided
        class gets its twin's."""
        if not mirrored or self.mirror_labels is None:
            return label
        if np.ndim(label) if multi is None else multi:
            # multi-hot: class c of the crop is class twin[c] of the clip
            return np.asarray(label)[..., self.mirror_labels]
        if np.ndim(label):
            return np.asarray(self.mirror_labels)[np.asarray(label)]
        return self.mirror_labels[int(label)]

    def _joints_item(
        self, joints: np.ndarray, rng: np.random.Generator | None, mirrored: bool
    ) -> torch.Tensor:
        """The crop of a joints-only clip, with the same transforms as a poses crop."""
        joints = torch.from_numpy(np.ascontiguousarray(joints))
        if mirrored:
            joints = mirror_joints(joints)
        if self.canonical:
            joints = canonicalize_joints(joints)
        if rng is not None and self.random_yaw:
            angle = torch.tensor(rng.uniform(-np.pi, np.pi), dtype=joints.dtype)
            joints = rotate_joints(joints, yaw_matrix(angle))
        return joints


class MotionDataModule(L.LightningDataModule):
    """Base datamodule: validation, resampling, crops, augmentation, batching.

    Args:
        num_classes: size of the label set; labels are 0..num_classes-1 (or multi-hot).
        class_names: one name per class.
        fps: frame rate every clip is resampled to.
        seq_len: longest crop in frames; shorter clips are served whole and padded.
        min_frames: clips shorter than this (after resampling) are bad input.
        batch_size, eval_batch_size, num_workers: loader settings.
        canonicalize: turn each crop so its first frame faces +z above the origin.
        augment: ``{"random_yaw": bool, "mirror_prob": float, "mirror_labels": {class:
            class}, "transition_prob": float, "transition_frames": int}`` for training
            crops (see :func:`mirror_label_map`; transitions: :class:`MotionDataset`, for
            a prior trained on per-step labels).
        multi_label: labels are multi-hot vectors (BABEL).
        on_bad: 'error' (stop with a message naming the clip) or 'skip' (count and go on).
        seed: the seed of shuffling, crops and augmentation.
        tokens: how a stage that trains on VQ indices (the prior) gets them: 'online'
            (it encodes every training batch) or 'cache' (it encodes ``token_copies``
            augmented crops of every clip once, and the training loader serves those, see
            :meth:`serve_train_items`).
        token_copies: augmented copies per clip in the token cache.
        style_from: the clip tag that is each clip's style, a second label beside the
            action (``MotionBatch.style``; Bandai-Namco's ``style``); None: no style.
        style_names: the styles, in id order (a clip whose tag is not one of them is bad
            input); needed with ``style_from``.
        target: the label a batch's ``action`` holds: ``action`` (the clips' labels) or
            ``style`` (their style ids: a style classifier trains on it).
            ``class_names`` and ``num_classes`` stay the actions'; :attr:`label_names` are
            the target's.
    """

    def __init__(
        self,
        *,
        num_classes: int,
        class_names: Sequence[str],
        fps: float,
        seq_len: int,
        min_frames: int = 1,
        batch_size: int = 32,
        eval_batch_size: int | None = None,
        num_workers: int = 0,
        canonicalize: bool = True,
        augment: dict | None = None,
        multi_label: bool = False,
        on_bad: str = "error",
        seed: int = 0,
        tokens: str = "online",
        token_copies: int = 1,
        style_from: str | None = None,
        style_names: Sequence[str] | None = None,
        target: str = "action",
    ) -> None:
        super().__init__()
        if tokens not in ("online", "cache"):
            raise ConfigError(f"data.tokens must be 'online' or 'cache', got {tokens!r}")
        if token_copies < 1:
            raise ConfigError(f"data.token_copies must be at least 1, got {token_copies}")
        if len(class_names) != num_classes:
            raise ConfigError(
                f"data.class_names has {len(class_names)} names but data.num_classes is {num_classes}"
            )
        for key, value in (("fps", fps), ("seq_len", seq_len), ("batch_size", batch_size)):
            if value <= 0:
                raise ConfigError(f"data.{key} must be positive, got {value}")
        augment = dict(augment or {})
        known = (
            "random_yaw",
            "mirror_prob",
            "mirror_labels",
            "transition_prob",
            "transition_frames",
        )
        unknown = set(augment) - set(known)
        if unknown:
            raise ConfigError(
                f"data.augment: unknown keys {sorted(unknown)} (known: {', '.join(known)})"
            )
        self.transition_prob, self.transition_frames = _transition_settings(
            augment, int(seq_len), multi_label
        )
        self.style_from, self.style_names = _style_settings(
            style_from, style_names, target, multi_label
        )
        self.target = target
        self.num_classes = num_classes
        self.class_names = list(class_names)
        self.fps = float(fps)
        self.seq_len = int(seq_len)
        self.min_frames = int(min_frames)
        self.batch_size = batch_size
        self.eval_batch_size = eval_batch_size or batch_size
        self.num_workers = num_workers
        self.canonicalize = canonicalize
        self.random_yaw = bool(augment.get("random_yaw", False))
        self.mirror_prob = float(augment.get("mirror_prob", 0.0))
        self.mirror_labels = mirror_label_map(
            augment.get("mirror_labels"), self.class_names, self.mirror_prob
        )
        if target == "style":  # styles are not sided
            self.mirror_labels = list(range(self.num_styles))
        self.multi_label = multi_label
        self.on_bad = on_bad
        self.seed = seed
        self.tokens = tokens
        self.token_copies = int(token_copies)
        self.train_items: tuple[Dataset, Callable[[list], object]] | None = None
        self.datasets: dict[str, MotionDataset] = {}
        self.skipped: dict[str, SkipReport] = {}

    def load_split(self, split: str) -> list[Clip]:
        """The raw clips of one split ('train', 'val' or 'test'); subclasses implement it."""
        raise NotImplementedError(f"{type(self).__name__} must implement load_split")

    @property
    def has_rotations(self) -> bool:
        """False for joints-only data (positions without SMPL rotations)."""
        return True

    def joints_only_hint(self) -> str:
        """What to change when a stage needs rotations this data lacks (for the error)."""
        return "use a dataset with SMPL poses"

    def require_rotations(self, needer: str) -> None:
        """Refuse joints-only data for ``needer`` (what needs SMPL rotations), by name."""
        if not self.has_rotations:
            raise ConfigError(
                f"{type(self).__name__}: this data has joint positions only (no SMPL rotations), "
                f"and {needer} needs rotations: {self.joints_only_hint()}"
            )

    def require_fps(self, fps: float, trained: str) -> None:
        """Refuse a frame rate other than ``fps``, the one ``trained`` (a model) was trained at."""
        if abs(self.fps - fps) > 1e-6:
            raise ConfigError(
                f"data.fps={self.fps:g} differs from the {fps:g} fps {trained} was trained at"
            )

    def _resampled(self, clip: Clip) -> Clip:
        if np.isclose(clip.fps, self.fps):
            return clip if clip.fps == self.fps else replace(clip, fps=self.fps)
        if clip.joints_only:
            joints = resample_joints(torch.from_numpy(clip.joints), clip.fps, self.fps)
            out = replace(clip, fps=self.fps, joints=joints.numpy())
        else:
            aa, trans = resample(
                torch.from_numpy(clip.poses).view(-1, NUM_JOINTS, 3),
                torch.from_numpy(clip.trans),
                clip.fps,
                self.fps,
            )
            out = replace(clip, poses=aa.reshape(-1, 72).numpy(), trans=trans.numpy(), fps=self.fps)
        if clip.frame_labels is not None:  # the label of the nearest source frame
            pos = np.rint(np.arange(out.num_frames) * (clip.fps / self.fps)).astype(np.int64)
            out.frame_labels = clip.frame_labels[np.minimum(pos, clip.num_frames - 1)]
        return out

    def draw_clips(self, split: str, num: int, action: int | None, seed: int) -> MotionBatch:
        """``num`` clips of ``split`` (of one action if given), drawn with ``seed``, as a batch."""
        dataset = self.dataset(split)
        labels = dataset.labels()
        pool = [
            i
            for i, label in enumerate(labels)
            if action is None
            or (np.asarray(label)[action] > 0 if np.ndim(label) else label == action)
        ]
        if not pool:
            raise ConfigError(
                f"no clips of action {self.class_names[action]!r} in the {split} split"
            )
        rng = np.random.default_rng(seed)
        chosen = rng.choice(pool, size=num, replace=num > len(pool))
        return collate_motion([dataset[int(i)] for i in chosen])

    def dataset(self, split: str) -> MotionDataset:
        """The dataset of a split, built (validated and resampled) on first use."""
        if split not in SPLITS:
            raise ConfigError(f"unknown split {split!r}; splits: {', '.join(SPLITS)}")
        if split not in self.datasets:
            if self.transition_prob > 0:
                self.require_rotations("data.augment.transition_prob")
            raw = self.load_split(split)
            finite, report = validate_clips(
                raw,
                num_classes=self.num_classes,
                min_frames=1,
                multi_label=self.multi_label,
                on_bad=self.on_bad,
                source=f"{type(self).__name__} {split}",
            )
            resampled = [self._resampled(c) for c in finite]
            clips, short = validate_clips(
                resampled,
                num_classes=self.num_classes,
                min_frames=self.min_frames,
                multi_label=self.multi_label,
                on_bad=self.on_bad,
                source=f"{type(self).__name__} {split} at {self.fps:g} fps",
            )
            report.merge(short)
            clips, styles = self._styled(clips, report, split)
            if report.total:
                log.warning("%s %s: %s", type(self).__name__, split, report.summary())
            self.skipped[split] = report
            self.datasets[split] = MotionDataset(
                clips,
                self.seq_len,
                canonical=self.canonicalize,
                random_yaw=self.random_yaw,
                mirror_prob=self.mirror_prob,
                mirror_labels=self.mirror_labels,
                transition_prob=self.transition_prob if split == "train" else 0.0,
                transition_frames=self.transition_frames,
                styles=styles,
            )
        return self.datasets[split]

    @property
    def num_styles(self) -> int:
        """The number of styles (0: the data has no style label)."""
        return len(self.style_names)

    @property
    def label_names(self) -> list[str]:
        """The names of the labels a batch's ``action`` holds (``data.target``): the
        styles, or the actions (``class_names``)."""
        return self.style_names if self.target == "style" else self.class_names

    def _styled(
        self, clips: list[Clip], report: SkipReport, split: str
    ) -> tuple[list[Clip], list[int] | None]:
        """The clips that have a known style (``data.style_from``) and their style ids;
        a clip without one is bad input (refused naming it, or counted with
        ``data.on_bad=skip``). With ``data.target=style`` each clip's label becomes its
        style. Without ``style_from``: the clips as they are, and no styles."""
        if not self.style_from:
            return clips, None
        index = {name: i for i, name in enumerate(self.style_names)}
        kept, styles = [], []
        for clip in clips:
            value = clip.tags.get(self.style_from)
            if value not in index:
                problem = (
                    f"no tag {self.style_from!r} (data.style_from)"
                    if value is None
                    else f"unknown style {value!r} (data.style_names: {', '.join(self.style_names)})"
                )
                if self.on_bad == "error":
                    raise BadInputError(
                        f"{type(self).__name__} {split}: clip {clip.name}: {problem} (set "
                        "data.on_bad=skip to skip and count such clips)"
                    )
                report.add("unknown style" if value is not None else "no style tag", clip.name)
                continue
            style = index[value]
            if self.target == "style":
                clip = replace(clip, label=style, frame_labels=None)
            kept.append(clip)
            styles.append(style)
        return kept, styles

    def setup(self, stage: str | None = None) -> None:
        connector = getattr(self.trainer, "_accelerator_connector", None)
        if (
            self.trainer is not None
            and self.trainer.world_size > 1
            and getattr(connector, "use_distributed_sampler", False)
        ):
            raise ConfigError(
                "trainer.use_distributed_sampler must be false: the datamodule's SeededSampler shards the data "
                "itself, and Lightning's DistributedSampler on top would shard it twice"
            )
        module = self.trainer.lightning_module if self.trainer is not None else None
        if getattr(module, "needs_rotations", module is not None):
            self.require_rotations(type(module).__name__)
        if self.transition_prob > 0 and getattr(module, "needs_clip_labels", False):
            raise ConfigError(
                f"data.augment.transition_prob={self.transition_prob:g} joins crops of two "
                f"actions, and {type(module).__name__} trains on one label per crop: set it "
                "to 0 for this stage (in a pipeline, give it as "
                "+pipeline.prior.data.augment.transition_prob), and train the prior on it with "
                "stage.module.per_step_labels=true data.tokens=online"
            )
        needed = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",)}.get(
            stage, SPLITS
        )
        for split in needed:
            self.dataset(split)

    def serve_train_items(self, dataset: Dataset, collate_fn: Callable[[list], object]) -> None:
        """Serve training batches of ``collate_fn`` over ``dataset`` (one item per training
        clip, keyed ``(clip index, sample seed)`` like :class:`MotionDataset`) instead of
        motion crops: the prior stage's cached VQ indices."""
        if len(dataset) != len(self.dataset("train")):
            raise ValueError("serve_train_items: the dataset must have one item per training clip")
        self.train_items = (dataset, collate_fn)

    def _loader(self, split: str, train: bool) -> DataLoader:
        dataset, collate_fn = self.dataset(split), collate_motion
        if train and self.train_items is not None:
            dataset, collate_fn = self.train_items
        if len(dataset) == 0:
            raise BadInputError(f"{type(self).__name__}: the {split} split has no clips")
        sampler = SeededSampler(len(dataset), self.seed, shuffle=train, augment=train)
        batch_size = self.batch_size if train else self.eval_batch_size
        return DataLoader(
            dataset,
            batch_size=batch_size,
            sampler=sampler,
            num_workers=self.num_workers,
            collate_fn=collate_fn,
            # Its own generator: starting an epoch's iterator then draws nothing from the
            # global RNG, whose state EpochSeed controls (exact resume).
            generator=torch.Generator().manual_seed(self.seed),
            drop_last=train and len(sampler) > batch_size,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", train=True)

    def eval_dataloader(self, split: str) -> DataLoader:
        """Centre crops of any split, in order, without augmentation."""
        return self._loader(split, train=False)

    def val_dataloader(self) -> DataLoader:
        return self.eval_dataloader("val")

    def test_dataloader(self) -> DataLoader:
        return self.eval_dataloader("test")


def _transition_settings(augment: Mapping, seq_len: int, multi_label: bool) -> tuple[float, int]:
    """``data.augment.transition_prob`` and ``transition_frames``, checked: a probability,
    and a blend of at least 1 frame of which three fit a crop (each clip of a transition
    gives at least twice the blend)."""
    prob = augment.get("transition_prob", 0.0)
    frames = augment.get("transition_frames", 8)
    if isinstance(prob, bool) or not isinstance(prob, int | float) or not 0 <= prob <= 1:
        raise ConfigError(f"data.augment.transition_prob must be in [0, 1], got {prob!r}")
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
        raise ConfigError(f"data.augment.transition_frames must be an int >= 1, got {frames!r}")
    if prob > 0 and 3 * frames > seq_len:
        raise ConfigError(
            f"data.augment.transition_frames={frames} is too long for data.seq_len={seq_len}: "
            "each of a transition's two clips gives at least twice the blend, so at most "
            f"{seq_len // 3} frames"
        )
    if prob > 0 and multi_label:
        raise ConfigError(
            "data.augment.transition_prob needs one label per clip; multi-label data "
            "(BABEL) has its own transitions: data.frame_labels=true"
        )
    return float(prob), frames


TARGETS = ("action", "style")


def _style_settings(
    style_from: str | None, style_names: Sequence[str] | None, target: str, multi_label: bool
) -> tuple[str | None, list[str]]:
    """``data.style_from``, ``data.style_names`` and ``data.target``, checked: a style
    needs its names (distinct strings), the style target needs a style, and multi-hot
    actions take no style."""
    if target not in TARGETS:
        raise ConfigError(f"data.target must be one of {', '.join(TARGETS)}, got {target!r}")
    if style_from is not None and (not isinstance(style_from, str) or not style_from):
        raise ConfigError(f"data.style_from must name a clip tag (or be null), got {style_from!r}")
    if not style_from:
        if target == "style":
            raise ConfigError(
                "data.target=style needs data.style_from (the clip tag that holds the style, "
                "e.g. data.style_from=style on Bandai-Namco)"
            )
        return None, []
    names = list(style_names or [])
    if not names:
        raise ConfigError(
            f"data.style_from={style_from} needs data.style_names, the styles in id order"
        )
    if any(not isinstance(n, str) or not n for n in names) or len(set(names)) != len(names):
        raise ConfigError(f"data.style_names must be distinct names, got {names}")
    if multi_label:
        raise ConfigError("data.style_from needs one action per clip (data.multi_label=false)")
    return style_from, names


def build_datamodule(data_cfg: dict[str, Any]) -> MotionDataModule:
    """Instantiate a datamodule from a (stored or composed) data config."""
    datamodule = instantiate(data_cfg)
    if not isinstance(datamodule, MotionDataModule):
        raise TypeError(
            f"data._target_ must build a MotionDataModule, got {type(datamodule).__name__}"
        )
    return datamodule


def prepared_datamodule(data_cfg: dict[str, Any] | None, what: str) -> MotionDataModule:
    """The datamodule of ``data_cfg``, its data prepared; ``what`` (the command or
    checkpoint that needs clips) names a missing data config."""
    if not data_cfg:
        raise ConfigError(
            f"{what}: which real clips? give data=<name> (or reference=<npz> for motions=...)"
        )
    datamodule = build_datamodule(data_cfg)
    datamodule.prepare_data()
    return datamodule
