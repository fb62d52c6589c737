"""``data=humanact12``: HumanAct12 (12 actions, 34 fine-grained sub-classes, 1191 clips).

Two public forms, picked by ``data.format``:

- ``poses`` (default): HumanAct12Poses, ``<root>/humanact12poses.pkl``, a pickled dict of
  lists ``poses`` (T, 72) SMPL axis-angle, ``joints3D`` (T, 24, 3) and ``y`` (labels
  0..11). Read with the allow-list unpickler (:mod:`posegpt.data.safe_pickle`). The root
  translation is taken from the ``joints3D`` pelvis. Coarse labels only.
- ``a2m_joints``: the Action2Motion folder of ``P01G01R01F0069T0143A0102.npy`` files,
  (T, 24, 3) joints each, labelled by the action code after ``A`` (the first two digits
  the coarse class 1..12, all four the fine class). Joints only: it serves the classifier
  (the evaluator), not the rotation-based stages.

Both are stored upside down with respect to our frame: y points down and the body faces
-z (a 180 degree turn about x, as the joints of the public files and of models trained on
them show), so preparation turns them upright. The files carry no frame rate:
``data.source_fps`` (20, the rate ACTOR and MDM render HumanAct12 at) says what it is.
There is one published split (all clips); ``data.split_fractions`` cuts train/val/test per
class with ``data.split_seed``.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from posegpt.body.skeleton import NUM_JOINTS, smpl_skeleton
from posegpt.body.transforms import resample, resample_joints
from posegpt.data.clips import Clip, check_split_fractions, stratified_splits
from posegpt.data.preparation import Preparation, PreparedDataModule, SourceProblem
from posegpt.data.safe_pickle import load_pickle
from posegpt.errors import BadInputError, ConfigError

log = logging.getLogger(__name__)

# HumanAct12Poses' SMPL fits and its joints3D agree to a few centimetres (our neutral
# skeleton against each subject's); far more means another frame or another file.
FIT_WARN_M = 0.10

COARSE_CLASSES = (
    "warm_up",
    "walk",
    "run",
    "jump",
    "drink",
    "lift_dumbbell",
    "sit",
    "eat",
    "turn_steering_wheel",
    "phone",
    "boxing",
    "throw",
)

# Action2Motion's fine-grained action codes (the file names' A<code>) and their names
FINE_CLASSES = {
    "0101": "warm_up_wristankle",
    "0102": "warm_up_pectoral",
    "0103": "warm_up_eblowback",
    "0104": "warm_up_bodylean_right_arm",
    "0105": "warm_up_bodylean_left_arm",
    "0106": "warm_up_bow_right",
    "0107": "warm_up_bow_left",
    "0201": "walk",
    "0301": "run",
    "0401": "jump_handsup",
    "0402": "jump_vertical",
    "0501": "drink_bottle_righthand",
    "0502": "drink_bottle_lefthand",
    "0503": "drink_cup_righthand",
    "0504": "drink_cup_lefthand",
    "0505": "drink_both_hands",
    "0601": "lift_dumbbell_with_right_hand",
    "0602": "lift_dumbbell_with_left_hand",
    "0603": "lift_dumbbells_with_both_hands",
    "0604": "lift_dumbbell_over_head",
    "0605": "lift_dumbbells_with_both_hands_and_bend_legs",
    "0701": "sit",
    "0801": "eat_finger_right",
    "0802": "eat_pie_hamburger",
    "0803": "eat_with_left_hand",
    "0901": "turn_steering_wheel",
    "1001": "take_out_phone_call_and_put_phone_back",
    "1002": "call_with_left_hand",
    "1101": "boxing_left_right",
    "1102": "boxing_left_upwards",
    "1103": "boxing_right_upwards",
    "1104": "boxing_right_left",
    "1201": "throw_right_hand",
    "1202": "throw_both_hands",
}

FORMATS = ("poses", "a2m_joints")
PKL_NAME = "humanact12poses.pkl"
A2M_NAME = re.compile(r"^P\d+G\d+R\d+F\d+T\d+A(\d{4})\.npy$")

# The publishers' frame -> ours: a half turn about x (y down, facing -z -> y up, facing +z)
UPRIGHT = np.diag([1.0, -1.0, -1.0])


def classes_for(num_classes: int) -> list[str]:
    """The 12 coarse classes, or the 34 fine-grained ones (in action-code order)."""
    if num_classes == len(COARSE_CLASSES):
        return list(COARSE_CLASSES)
    if num_classes == len(FINE_CLASSES):
        return list(FINE_CLASSES.values())
    raise ConfigError(
        f"data.num_classes for HumanAct12 must be {len(COARSE_CLASSES)} (coarse classes) or "
        f"{len(FINE_CLASSES)} (fine-grained sub-classes), got {num_classes}"
    )


def a2m_label(file_name: str, fine: bool) -> int:
    """The label of an Action2Motion file from its action code."""
    match = A2M_NAME.match(file_name)
    if match is None:
        raise SourceProblem(
            "unknown label",
            "file name is not P<n>G<n>R<n>F<n>T<n>A<code>.npy, so it carries no action code",
        )
    code = match.group(1)
    if code not in FINE_CLASSES:
        raise SourceProblem("unknown label", f"unknown action code A{code}")
    return list(FINE_CLASSES).index(code) if fine else int(code[:2]) - 1


def upright_joints(joints: np.ndarray) -> np.ndarray:
    """Joints (T, 24, 3) in the publishers' frame -> ours."""
    return (joints @ UPRIGHT.T).astype(np.float32)


def upright_motion(poses: np.ndarray, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """HumanAct12Poses poses (T, 72) and joints3D (T, 24, 3) -> our poses and root trans."""
    aa = torch.from_numpy(np.ascontiguousarray(poses, dtype=np.float32)).view(-1, NUM_JOINTS, 3)
    root = torch.from_numpy(UPRIGHT.astype(np.float32)) @ axis_angle_to_matrix(aa[:, 0])
    aa = torch.cat([matrix_to_axis_angle(root)[:, None], aa[:, 1:]], dim=1)
    pelvis = upright_joints(joints)[:, 0]
    trans = pelvis - smpl_skeleton().offsets[0].numpy()
    return aa.reshape(-1, 72).numpy(), trans.astype(np.float32)


def fit_gap(poses: np.ndarray, trans: np.ndarray, joints: np.ndarray) -> float:
    """Mean distance (m) between FK joints of our poses and the upright joints3D, both
    relative to their pelvis: how well the SMPL fits and the joints agree."""
    aa = torch.from_numpy(poses).view(-1, NUM_JOINTS, 3)
    fk = forward_kinematics_matrix(axis_angle_to_matrix(aa), torch.from_numpy(trans)).numpy()
    target = upright_joints(joints)
    return float(np.linalg.norm((fk - fk[:, :1]) - (target - target[:, :1]), axis=-1).mean())


def _array(value: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a numeric array of ``shape`` (None: any length), else a SourceProblem."""
    array = np.asarray(value) if isinstance(value, np.ndarray | list) else None
    if (
        array is None
        or array.dtype.kind not in "fiu"
        or array.ndim != len(shape)
        or any(s is not None and s != n for s, n in zip(shape, array.shape, strict=True))
    ):
        got = getattr(array, "shape", type(value).__name__)
        want = "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"
        raise SourceProblem("wrong shape", f"{name} shape {got}, expected {want}")
    return array


class HumanAct12DataModule(PreparedDataModule):
    """``data=humanact12``.

    Args:
        root: the folder holding ``humanact12poses.pkl`` and/or the Action2Motion
            ``HumanAct12`` folder of npy files (or being that folder).
        cache_dir: where the prepared clips go.
        format: ``poses`` (HumanAct12Poses) or ``a2m_joints`` (Action2Motion joints).
        source_fps: the frame rate of the files (they do not say).
        split_fractions, split_seed: the per-class train/val/test cut.
        num_classes: 12 (coarse) or 34 (fine-grained; ``a2m_joints`` only).
        class_names: must be the names of that class set.
        **kwargs: the :class:`MotionDataModule` arguments.
    """

    dataset_name = "humanact12"
    classes_for = staticmethod(classes_for)

    def __init__(
        self,
        *,
        root: str,
        cache_dir: str,
        format: str = "poses",
        source_fps: float = 20.0,
        split_fractions: Sequence[float] = (0.8, 0.1, 0.1),
        split_seed: int = 0,
        num_classes: int = len(COARSE_CLASSES),
        class_names: Sequence[str] | None = None,
        **kwargs: Any,
    ) -> None:
        if format not in FORMATS:
            raise ConfigError(f"data.format must be one of {', '.join(FORMATS)}, got {format!r}")
        if format == "poses" and num_classes != len(COARSE_CLASSES):
            raise ConfigError(
                "HumanAct12Poses has the 12 coarse labels only; the 34 fine-grained classes "
                "come from the Action2Motion file names: use data.format=a2m_joints"
            )
        if source_fps <= 0:
            raise ConfigError(f"data.source_fps must be positive, got {source_fps}")
        check_split_fractions(split_fractions)
        super().__init__(
            root=root,
            cache_dir=cache_dir,
            num_classes=num_classes,
            class_names=class_names,
            **kwargs,
        )
        self.format = format
        self.source_fps = float(source_fps)
        self.split_fractions = [float(f) for f in split_fractions]
        self.split_seed = int(split_seed)

    @property
    def has_rotations(self) -> bool:
        return self.format == "poses"

    def joints_only_hint(self) -> str:
        return "use data.format=poses (HumanAct12Poses)"

    def settings(self) -> dict[str, Any]:
        return {
            **super().settings(),
            "format": self.format,
            "source_fps": self.source_fps,
            "split_fractions": self.split_fractions,
            "split_seed": self.split_seed,
        }

    def build(self, prep: Preparation) -> dict[str, list[Clip]]:
        self.require_root(f"{PKL_NAME} or the Action2Motion HumanAct12 folder")
        gaps: list[float] = []  # per clip, how far the SMPL fit is from joints3D
        if self.format == "poses":
            items, splits = self._read_poses(prep, gaps)
        else:
            items, splits = self._read_a2m(prep)
        out: dict[str, list[Clip]] = {}
        for (name, make), split in zip(items, splits, strict=True):
            try:
                clip = make()
            except SourceProblem as problem:
                prep.bad(split, name, problem)
                continue
            out.setdefault(split, []).append(clip)
        if gaps:
            gap = float(np.mean(gaps))
            log.log(
                logging.WARNING if gap > FIT_WARN_M else logging.INFO,
                "humanact12: SMPL poses and joints3D differ by %.1f cm per joint on average "
                "(pelvis-relative)%s",
                100 * gap,
                ": far more than fits differ from their joints; is this HumanAct12Poses?"
                if gap > FIT_WARN_M
                else "",
            )
        return out

    def _resampled_motion(self, poses: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, ...]:
        aa, tr = resample(
            torch.from_numpy(poses).view(-1, NUM_JOINTS, 3),
            torch.from_numpy(trans),
            self.source_fps,
            self.fps,
        )
        return aa.reshape(-1, 72).numpy(), tr.numpy()

    def _read_poses(self, prep: Preparation, gaps: list[float]) -> tuple[list, list[str]]:
        path = self.root / PKL_NAME
        if not prep.record(path):
            raise BadInputError(
                f"data.root={self.root}: no {PKL_NAME} (data.format=poses reads HumanAct12Poses; "
                "data.format=a2m_joints reads the Action2Motion joints folder)"
            )
        data = load_pickle(path)
        if not isinstance(data, dict):
            raise BadInputError(f"{path}: expected a dict, got {type(data).__name__}")
        for key in ("poses", "joints3D", "y"):
            if key not in data:
                raise BadInputError(f"{path}: no key {key!r} (has {', '.join(map(str, data))})")
            if not isinstance(data[key], list | tuple | np.ndarray):
                raise BadInputError(f"{path}: {key!r} should be a list, got {type(data[key])}")
        counts = {key: len(data[key]) for key in ("poses", "joints3D", "y")}
        if len(set(counts.values())) != 1:
            raise BadInputError(f"{path}: lists of different lengths {counts}")
        labels = [y if isinstance(y, int | np.integer) else -1 for y in data["y"]]
        splits = stratified_splits(labels, self.split_fractions, self.split_seed)

        def make(i: int) -> Clip:
            poses = _array(data["poses"][i], "poses", (None, 72))
            joints = _array(data["joints3D"][i], "joints3D", (None, NUM_JOINTS, 3))
            if len(joints) != len(poses):
                raise SourceProblem(
                    "wrong shape", f"{len(poses)} poses but {len(joints)} joints3D frames"
                )
            label = data["y"][i]
            if not isinstance(label, int | np.integer) or not 0 <= label < self.num_classes:
                raise SourceProblem(
                    "unknown label", f"unknown label {label!r} (expected 0..{self.num_classes - 1})"
                )
            if len(poses) == 0:
                raise SourceProblem("zero-length", "zero-length clip")
            if not (np.isfinite(poses).all() and np.isfinite(joints).all()):
                raise SourceProblem("NaN/inf", "NaN or inf values")
            poses, trans = upright_motion(poses, joints)
            gaps.append(fit_gap(poses, trans, joints))
            poses, trans = self._resampled_motion(poses, trans)
            return Clip(f"{path}[{i}]", poses, trans, int(label), self.fps)

        items = [(f"{path}[{i}]", lambda i=i: make(i)) for i in range(counts["y"])]
        return items, splits

    def _a2m_folder(self) -> Path:
        nested = self.root / "HumanAct12"
        return nested if nested.is_dir() else self.root

    def _read_a2m(self, prep: Preparation) -> tuple[list, list[str]]:
        folder = self._a2m_folder()
        prep.record(self.root / "HumanAct12")  # present or not: one added later is read
        prep.record(folder)
        files = sorted(folder.glob("*.npy"))
        if not files:
            raise BadInputError(
                f"data.root={self.root}: no .npy files of the Action2Motion HumanAct12 joints "
                "(expected P01G01R01F0069T0143A0102.npy and the like, there or in HumanAct12/)"
            )
        fine = self.num_classes == len(FINE_CLASSES)
        labels = []
        for path in files:
            try:
                labels.append(a2m_label(path.name, fine))
            except SourceProblem:
                labels.append(-1)
        splits = stratified_splits(labels, self.split_fractions, self.split_seed)

        def make(path: Path, label: int) -> Clip:
            prep.record(path)
            if label < 0:
                a2m_label(path.name, fine)  # raises the SourceProblem that says why
            try:
                joints = np.load(path, allow_pickle=False)
            except (OSError, ValueError, EOFError) as err:
                raise SourceProblem("unreadable file", f"truncated or not an npy ({err})") from None
            joints = _array(joints, "joints", (None, NUM_JOINTS, 3))
            if len(joints) == 0:
                raise SourceProblem("zero-length", "zero-length clip")
            if not np.isfinite(joints).all():
                raise SourceProblem("NaN/inf", "NaN or inf values")
            joints = resample_joints(
                torch.from_numpy(upright_joints(joints)), self.source_fps, self.fps
            )
            return Clip(str(path), None, None, label, self.fps, joints.numpy())

        items = [
            (str(path), lambda p=path, y=y: make(p, y))
            for path, y in zip(files, labels, strict=True)
        ]
        return items, splits
