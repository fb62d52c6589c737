"""Observed motion uploaded to the demo: an npz (as ``sample.py`` writes one motion, or
any ``poses``/``rot6d`` + ``trans`` file) or a BVH of a supported rig, parsed from memory.
A BVH is retargeted with its rig's library calibration where the demo has one (so its
poses map as the training clips' do), else calibrated from the upload alone.

Nothing of an upload reaches a path: its bytes are read in memory, its kind is told by
its content (a zip archive or BVH text), never its name, and an npz is opened without
pickle after its members' count, compression and unpacked sizes are checked (a small zip
can unpack to GBs).
"""

from __future__ import annotations

import io
import math
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import torch

from posegpt.body.rotations import axis_angle_to_rot6d
from posegpt.body.skeleton import NUM_JOINTS
from posegpt.data.bvh import parse_bvh
from posegpt.data.bvh_library import source_fps
from posegpt.data.calibration import RigCalibration
from posegpt.data.retarget import Rig, retarget
from posegpt.data.safe_pickle import read_npy_header
from posegpt.demo.validation import RequestError
from posegpt.errors import BadInputError
from posegpt.export.npz import read_motion

# Members of an uploaded npz at most (a motion file holds a few arrays), and the
# signature that starts each member's entry in a zip's central directory.
MAX_MEMBERS = 64
_CENTRAL_ENTRY = b"PK\x01\x02"
# How np.savez and np.savez_compressed store members: Python's zipfile inflates a
# deflated member in bounded steps, but a bzip2 or LZMA one a read chunk at a time, whole
# (a few KiB of bzip2 can inflate to GiBs).
NUMPY_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)

# How many of its first frames to keep of a motion at a frame rate (None: the file has none).
Keep = Callable[[float | None], int]


@dataclass(frozen=True)
class Upload:
    """One uploaded motion: rot6d (T, 24, 6), trans (T, 3), its frame rate (None: the
    model's), and what it was (``npz`` or ``bvh (<rig>)``)."""

    rot6d: torch.Tensor
    trans: torch.Tensor
    fps: float | None
    kind: str


def _too_large(unpacked: int, max_unpacked: int) -> None:
    if unpacked > max_unpacked:
        raise RequestError(
            f"upload: the npz unpacks to {unpacked / 2**20:.0f} MiB, over the limit of "
            f"{max_unpacked / 2**20:.0f} MiB"
        )


def _check_members(data: bytes, max_unpacked: int) -> None:
    """Refuse an npz of more than :data:`MAX_MEMBERS` members, of members compressed in
    a way numpy never writes, or whose members unpack, or whose arrays' headers declare,
    more than ``max_unpacked`` bytes in all (numpy allocates an array from its header),
    before anything is loaded. What is cheap to check goes first: the member count (each
    member costs memory to list), the sizes the zip declares (the reads are cut to them),
    then the arrays' headers (each over numpy's limit refused before it is read)."""
    members_listed = data.count(_CENTRAL_ENTRY)  # at least the members, never fewer
    if members_listed > MAX_MEMBERS:
        raise RequestError(
            f"upload: an npz of {members_listed} members, over the limit of {MAX_MEMBERS}"
        )
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
        members = archive.infolist()
        unpacked = sum(m.file_size for m in members)
        _too_large(unpacked, max_unpacked)
        for member in members:
            if member.compress_type not in NUMPY_METHODS:
                raise RequestError(
                    f"upload: not a readable npz (member {member.filename[:40]!r} is compressed "
                    "in a way numpy never writes; np.savez or np.savez_compressed files are read)"
                )
        declared = 0
        for member in members:
            with archive.open(member) as f:
                shape, _, dtype = read_npy_header(f)
            declared += math.prod(shape) * dtype.itemsize
    except RequestError:
        raise
    except Exception as err:  # untrusted bytes: zlib, lzma, tokenize, zipfile errors ...
        raise RequestError(f"upload: not a readable npz ({type(err).__name__}: {err})") from None
    _too_large(declared, max_unpacked)


def _npz(data: bytes, max_unpacked: int, keep: Keep | None) -> Upload:
    _check_members(data, max_unpacked)
    try:
        rot6d, trans, fps = read_motion(io.BytesIO(data), where="upload")
    except BadInputError as err:
        raise RequestError(str(err)) from None
    except Exception as err:  # untrusted bytes: whatever numpy or zipfile raises
        raise RequestError(f"upload: not a readable npz motion ({err})") from None
    frames = None if keep is None else keep(fps)
    return Upload(torch.from_numpy(rot6d[:frames]), torch.from_numpy(trans[:frames]), fps, "npz")


def _bvh(
    text: str,
    rigs: Mapping[str, Rig],
    keep: Keep | None,
    calibrations: Mapping[str, RigCalibration],
) -> Upload:
    read = None if keep is None else lambda frame_time: keep(source_fps(frame_time))
    motion = parse_bvh(text, "upload", read)
    problems = []
    for name, rig in rigs.items():
        try:
            rig.check(motion)
        except BadInputError as err:
            problems.append(f"{name}: {err}")
            continue
        poses, trans = retarget(motion, rig, calibrations.get(name))
        if not (np.isfinite(poses).all() and np.isfinite(trans).all()):
            raise RequestError("upload: NaN or inf in the retargeted BVH motion")
        aa = torch.from_numpy(poses).view(-1, NUM_JOINTS, 3)
        return Upload(
            axis_angle_to_rot6d(aa),
            torch.from_numpy(trans),
            source_fps(motion.frame_time),
            f"bvh ({name})",
        )
    raise RequestError(
        f"upload: the BVH's joints match no supported rig ({', '.join(rigs)}): "
        + "; ".join(problems)
    )


def parse_upload(
    data: bytes,
    rigs: Mapping[str, Rig],
    max_unpacked: int,
    keep: Keep | None = None,
    calibrations: Mapping[str, RigCalibration] | None = None,
) -> Upload:
    """The motion of an upload's bytes (see the module docstring); anything else is
    refused with a RequestError saying what was expected.

    ``keep`` says how many of the motion's first frames to keep (None: all): a BVH is read
    and retargeted only that far (its size on the wire says little of what retargeting all
    of it would take); an npz is cut to them (views: copy what is stored).
    ``calibrations``: rig name -> that rig's library calibration, for the rigs that have
    one."""
    if not data:
        raise RequestError("upload: the file is empty")
    if data[:4] == b"PK\x03\x04":
        return _npz(data, max_unpacked, keep)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = ""
    if text.lstrip("\ufeff \t\r\n").startswith("HIERARCHY"):
        try:
            return _bvh(text, rigs, keep, calibrations or {})
        except RequestError:
            raise
        except BadInputError as err:
            raise RequestError(str(err)) from None
    raise RequestError(
        "upload: not a motion file (expected an npz with poses or rot6d and trans, or a BVH file)"
    )
