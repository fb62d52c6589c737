"""AMASS motion files (SMPL-H and SMPL-X npz) and the SMPL-H/X -> SMPL 24-joint conversion.

SMPL's 24 joints are the root and 21 body joints that SMPL-H and SMPL-X share, then one
joint per hand: SMPL-H/X have 15 per hand, and the first of each (the index finger's
base) takes the place of SMPL's hand joint. SMPL-X puts jaw and eyes between the body
and the hands, hence its other offsets. Joint positions then come from our own forward
kinematics on the SMPL neutral skeleton (no body model files): the AMASS ``trans`` is kept
as the root translation, which places the pelvis within the few centimetres by which the
subject's rest pelvis differs from the neutral one.

AMASS (and GRAB) are z-up; :func:`smpl_motion_from_zup` turns a motion into our y-up frame
and resamples it, vectorised over frames and joints.
"""

from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath

import numpy as np
import torch

from posegpt.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from posegpt.body.transforms import resample, zup_to_yup
from posegpt.data.preparation import SourceProblem

# joint rows of the (T, J * 3) pose vectors that make SMPL's 24 joints
SMPLH_TO_SMPL = (*range(22), 22, 22 + 15)  # 52 joints: body 22, left hand 15, right hand 15
SMPLX_TO_SMPL = (*range(22), 25, 25 + 15)  # 55 joints: body 22, jaw, 2 eyes, hands 15 + 15
POSE_WIDTHS = {156: ("smplh", SMPLH_TO_SMPL), 165: ("smplx", SMPLX_TO_SMPL)}

# BABEL's feat_p names the SMPL-H release; the SMPL-X release renames these subsets
SMPLX_SUBSET_NAMES = {
    "DFaust_67": "DFaust",
    "Transitions_mocap": "Transitions",
    "TCD_handMocap": "TCDHands",
    "SSM_synced": "SSM",
    "MPI_mosh": "MoSh",
    "MPI_HDM05": "HDM05",
    "MPI_Limits": "PosePrior",
    "BioMotionLab_NTroje": "BMLrub",
}
AMASS_MODELS = ("auto", "smplh", "smplx")


def smpl_joints_from_pose(pose: np.ndarray, source: str) -> np.ndarray:
    """(T, 156) SMPL-H or (T, 165) SMPL-X axis-angle poses -> (T, 24, 3) SMPL joints."""
    if pose.ndim != 2 or pose.shape[1] not in POSE_WIDTHS:
        raise SourceProblem(
            "wrong shape",
            f"{source} shape {pose.shape}, expected (T, 156) SMPL-H or (T, 165) SMPL-X",
        )
    _, rows = POSE_WIDTHS[pose.shape[1]]
    return pose.reshape(pose.shape[0], pose.shape[1] // 3, 3)[:, list(rows)]


def smpl_motion_from_zup(
    aa: np.ndarray, trans: np.ndarray, src_fps: float, dst_fps: float
) -> tuple[np.ndarray, np.ndarray]:
    """A z-up SMPL motion (T, 24, 3) axis-angle + (T, 3) -> y-up (T', 72), (T', 3) at dst_fps."""
    aa_t = torch.from_numpy(np.ascontiguousarray(aa, dtype=np.float32))
    trans_t = torch.from_numpy(np.ascontiguousarray(trans, dtype=np.float32))
    aa_t, trans_t = resample(aa_t, trans_t, src_fps, dst_fps)
    root, trans_t = zup_to_yup(axis_angle_to_matrix(aa_t[:, :1]), trans_t)
    aa_t = torch.cat([matrix_to_axis_angle(root), aa_t[:, 1:]], dim=1)
    return aa_t.reshape(-1, 72).numpy(), trans_t.numpy()


def check_finite(name: str, array: np.ndarray) -> None:
    """SourceProblem naming the first bad frame when ``array`` (T, ...) has NaN or inf."""
    bad = ~np.isfinite(array.reshape(array.shape[0], -1)).all(axis=1)
    if bad.any():
        frames = np.flatnonzero(bad)
        raise SourceProblem(
            "NaN/inf", f"NaN or inf in {name} at {len(frames)} frames (first: frame {frames[0]})"
        )


def feat_p_candidates(amass_root: Path, feat_p: str, model: str = "auto") -> list[Path]:
    """Where BABEL's ``feat_p`` may be under ``amass_root``, most likely first.

    SMPL-H (BABEL's own naming) with and without the doubled subset folder
    (``CMU/CMU/11/...`` as BABEL joins it, ``CMU/11/...`` as the archives unpack), then
    the SMPL-X release's names (``*_stageii.npz``, underscores for spaces, renamed
    subsets) in both layouts. ``model`` restricts the list to one release.
    """
    parts = PurePosixPath(feat_p).parts
    if not parts or PurePosixPath(feat_p).is_absolute() or ".." in parts:
        raise SourceProblem("bad record", f"feat_p {feat_p!r} is not a path inside amass_root")
    layouts = [parts, parts[1:]] if len(parts) > 1 else [parts]
    out = []
    if model in ("auto", "smplh"):
        out += [amass_root.joinpath(*p) for p in layouts]
    if model in ("auto", "smplx"):
        for p in layouts:
            renamed = [SMPLX_SUBSET_NAMES.get(c, c).replace(" ", "_") for c in p]
            renamed[-1] = renamed[-1].replace("_poses.npz", "_stageii.npz")
            out.append(amass_root.joinpath(*renamed))
    return list(dict.fromkeys(out))


def read_amass(path: Path) -> tuple[np.ndarray, np.ndarray, float]:
    """(T, 24, 3) SMPL axis-angle, (T, 3) trans (z-up) and the frame rate of an AMASS npz.

    Raises :class:`SourceProblem` for an unreadable file, a missing key, a wrong shape,
    NaN/inf, a zero-length motion or an invalid frame rate.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = set(data.files)
            for key in ("poses", "trans"):
                if key not in keys:
                    raise SourceProblem(
                        "missing key", f"no key {key!r} (has {', '.join(sorted(keys))})"
                    )
            rate_key = next((k for k in ("mocap_framerate", "mocap_frame_rate") if k in keys), None)
            if rate_key is None:
                raise SourceProblem(
                    "missing key",
                    "no key 'mocap_framerate' (SMPL-H) or 'mocap_frame_rate' (SMPL-X)",
                )
            pose, trans, rate = data["poses"], data["trans"], data[rate_key]
    except SourceProblem:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise SourceProblem("unreadable file", f"truncated or not an npz file ({err})") from None
    return checked_motion(pose, trans, rate, ("poses", "trans", rate_key))


def checked_motion(
    pose: np.ndarray, trans: np.ndarray, rate: object, keys: tuple[str, str, str]
) -> tuple[np.ndarray, np.ndarray, float]:
    """(T, 24, 3) SMPL axis-angle, (T, 3) trans and the frame rate from a file's SMPL-H/X
    ``pose``, ``trans`` and ``rate`` (named by ``keys`` in the problems), after checking
    shapes, length, frame rate and finiteness."""
    pose_key, trans_key, rate_key = keys
    pose, trans = np.asarray(pose), np.asarray(trans)
    if pose.dtype.kind not in "fiu" or trans.dtype.kind not in "fiu":
        raise SourceProblem("wrong shape", f"{pose_key} / {trans_key} are not numeric arrays")
    aa = smpl_joints_from_pose(pose, pose_key)
    if trans.shape != (pose.shape[0], 3):
        raise SourceProblem(
            "wrong shape", f"{trans_key} shape {trans.shape}, expected ({pose.shape[0]}, 3)"
        )
    if pose.shape[0] == 0:
        raise SourceProblem("zero-length", "zero-length motion (0 frames)")
    try:
        fps = float(rate)
    except (TypeError, ValueError):
        fps = float("nan")
    if not np.isfinite(fps) or fps <= 0:
        raise SourceProblem("invalid fps", f"invalid {rate_key} {rate!r}")
    check_finite(pose_key, aa)
    check_finite(trans_key, trans)
    return aa, trans, fps
