"""``data=bvh``: any folder of BVH files, labelled by file name or by a JSON file beside each.

Every ``<root>/**/*.bvh`` (sorted; hidden folders are passed over) is read
(:mod:`posegpt.data.bvh`), checked against the rig (``data.rig``: which BVH joint drives
which SMPL joint, the unit and the axes, a file of ``conf/data/rig/``), retargeted to
SMPL (:mod:`posegpt.data.retarget`) and resampled to ``data.fps``. A frame time written
to a few digits (``0.0333333``) is taken as the whole frame rate it rounds to (30 fps, see
:func:`source_fps`), so a clip keeps its last frame.

Labels, one class of ``data.class_names`` per file:

- ``label_from: pattern``: ``data.label_pattern``, a regular expression with a named
  group ``label``, must match the whole file stem (the name without ``.bvh``); that
  group's text is the class name. Its other named groups become the clip's tags.
- ``label_from: sidecar``: ``<stem>.json`` beside the file holds a JSON object whose
  ``data.label_key`` is a class name or an index into the class names; its other keys
  become tags (:meth:`BvhDataModule.sidecar_tags`).

A file without a label, or with one that is not a class, is bad input like a malformed
file or a file that lacks a joint of the rig: an error naming it, or with
``data.on_bad=skip`` a counted skip. A well-formed file too short for ``data.min_frames``
(at ``data.fps``) is no error: it is dropped and counted (the full Bandai-Namco Dataset-2
has one such clip). The split is seeded and stratified by class (``data.split_fractions``,
``data.split_seed``).

Rigs calibrated from the motion (``calibrate: motion``, :mod:`posegpt.data.retarget`) get
one calibration per rig, pooled over every file under the root that can be read (all
splits and labels alike: the constant rotations belong to the rig, not to the labels),
so the same BVH pose maps to the same SMPL rotations in every clip and a limb that never
bends in one clip takes the library's twist. It is a first pass over the files, stored as
``<cache_dir>/calibration-<rig>.json`` with its key (the root, the rig, the code) and the
files it read, reused while they hold (so a change of ``data.fps`` or of the labels does
not pool again), named in ``summary.json``; its digest is part of the clip cache's key.

Nothing read from the files becomes a path or runs: labels are looked up among the class
names, tags are strings stored in the cache, the JSON is parsed by ``json.loads``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from posegpt.body.skeleton import NUM_JOINTS
from posegpt.body.transforms import resample
from posegpt.data import bvh, calibration, retarget
from posegpt.data.bvh import BvhError, read_bvh
from posegpt.data.calibration import RigCalibration
from posegpt.data.clips import Clip, check_split_fractions, stratified_splits
from posegpt.data.preparation import (
    CACHE_VERSION,
    Preparation,
    PreparedDataModule,
    SourceProblem,
    file_state,
    write_json_atomically,
)
from posegpt.data.retarget import CalibrationSums, Rig
from posegpt.errors import BadInputError, ConfigError

log = logging.getLogger(__name__)

LABEL_SOURCES = ("pattern", "sidecar")
MAX_SIDECAR_BYTES = 1 << 20
# a frame rate this close (relative) to a whole number is that number
FPS_SNAP = 1e-4
_LINE = re.compile(r"(\d+): (.*)", re.DOTALL)
_NOT_IN_NAMES = re.compile(r"[^A-Za-z0-9_.-]")


def check_class_names(class_names: Any) -> list[str]:
    """``data.class_names`` as a list: non-empty, of distinct non-blank strings."""
    if isinstance(class_names, str) or not isinstance(class_names, Sequence) or not class_names:
        raise ConfigError(
            f"data.class_names must be a non-empty list of class names, got {class_names!r}"
        )
    names = list(class_names)
    blank = [n for n in names if not isinstance(n, str) or not n.strip()]
    if blank:
        raise ConfigError(f"data.class_names: {blank[0]!r} is not a class name")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"data.class_names: {', '.join(twice)} given twice")
    return names


def source_fps(frame_time: float) -> float:
    """The frame rate of a BVH frame time, snapped to a whole rate it rounds to."""
    fps = 1.0 / frame_time
    whole = round(fps)
    return float(whole) if whole > 0 and abs(fps - whole) <= FPS_SNAP * fps else fps


def _tag(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def _problem(err: BadInputError, path: Path, reason: str) -> SourceProblem:
    """A reader's or retarget's error as a problem of ``path`` (its message less the path;
    a BVH error's line number kept as ``line N``)."""
    text = str(err)
    for prefix in (f"{path}: ", f"{path}:"):
        if text.startswith(prefix):
            text = text[len(prefix) :]
            break
    if isinstance(err, BvhError) and (match := _LINE.fullmatch(text)):
        line, rest = match.groups()
        text = rest if line == "0" else f"line {line}: {rest}"
    return SourceProblem(reason, text)


def bvh_files(root: str | Path, record: Callable[[Path], None] | None = None) -> list[Path]:
    """The ``.bvh`` files (any case of the suffix) under ``root`` and its folders that do
    not start with a dot, sorted: the files a BVH library reads; ``record`` is called
    with every folder searched."""
    files = []
    for folder, dirs, names in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        if record is not None:
            record(Path(folder))
        files.extend(Path(folder) / n for n in names if n.lower().endswith(".bvh"))
    return sorted(f for f in files if f.is_file())


class BvhDataModule(PreparedDataModule):
    """``data=bvh``.

    Args:
        root: the folder of BVH files (searched with its subfolders).
        cache_dir: where the prepared clips go.
        rig: a rig's keys (:meth:`posegpt.data.retarget.Rig.from_config`).
        class_names: the classes, in label order.
        label_from: ``pattern`` (the file name) or ``sidecar`` (``<stem>.json``).
        label_pattern: with ``pattern``, a regex with a group ``label`` (whole stem).
        label_key: with ``sidecar``, the key of the JSON object that holds the label.
        split_fractions, split_seed: the per-class train/val/test cut.
        num_classes: the number of class names (None: taken from them).
        multi_label: must be False (one label per file).
        **kwargs: the :class:`MotionDataModule` arguments.
    """

    dataset_name = "bvh"

    def __init__(
        self,
        *,
        root: str,
        cache_dir: str,
        rig: Mapping[str, Any],
        class_names: Sequence[str],
        label_from: str = "pattern",
        label_pattern: str | None = None,
        label_key: str = "label",
        split_fractions: Sequence[float] = (0.8, 0.1, 0.1),
        split_seed: int = 0,
        num_classes: int | None = None,
        multi_label: bool = False,
        **kwargs: Any,
    ) -> None:
        names = check_class_names(class_names)
        if multi_label:
            raise ConfigError("data.multi_label must be false: a BVH file has one label")
        if label_from not in LABEL_SOURCES:
            raise ConfigError(
                f"data.label_from must be one of {', '.join(LABEL_SOURCES)}, got {label_from!r}"
            )
        self.label_regex = None
        if label_from == "pattern":
            self.label_regex = _compile(label_pattern)
        elif not isinstance(label_key, str) or not label_key:
            raise ConfigError(
                f"data.label_key must name a key of the JSON files, got {label_key!r}"
            )
        check_split_fractions(split_fractions)
        if not isinstance(rig, Mapping):
            raise ConfigError(f"data.rig must be a rig's keys (see conf/data/rig/), got {rig!r}")
        self._names = names  # read by classes_for during the base's __init__
        super().__init__(
            root=root,
            cache_dir=cache_dir,
            num_classes=len(names) if num_classes is None else num_classes,
            class_names=names,
            **kwargs,
        )
        self.rig = Rig.from_config(rig)
        self.label_from = label_from
        self.label_pattern = label_pattern if label_from == "pattern" else None
        self.label_key = label_key if label_from == "sidecar" else None
        self.split_fractions = [float(f) for f in split_fractions]
        self.split_seed = int(split_seed)
        self._calibration: RigCalibration | None = None

    def classes_for(self, num_classes: int) -> list[str]:
        """The configured class names (a BVH library has no class set of its own)."""
        return self._names

    def settings(self) -> dict[str, Any]:
        library = self.library_calibration()
        return {
            **super().settings(),
            "rig": dataclasses.asdict(self.rig),
            "class_names": self.class_names,
            "label_from": self.label_from,
            "label_pattern": self.label_pattern,
            "label_key": self.label_key,
            "split_fractions": self.split_fractions,
            "split_seed": self.split_seed,
            "calibration": None if library is None else library.digest,
        }

    def code_files(self) -> list[str]:
        return [*super().code_files(), bvh.__file__, retarget.__file__, calibration.__file__]

    def summary_notes(self) -> dict[str, Any]:
        library = self.library_calibration()
        if library is None:
            return {}
        return {
            "calibration": {
                "file": str(self.calibration_path),
                "digest": library.digest,
                "clips": library.clips,
            }
        }

    @property
    def calibration_path(self) -> Path:
        """Where the rig's library calibration is kept: one file per rig in the cache
        folder, its key inside (see the module docstring)."""
        return self.cache_dir / f"calibration-{_NOT_IN_NAMES.sub('_', self.rig.name)}.json"

    def _calibration_key(self) -> dict[str, Any]:
        return json.loads(
            json.dumps(
                {
                    "dataset": self.dataset_name,
                    "version": CACHE_VERSION,
                    "code": self.code_digest(),
                    "root": str(self.root.resolve()),
                    "rig": dataclasses.asdict(self.rig),
                }
            )
        )

    def library_calibration(self) -> RigCalibration | None:
        """The rig's calibration pooled over the library (None for a rig calibrated from
        its rest pose): the stored one while its key and files hold, else pooled now."""
        if self.rig.calibrate == "rest":
            return None
        if self._calibration is None:
            self._calibration = self._stored_calibration() or self._pool_calibration()
        return self._calibration

    def _stored_calibration(self) -> RigCalibration | None:
        try:
            stored = json.loads(self.calibration_path.read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(stored, dict) or stored.get("key") != self._calibration_key():
            return None
        manifest = stored.get("manifest")
        if not isinstance(manifest, dict):
            return None
        for path, state in manifest.items():
            if file_state(Path(path)) != state:
                log.info("%s: %s changed; pooling the calibration again", self.dataset_name, path)
                return None
        try:
            return RigCalibration.from_json(stored.get("calibration"), str(self.calibration_path))
        except BadInputError:
            return None

    def _pool_calibration(self) -> RigCalibration:
        """Pool the calibration over every readable file (a file that cannot be used is
        passed over here: preparation names or counts it) and store it, unless none was."""
        start = time.perf_counter()
        prep = Preparation(self.dataset_name, on_bad="skip")
        sums = CalibrationSums(self.rig)
        files = self.bvh_files(prep)
        passed_over = 0
        for path in prep.progress(files, len(files), "BVH files pooled for the calibration"):
            prep.record(path)
            try:
                sums.add(read_bvh(path))
            except BadInputError:
                passed_over += 1
        library = sums.calibration(f"data.root={self.root}")
        if sums.clips:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            stored = {
                "key": self._calibration_key(),
                "manifest": prep.manifest,
                "files": len(files),
                "passed_over": passed_over,
                "seconds": round(time.perf_counter() - start, 2),
                "calibration": library.to_json(),
            }
            write_json_atomically(self.calibration_path, stored)
            log.info(
                "%s: rig %r calibrated over %d clips (%d frames) in %.1f s -> %s",
                self.dataset_name,
                self.rig.name,
                sums.clips,
                sums.frames,
                stored["seconds"],
                self.calibration_path,
            )
        return library

    def bvh_files(self, prep: Preparation) -> list[Path]:
        """The library's files (:func:`bvh_files`); every folder searched is recorded, so
        a file added later rebuilds the cache."""
        return bvh_files(self.root, prep.record)

    def build(self, prep: Preparation) -> dict[str, list[Clip]]:
        self.require_root("BVH files (in it or in its subfolders)")
        files = self.bvh_files(prep)
        if not files:
            raise BadInputError(f"data.root={self.root}: no .bvh files in it or its subfolders")
        labelled = []
        for path in files:
            prep.record(path)
            try:
                labelled.append((path, *self.label_of(path, prep)))
            except SourceProblem as problem:
                prep.bad("train", str(path), problem)
        splits = stratified_splits(
            [y for _, y, _ in labelled], self.split_fractions, self.split_seed
        )
        out: dict[str, list[Clip]] = {}
        items = zip(labelled, splits, strict=True)
        for (path, label, tags), split in prep.progress(items, len(labelled), "BVH files"):
            try:
                poses, trans = self.read_motion(path)
            except SourceProblem as problem:
                prep.bad(split, str(path), problem)
                continue
            if len(poses) < self.min_frames:
                prep.drop(split, str(path), "too short")
                continue
            out.setdefault(split, []).append(
                Clip(str(path), poses, trans, label, self.fps, tags=tags)
            )
        return out

    def read_motion(self, path: Path) -> tuple[np.ndarray, np.ndarray]:
        """SMPL poses (T, 72) and root translation (T, 3) of a BVH file at ``data.fps``."""
        try:
            motion = read_bvh(path)
        except BvhError as err:
            raise _problem(err, path, "unreadable file") from None
        try:
            self.rig.check(motion)
        except BadInputError as err:
            raise _problem(err, path, "missing joints") from None
        try:
            poses, trans = retarget.retarget(motion, self.rig, self.library_calibration())
        except BadInputError as err:
            raise _problem(err, path, "cannot retarget") from None
        aa, trans = resample(
            torch.from_numpy(poses).view(-1, NUM_JOINTS, 3),
            torch.from_numpy(trans),
            source_fps(motion.frame_time),
            self.fps,
        )
        return aa.reshape(-1, 72).numpy(), trans.numpy()

    def label_of(self, path: Path, prep: Preparation) -> tuple[int, dict[str, str]]:
        """The label and tags of a BVH file (a SourceProblem when it has no known label)."""
        if self.label_regex is not None:
            return self._label_from_name(path.stem)
        return self._label_from_sidecar(path.with_suffix(".json"), prep)

    def _shown_classes(self) -> str:
        return ", ".join(self.class_names[:12]) + (", ..." if self.num_classes > 12 else "")

    def _label_from_name(self, stem: str) -> tuple[int, dict[str, str]]:
        match = self.label_regex.fullmatch(stem)
        if match is None:
            raise SourceProblem(
                "unknown label",
                f"the file name does not match data.label_pattern {self.label_pattern!r}",
            )
        groups = {k: v for k, v in match.groupdict().items() if v is not None}
        if "label" not in groups:
            raise SourceProblem(
                "unknown label", "the group 'label' of data.label_pattern matched nothing"
            )
        label = groups.pop("label")
        if label not in self.class_names:
            raise SourceProblem(
                "unknown label",
                f"unknown label {label!r} from the file name "
                f"(data.class_names: {self._shown_classes()})",
            )
        return self.class_names.index(label), groups

    def _label_from_sidecar(self, path: Path, prep: Preparation) -> tuple[int, dict[str, str]]:
        where = f"sidecar {path.name}"
        if not prep.record(path):
            raise SourceProblem("missing label", f"no {path.name} beside it with its label")
        try:
            if path.stat().st_size > MAX_SIDECAR_BYTES:
                raise SourceProblem(
                    "bad sidecar", f"{where}: larger than {MAX_SIDECAR_BYTES} bytes"
                )
            record = json.loads(path.read_bytes())
        except (OSError, ValueError, RecursionError) as err:
            detail = "nested too deeply" if isinstance(err, RecursionError) else err
            raise SourceProblem("bad sidecar", f"{where}: not valid JSON ({detail})") from None
        if not isinstance(record, dict):
            raise SourceProblem(
                "bad sidecar", f"{where}: a JSON object expected, got {type(record).__name__}"
            )
        if self.label_key not in record:
            raise SourceProblem(
                "missing label", f"{where} has no key {self.label_key!r} (data.label_key)"
            )
        label = record[self.label_key]
        if isinstance(label, str) and label in self.class_names:
            label = self.class_names.index(label)
        elif (
            isinstance(label, bool)
            or not isinstance(label, int)
            or not 0 <= label < self.num_classes
        ):
            raise SourceProblem(
                "unknown label",
                f"{where}: unknown label {label!r} (a class name or an index "
                f"0..{self.num_classes - 1} into data.class_names: {self._shown_classes()})",
            )
        others = {k: v for k, v in record.items() if k != self.label_key}
        return label, self.sidecar_tags(others, where)

    def sidecar_tags(self, record: dict[str, Any], where: str) -> dict[str, str]:
        """The tags of a clip from its sidecar's keys besides the label (as strings)."""
        return {str(k): _tag(v) for k, v in record.items()}


def _compile(pattern: Any) -> re.Pattern:
    """``data.label_pattern`` compiled; it must have a named group ``label``."""
    if not isinstance(pattern, str) or not pattern:
        raise ConfigError(
            "data.label_pattern must be a regular expression with a group (?P<label>...), "
            f"got {pattern!r}"
        )
    try:
        regex = re.compile(pattern)
    except re.error as err:
        raise ConfigError(f"data.label_pattern {pattern!r}: {err}") from None
    if "label" not in regex.groupindex:
        raise ConfigError(
            f"data.label_pattern {pattern!r} has no group (?P<label>...) for the class name"
        )
    return regex
