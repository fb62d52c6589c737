"""``data=grab``: GRAB whole-body grasps (10 subjects, 51 objects, SMPL-X at 120 fps).

Files ``<root>/grab/s1 ... s10/<object>_<intent>_<n>.npz`` (``<root>/s1 ...`` is accepted
too). Each key of an npz is a 0-d object array holding a value or a nested dict (a
pickle, read with the allow-list unpickler of :mod:`posegpt.data.safe_pickle`); only
``framerate`` and ``body`` (``params.transl`` (T, 3) and ``params.fullpose`` (T, 165)) are
read. The SMPL-X body becomes the SMPL 24 joints (:mod:`posegpt.data.amass`), turned from
GRAB's z-up (the AMASS frame; GRAB is an AMASS subset) to our y-up and resampled from
120 fps to ``data.fps``.

Label: the intent read from the file name, lift, pass, offhand, or use for every other
sequence (eat, drink, inspect, ...). Splits: GRAB's official split by object
(``data.test_objects``, ``data.val_objects``; every other object is train).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from posegpt.data.amass import checked_motion, smpl_motion_from_zup
from posegpt.data.clips import Clip
from posegpt.data.preparation import Preparation, PreparedDataModule, SourceProblem
from posegpt.data.safe_pickle import UnsafePickleError, load_npz
from posegpt.errors import BadInputError, ConfigError

INTENTS = ("lift", "pass", "offhand", "use")
TEST_OBJECTS = ("mug", "wineglass", "camera", "binoculars", "fryingpan", "toothpaste")
VAL_OBJECTS = ("apple", "toothbrush", "elephant", "hand")
SUBJECT_DIR = re.compile(r"^s\d+$")
SEQUENCE_NAME = re.compile(r"^(?P<object>[a-z0-9]+)_(?P<action>[a-z0-9_]+?)(?:_\d+)?$")


def classes_for(num_classes: int) -> list[str]:
    """GRAB's four intents."""
    if num_classes != len(INTENTS):
        raise ConfigError(f"data.num_classes for GRAB must be {len(INTENTS)}, got {num_classes}")
    return list(INTENTS)


def parse_name(stem: str) -> tuple[str, int]:
    """(object, intent label) from a sequence name such as ``mug_pass_1``."""
    match = SEQUENCE_NAME.match(stem)
    if match is None:
        raise SourceProblem(
            "unknown label",
            "cannot read object and intent from the file name (expected <object>_<intent>_<n>.npz)",
        )
    words = match.group("action").split("_")
    intent = next((i for i in INTENTS[:-1] if i in words), "use")
    return match.group("object"), INTENTS.index(intent)


def _item(value: Any) -> Any:
    """The value inside a 0-d object array (how GRAB stores every key)."""
    if isinstance(value, np.ndarray) and value.dtype == object and value.ndim == 0:
        return value.item()
    return value


def read_grab(path: Path) -> tuple[np.ndarray, np.ndarray, float]:
    """(T, 24, 3) SMPL axis-angle (z-up), (T, 3) trans and the frame rate of a GRAB npz."""
    data = load_npz(path, keys={"body", "framerate"})
    for key in ("body", "framerate"):
        if key not in data:
            raise SourceProblem("missing key", f"no key {key!r}")
    body = _item(data["body"])
    params = body.get("params") if isinstance(body, Mapping) else None
    if not isinstance(params, Mapping):
        raise SourceProblem("missing key", "no body.params dict")
    for key in ("transl", "fullpose"):
        if key not in params:
            raise SourceProblem("missing key", f"no key body.params.{key}")
    return checked_motion(
        params["fullpose"],
        params["transl"],
        _item(data["framerate"]),
        ("body.params.fullpose", "body.params.transl", "framerate"),
    )


class GrabDataModule(PreparedDataModule):
    """``data=grab``.

    Args:
        root: the extracted GRAB folder (holding ``grab/s1`` ... or ``s1`` ...).
        cache_dir: where the prepared clips go.
        test_objects, val_objects: the split by object (GRAB's official one by default).
        num_classes, class_names: the four intents.
        **kwargs: the :class:`MotionDataModule` arguments.
    """

    dataset_name = "grab"
    classes_for = staticmethod(classes_for)

    def __init__(
        self,
        *,
        root: str,
        cache_dir: str,
        test_objects: Sequence[str] = TEST_OBJECTS,
        val_objects: Sequence[str] = VAL_OBJECTS,
        num_classes: int = len(INTENTS),
        class_names: Sequence[str] | None = None,
        **kwargs: Any,
    ) -> None:
        both = set(test_objects) & set(val_objects)
        if both:
            raise ConfigError(f"data.test_objects and data.val_objects share {sorted(both)}")
        super().__init__(
            root=root,
            cache_dir=cache_dir,
            num_classes=num_classes,
            class_names=class_names,
            **kwargs,
        )
        self.test_objects = sorted(test_objects)
        self.val_objects = sorted(val_objects)

    def settings(self) -> dict[str, Any]:
        return {
            **super().settings(),
            "test_objects": self.test_objects,
            "val_objects": self.val_objects,
        }

    def _split_of(self, obj: str) -> str:
        if obj in self.test_objects:
            return "test"
        return "val" if obj in self.val_objects else "train"

    def subject_dirs(self) -> list[Path]:
        """The s1 ... s10 folders under ``root/grab`` or ``root``."""
        for base in (self.root / "grab", self.root):
            dirs = sorted(
                (p for p in base.glob("s*") if p.is_dir() and SUBJECT_DIR.match(p.name)),
                key=lambda p: int(p.name[1:]),
            )
            if dirs:
                return dirs
        raise BadInputError(
            f"data.root={self.root}: no subject folders grab/s1 ... grab/s10 (or s1 ... s10) "
            "holding GRAB's <object>_<intent>_<n>.npz files"
        )

    def build(self, prep: Preparation) -> dict[str, list[Clip]]:
        self.require_root("GRAB's grab/s1 ... grab/s10 folders")
        subjects = self.subject_dirs()
        # GRAB comes one subject per archive: a subject folder added later rebuilds
        prep.record(self.root / "grab")
        prep.record(subjects[0].parent)
        files = []
        for folder in subjects:
            prep.record(folder)
            files.extend(sorted(folder.glob("*.npz")))
        out: dict[str, list[Clip]] = {}
        for path in prep.progress(files, len(files), "GRAB files"):
            prep.record(path)
            name = str(path)
            try:
                obj, label = parse_name(path.stem)
            except SourceProblem as problem:
                prep.bad("train", name, problem)
                continue
            split = self._split_of(obj)
            try:
                aa, trans, src_fps = read_grab(path)
            except SourceProblem as problem:
                prep.bad(split, name, problem)
                continue
            except UnsafePickleError:
                raise  # a crafted file is never just skipped
            except BadInputError as err:  # a truncated or corrupt npz
                message = str(err).removeprefix(f"{path}: ")
                prep.bad(split, name, SourceProblem("unreadable file", message))
                continue
            poses, trans = smpl_motion_from_zup(aa, trans, src_fps, self.fps)
            out.setdefault(split, []).append(Clip(name, poses, trans, label, self.fps))
        return out
