"""``data=babel``: BABEL action labels on AMASS motion capture (multi-label).

Annotations (``data.root``): ``train.json``, ``val.json``, ``test.json`` (a dict of records
keyed by sequence id, each with ``feat_p``, ``seq_ann`` and ``frame_ann``) and
``extra_train.json``, ``extra_val.json`` (``seq_anns`` / ``frame_anns``: one annotation
per annotator). ``data.files`` says which files make which split; BABEL withholds the test
labels, so by default the test split reads ``val.json``.

Motion (``data.amass_root``): the AMASS npz each record's ``feat_p`` names, SMPL-H or
SMPL-X (:func:`posegpt.data.amass.feat_p_candidates` finds it under either release's
names and either folder layout). Each is turned to SMPL 24 joints, y-up, and resampled
to ``data.fps`` (30) once, however many records and splits use it.

Clips: every labelled segment of a frame annotation (the whole sequence for a sequence
annotation, which BABEL gives short sequences instead) is cut into ``data.chunk_frames``
(64) frame chunks without overlap, the last kept when it has ``data.min_frames`` (16);
each chunk's label is the multi-hot vector of the segment's ``act_cat`` over BABEL-60
(or BABEL-120 with ``data.num_classes=120``). Segments with no category of the class set,
segments too short or outside the motion are dropped and counted in the summary; a record
without its AMASS file, or with an unreadable one, is bad input.

With ``data.frame_labels``, a record's frame annotation instead gives windows that keep
its segments together: every frame gets the multi-hot union of the segments covering it,
the frames with a label are cut into ``data.chunk_frames`` windows (the last kept from
``data.min_frames``), each a clip with those per-frame labels and, as clip label, every
class its frames have. Frames with no label of the class set (no segment covers them, or
only categories outside it) split the record there and are dropped, counted as such.
Records with a sequence annotation only give clips as without the option.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from posegpt.data.amass import AMASS_MODELS, feat_p_candidates, read_amass, smpl_motion_from_zup
from posegpt.data.clips import Clip
from posegpt.data.datamodule import SPLITS
from posegpt.data.preparation import Preparation, PreparedDataModule, SourceProblem
from posegpt.data.segments import frame_segments
from posegpt.errors import BadInputError, ConfigError

# BABEL's action categories in its action_label_2_idx order: BABEL-60 and BABEL-120 are
# the first 60 and 120.
BABEL_CLASSES = (
    "walk",
    "stand",
    "hand movements",
    "turn",
    "interact with/use object",
    "arm movements",
    "t pose",
    "step",
    "backwards movement",
    "raising body part",
    "look",
    "touch object",
    "leg movements",
    "forward movement",
    "circular movement",
    "stretch",
    "jump",
    "touching body part",
    "sit",
    "place something",
    "take/pick something up",
    "run",
    "bend",
    "throw",
    "foot movements",
    "a pose",
    "stand up",
    "lowering body part",
    "sideways movement",
    "move up/down incline",
    "action with ball",
    "kick",
    "gesture",
    "head movements",
    "jog",
    "grasp object",
    "waist movements",
    "lift something",
    "knee movement",
    "wave",
    "move something",
    "swing body part",
    "catch",
    "dance",
    "lean",
    "greet",
    "poses",
    "touching face",
    "sports move",
    "exercise/training",
    "clean something",
    "punch",
    "squat",
    "scratch",
    "hop",
    "play sport",
    "stumble",
    "crossing limbs",
    "perform",
    "martial art",
    "balance",
    "kneel",
    "shake",
    "grab body part",
    "clap",
    "crouch",
    "spin",
    "upper body movements",
    "knock",
    "adjust",
    "crawl",
    "twist",
    "move back to original position",
    "bow",
    "hit",
    "touch ground",
    "shoulder movements",
    "telephone call",
    "grab person",
    "play instrument",
    "tap",
    "spread",
    "skip",
    "rolling movement",
    "jump rope",
    "play catch",
    "drink",
    "evade",
    "support",
    "point",
    "side to side movement",
    "stop",
    "protect",
    "wrist movements",
    "stances",
    "wait",
    "shuffle",
    "lunge",
    "communicate (vocalise)",
    "jumping jacks",
    "rub",
    "dribble",
    "swim",
    "sneak",
    "to lower a body part",
    "misc. abstract action",
    "mix",
    "limp",
    "sway",
    "slide",
    "cartwheel",
    "press something",
    "shrug",
    "open something",
    "leap",
    "trip",
    "golf",
    "move misc. body part",
    "get injured",
    "sudden movement",
)

BABEL_FILES = ("train.json", "val.json", "test.json", "extra_train.json", "extra_val.json")
DEFAULT_FILES = {"train": ["train.json"], "val": ["val.json"], "test": ["val.json"]}


def classes_for(num_classes: int) -> list[str]:
    """BABEL-60 or BABEL-120."""
    if num_classes not in (60, 120):
        raise ConfigError(
            f"data.num_classes for BABEL must be 60 (BABEL-60) or 120 (BABEL-120), got {num_classes}"
        )
    return list(BABEL_CLASSES[:num_classes])


def _segment(label: Any, whole: bool) -> tuple[float | None, float | None, list[str]]:
    """(start_t, end_t, act_cat) of one label entry; None times for a sequence label."""
    if not isinstance(label, Mapping):
        raise SourceProblem("bad record", f"label entry {label!r} is not an object")
    cats = label.get("act_cat") or []
    if not isinstance(cats, list) or not all(isinstance(c, str) for c in cats):
        raise SourceProblem("unknown label", f"act_cat {cats!r} is not a list of category names")
    if whole:
        return None, None, cats
    start, end = label.get("start_t"), label.get("end_t")
    if not all(isinstance(t, int | float) and math.isfinite(t) for t in (start, end)):
        raise SourceProblem("bad record", f"segment times start_t={start!r}, end_t={end!r}")
    return min(start, end), max(start, end), cats


def _labels(ann: Any, key: str) -> list:
    if not isinstance(ann, Mapping) or not isinstance(ann.get("labels"), list):
        raise SourceProblem("bad record", f"{key} has no list of labels")
    return ann["labels"]


def record_segments(record: Mapping) -> list[tuple[float | None, float | None, list[str]]]:
    """The labelled segments of a dense or extra record (frame annotations where there
    are any, else one whole-sequence segment per sequence annotation)."""
    if "seq_anns" in record or "frame_anns" in record:  # extra files: one per annotator
        frame_anns = [a for a in record.get("frame_anns") or [] if a is not None]
        seq_anns = [a for a in record.get("seq_anns") or [] if a is not None]
    else:
        frame_anns = [record["frame_ann"]] if record.get("frame_ann") is not None else []
        seq_anns = [record["seq_ann"]] if record.get("seq_ann") is not None else []
    if frame_anns:
        return [_segment(x, False) for a in frame_anns for x in _labels(a, "frame_ann")]
    segments = []
    for ann in seq_anns:  # one segment with every category of the sequence annotation
        cats = [c for x in _labels(ann, "seq_ann") for c in _segment(x, True)[2]]
        segments.append((None, None, list(dict.fromkeys(cats))))
    return segments


def read_annotations(path: Path) -> dict[str, Mapping]:
    """A BABEL json file as {sequence id: record}; bad files stop with their name."""
    try:
        with open(path) as f:
            data = json.load(f)
    except FileNotFoundError:
        raise BadInputError(
            f"{path}: no such file (BABEL's release has {', '.join(BABEL_FILES)}; "
            "data.files names the ones each split reads)"
        ) from None
    except json.JSONDecodeError as err:
        raise BadInputError(
            f"{path}: invalid JSON (line {err.lineno}, column {err.colno}: {err.msg}); "
            "the file is truncated or not BABEL's"
        ) from None
    except (OSError, UnicodeDecodeError) as err:
        raise BadInputError(f"{path}: cannot read ({err})") from None
    if not isinstance(data, dict):
        raise BadInputError(
            f"{path}: expected a dict of records keyed by sequence id, got {type(data).__name__}"
        )
    return data


class BabelDataModule(PreparedDataModule):
    """``data=babel``.

    Args:
        root: the BABEL release folder (``train.json`` ...).
        amass_root: the AMASS folder (SMPL-H or SMPL-X npz files).
        cache_dir: where the prepared clips go.
        files: {split: [json file names]} (test defaults to val.json: test labels are
            withheld).
        amass_model: ``auto`` (SMPL-H names first, then SMPL-X), ``smplh`` or ``smplx``.
        chunk_frames: clip length segments are cut into.
        frame_labels: cut records, not segments, into windows with per-frame labels.
        num_classes: 60 or 120; class_names: must be that class set's names.
        **kwargs: the :class:`MotionDataModule` arguments (``multi_label`` is always true).
    """

    dataset_name = "babel"
    classes_for = staticmethod(classes_for)

    def __init__(
        self,
        *,
        root: str,
        amass_root: str,
        cache_dir: str,
        files: Mapping[str, Sequence[str]] | None = None,
        amass_model: str = "auto",
        chunk_frames: int = 64,
        frame_labels: bool = False,
        num_classes: int = 60,
        class_names: Sequence[str] | None = None,
        multi_label: bool = True,
        **kwargs: Any,
    ) -> None:
        if not multi_label:
            raise ConfigError(
                "data.multi_label must be true for BABEL (segments have several labels)"
            )
        if amass_model not in AMASS_MODELS:
            raise ConfigError(
                f"data.amass_model must be one of {', '.join(AMASS_MODELS)}, got {amass_model!r}"
            )
        if chunk_frames < 1:
            raise ConfigError(f"data.chunk_frames must be positive, got {chunk_frames}")
        if not isinstance(frame_labels, bool):
            raise ConfigError(f"data.frame_labels must be true or false, got {frame_labels!r}")
        files = {split: list(names_) for split, names_ in (files or DEFAULT_FILES).items()}
        unknown = set(files) - set(SPLITS)
        if unknown:
            raise ConfigError(
                f"data.files: unknown splits {sorted(unknown)} (splits: {', '.join(SPLITS)})"
            )
        super().__init__(
            root=root,
            cache_dir=cache_dir,
            num_classes=num_classes,
            class_names=class_names,
            multi_label=True,
            **kwargs,
        )
        self.amass_root = Path(amass_root).expanduser()
        self.files = files
        self.amass_model = amass_model
        self.chunk_frames = int(chunk_frames)
        self.frame_labels = frame_labels
        self.class_index = {name: i for i, name in enumerate(self.class_names)}

    def settings(self) -> dict[str, Any]:
        return {
            **super().settings(),
            "amass_root": str(self.amass_root.resolve()),
            "files": self.files,
            "amass_model": self.amass_model,
            "chunk_frames": self.chunk_frames,
            "frame_labels": self.frame_labels,
        }

    def build(self, prep: Preparation) -> dict[str, list[Clip]]:
        self.require_root(", ".join(BABEL_FILES))
        if not self.amass_root.is_dir():
            raise BadInputError(
                f"data.amass_root={self.amass_root}: no such folder; it should hold the AMASS "
                "npz files that BABEL's feat_p paths name (see README.md, Datasets)"
            )
        # (split, json name, sequence id, record), grouped by the AMASS file they use
        groups: dict[str, list[tuple[str, str, str, Mapping]]] = {}
        annotations: dict[str, dict[str, Mapping]] = {}
        for split, names in self.files.items():
            for file_name in names:
                path = self.root / file_name
                if file_name not in annotations:
                    prep.record(path)
                    annotations[file_name] = read_annotations(path)
                for sid, record in annotations[file_name].items():
                    name = f"{path} record {sid}"
                    if not isinstance(record, Mapping) or not isinstance(record.get("feat_p"), str):
                        prep.bad(split, name, SourceProblem("missing key", "record has no feat_p"))
                        continue
                    groups.setdefault(record["feat_p"], []).append((split, name, sid, record))
        out: dict[str, list[Clip]] = {split: [] for split in SPLITS}
        for feat_p, uses in prep.progress(groups.items(), len(groups), "AMASS files"):
            try:
                poses, trans = self._motion(feat_p, prep)
            except SourceProblem as problem:
                for split, name, _, _ in uses:
                    prep.bad(split, name, problem)
                continue
            for split, name, sid, record in uses:
                try:
                    segments = record_segments(record)
                except SourceProblem as problem:
                    prep.bad(split, name, problem)
                    continue
                if not segments:
                    prep.drop(split, name, "no annotation (BABEL withholds test labels)")
                timed = bool(segments) and segments[0][0] is not None
                cut = self._windows if self.frame_labels and timed else self._chunks
                out[split].extend(cut(poses, trans, segments, f"{feat_p}#{sid}", split, prep))
        return out

    def _motion(self, feat_p: str, prep: Preparation) -> tuple[np.ndarray, np.ndarray]:
        """The motion of a feat_p at ``self.fps``, y-up; SourceProblem when unusable."""
        candidates = feat_p_candidates(self.amass_root, feat_p, self.amass_model)
        path = next((c for c in candidates if prep.record(c)), None)
        if path is None:
            raise SourceProblem(
                "missing AMASS file",
                f"its AMASS file {feat_p} is not under data.amass_root={self.amass_root} "
                f"(looked for {', '.join(str(c.relative_to(self.amass_root)) for c in candidates)})",
            )
        try:
            aa, trans, src_fps = read_amass(path)
        except SourceProblem as problem:
            raise SourceProblem(problem.reason, f"{path}: {problem.message}") from None
        poses, trans = smpl_motion_from_zup(aa, trans, src_fps, self.fps)
        if len(poses) < self.min_frames:
            raise SourceProblem(
                "too short",
                f"{path}: too short ({len(poses)} < {self.min_frames} frames at {self.fps:g} fps)",
            )
        return poses, trans

    def _chunks(
        self,
        poses: np.ndarray,
        trans: np.ndarray,
        segments: list[tuple[float | None, float | None, list[str]]],
        name: str,
        split: str,
        prep: Preparation,
    ) -> list[Clip]:
        """The clips of one record's segments."""
        clips = []
        for seg_name, label, start, end in self._spans(segments, len(poses), name, split, prep):
            for lo, hi in self._cuts(start, end, seg_name, split, prep):
                clips.append(
                    Clip(f"{name}[{lo}:{hi}]", poses[lo:hi], trans[lo:hi], label, self.fps)
                )
        return clips

    def _windows(
        self,
        poses: np.ndarray,
        trans: np.ndarray,
        segments: list[tuple[float | None, float | None, list[str]]],
        name: str,
        split: str,
        prep: Preparation,
    ) -> list[Clip]:
        """The clips of one record's labelled frames, with per-frame labels."""
        frames = np.zeros((len(poses), self.num_classes), dtype=np.uint8)
        for _, label, start, end in self._spans(segments, len(poses), name, split, prep):
            frames[start:end] |= label
        clips = []
        for start, end, labelled in frame_segments(frames.any(1)):
            if not labelled:
                reason = f"frames without a BABEL-{self.num_classes} label"
                prep.drop(split, f"{name}[{start}:{end}]", reason)
                continue
            for lo, hi in self._cuts(start, end, name, split, prep):
                window = frames[lo:hi]
                clips.append(
                    Clip(
                        f"{name}[{lo}:{hi}]",
                        poses[lo:hi],
                        trans[lo:hi],
                        window.any(0).astype(np.uint8),
                        self.fps,
                        frame_labels=window,
                    )
                )
        return clips

    def _spans(
        self,
        segments: list[tuple[float | None, float | None, list[str]]],
        num_frames: int,
        name: str,
        split: str,
        prep: Preparation,
    ) -> list[tuple[str, np.ndarray, int, int]]:
        """(name, multi-hot label, first frame, end frame) of each segment with a label of
        the class set inside the motion; the others are dropped and counted."""
        spans = []
        for start_t, end_t, cats in segments:
            label = np.zeros(self.num_classes, dtype=np.uint8)
            for cat in cats:
                if cat in self.class_index:
                    label[self.class_index[cat]] = 1
            seg_name = f"{name}@{start_t}-{end_t}s" if start_t is not None else f"{name}@all"
            if not label.any():
                prep.drop(split, seg_name, f"no BABEL-{self.num_classes} label")
                continue
            start = 0 if start_t is None else int(start_t * self.fps)
            end = num_frames if end_t is None else min(int(end_t * self.fps) + 1, num_frames)
            if start >= num_frames:
                prep.drop(split, seg_name, "segment beyond the motion's end")
                continue
            spans.append((seg_name, label, start, end))
        return spans

    def _cuts(
        self, start: int, end: int, name: str, split: str, prep: Preparation
    ) -> list[tuple[int, int]]:
        """Frames [start, end) cut into chunk_frames pieces; a last piece shorter than
        min_frames is dropped and counted."""
        cuts = []
        for lo in range(start, end, self.chunk_frames):
            hi = min(lo + self.chunk_frames, end)
            if hi - lo < self.min_frames:
                prep.drop(split, f"{name}[{lo}:{hi}]", "segment or its remainder too short")
                continue
            cuts.append((lo, hi))
        return cuts
