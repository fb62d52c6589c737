"""Reading BVH motion capture files (the Bandai-Namco datasets, our own exports, any rig).

What a file means, as this reader takes it:

- HIERARCHY: one ``ROOT`` with nested ``JOINT`` blocks; each holds an ``OFFSET x y z``
  and a ``CHANNELS n name...`` line, in that order, before its children. An ``End Site``
  block holds only an OFFSET: it ends a bone and is not a joint. Joints are numbered in
  file order, so parents precede children. ``{`` may follow its keyword on the same line
  or on the next one.
- CHANNELS: any of ``Xposition Yposition Zposition Xrotation Yrotation Zrotation``, each
  at most once, in any order (0, 3 and 6 channels are the usual counts). The MOTION
  columns are every joint's channels in file order.
- Rotation channels are Euler angles in degrees that compose in the order listed
  (intrinsic, the BVH convention): ``Zrotation Xrotation Yrotation`` is
  R = Rz(z) @ Rx(x) @ Ry(y); missing rotation channels are zero.
- A joint's local translation is its OFFSET, except that position channels, where
  present, replace the OFFSET component they name. That fits both common conventions:
  the Bandai-Namco files (Hips' position channels carry the world translation, those of
  the joints below repeat their OFFSET) and :mod:`posegpt.export.bvh` (root OFFSET 0,
  absolute root position channels).
- World transforms: R_world_j = R_world_parent @ R_local_j and
  pos_j = pos_parent + R_world_parent @ t_local_j (file units, file axes).
- MOTION: ``Frames: N``, ``Frame Time: seconds``, then exactly N lines of values (blank
  lines are skipped). Strict: fewer or more frame lines than N is an error (a caller
  that reads only the first frames, ``parse_bvh(frames_to_read=...)``, leaves the lines
  after them unread).

Accepted: CRLF or CR line ends, tabs or spaces, blank lines, a UTF-8 byte-order mark,
joint names with spaces or odd characters, scientific notation, a missing final newline.
Anything malformed raises :class:`BvhError`, one line ``<path>:<line>: <problem>`` (line
0 means the file as a whole: missing, unreadable, too large). Absurd sizes (more than
``MAX_JOINTS`` joints, ``MAX_FRAMES`` frames, ``MAX_FILE_BYTES`` bytes) are refused
before anything is allocated for them. Parsing only converts numbers: no eval, no
pickle, nothing is written.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posegpt.errors import BadInputError

MAX_JOINTS = 1000
MAX_FRAMES = 10_000_000
MAX_FILE_BYTES = 1 << 30
MAX_FRAME_TIME = 1.0  # seconds; a slower "frame rate" is a broken header
MIN_FRAME_TIME = 1e-4  # seconds; a faster one (over 10 kHz) too

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_AXIS = {
    name: i for names in (POSITION_CHANNELS, ROTATION_CHANNELS) for i, name in enumerate(names)
}
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_COUNT = re.compile(r"\d+", re.ASCII)
_NOT_FINITE = {"nan", "inf", "infinity"}


class BvhError(BadInputError):
    """A BVH file is unusable; the message is ``<path>:<line>: <problem>``."""


def _fail(path: str, line: int, problem: str) -> BvhError:
    return BvhError(f"{path}:{line}: {problem}")


def _show(token: str) -> str:
    """A token as it may appear in a one-line message."""
    return repr(token if len(token) <= 40 else token[:40] + "...")


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """One BVH file: its skeleton and its frames of channel values."""

    path: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: dict[int, np.ndarray]
    frame_time: float
    values: np.ndarray

    def __post_init__(self) -> None:
        joints = len(self.joint_names)
        columns = sum(len(c) for c in self.channels)
        if (
            len(self.parents) != joints
            or len(self.channels) != joints
            or self.offsets.shape != (joints, 3)
            or self.values.ndim != 2
            or self.values.shape[1] != columns
            or any(not -1 <= p < j for j, p in enumerate(self.parents))
        ):
            raise ValueError(f"BvhMotion {self.path}: inconsistent skeleton and channel values")

    @property
    def num_frames(self) -> int:
        return self.values.shape[0]

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        """The index of the joint called ``name``."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(
                f"{self.path}: no joint {name!r}; joints: {', '.join(self.joint_names)}"
            ) from None

    def local_transforms(
        self, joints: Sequence[int] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(T, J, 3, 3) local rotations and (T, J, 3) local translations (file units) of
        every joint, or of ``joints`` (indices, in that order)."""
        joints = range(self.num_joints) if joints is None else joints
        first = np.cumsum([0, *(len(c) for c in self.channels)])  # each joint's first column
        frames = self.num_frames
        rot = np.broadcast_to(np.eye(3), (frames, len(joints), 3, 3)).copy()
        trans = np.broadcast_to(self.offsets[list(joints)], (frames, len(joints), 3)).copy()
        pos_joint, pos_axis, pos_col = [], [], []
        rot_groups: dict[str, tuple[list[int], list[list[int]]]] = {}
        for k, j in enumerate(joints):
            order, cols = "", []
            for col, name in enumerate(self.channels[j], start=int(first[j])):
                if name in POSITION_CHANNELS:
                    pos_joint.append(k)
                    pos_axis.append(_AXIS[name])
                    pos_col.append(col)
                else:
                    order += name[0]
                    cols.append(col)
            if order:
                group = rot_groups.setdefault(order, ([], []))
                group[0].append(k)
                group[1].append(cols)
        trans[:, pos_joint, pos_axis] = self.values[:, pos_col]
        for order, (group_joints, cols) in rot_groups.items():
            angles = np.radians(self.values[:, np.asarray(cols)])  # (T, Jg, len(order))
            group_rot = _axis_rotation(order[0], angles[..., 0])
            for k, axis in enumerate(order[1:], start=1):
                group_rot = group_rot @ _axis_rotation(axis, angles[..., k])
            rot[:, group_joints] = group_rot
        return rot, trans

    def world_transforms(
        self, joints: Sequence[int] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(T, J, 3, 3) world rotations and (T, J, 3) world joint positions (file units,
        file axes) of every joint, or of ``joints`` (indices, in that order): only they
        and their ancestors are computed, so a rig's joints cost the same in a file of
        many more."""
        if joints is None:
            needed: list[int] = list(range(self.num_joints))
        else:
            chains: set[int] = set()
            for j in joints:
                while j >= 0 and j not in chains:
                    chains.add(j)
                    j = self.parents[j]
            needed = sorted(chains)  # parents precede their children
        rot, trans = self.local_transforms(needed)
        row = {j: k for k, j in enumerate(needed)}
        world_rot = np.empty_like(rot)
        world_pos = np.empty_like(trans)
        for k, j in enumerate(needed):
            if self.parents[j] < 0:
                world_rot[:, k] = rot[:, k]
                world_pos[:, k] = trans[:, k]
            else:
                p = row[self.parents[j]]
                world_rot[:, k] = world_rot[:, p] @ rot[:, k]
                world_pos[:, k] = world_pos[:, p] + (world_rot[:, p] @ trans[:, k, :, None])[..., 0]
        if joints is None:
            return world_rot, world_pos
        rows = [row[j] for j in joints]
        return world_rot[:, rows], world_pos[:, rows]


def _axis_rotation(axis: str, radians: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations by ``radians`` about the X, Y or Z axis."""
    c, s = np.cos(radians), np.sin(radians)
    one, zero = np.ones_like(c), np.zeros_like(c)
    rows = {
        "X": ((one, zero, zero), (zero, c, -s), (zero, s, c)),
        "Y": ((c, zero, s), (zero, one, zero), (-s, zero, c)),
        "Z": ((c, -s, zero), (s, c, zero), (zero, zero, one)),
    }[axis]
    return np.stack([np.stack(row, -1) for row in rows], -2)


def read_bvh(path: str | Path) -> BvhMotion:
    """Read and check one BVH file; raises :class:`BvhError` naming the file and line."""
    name = str(path)
    path = Path(path)
    try:
        if not path.exists():
            raise _fail(name, 0, "no such file")
        if not path.is_file():
            raise _fail(name, 0, "not a regular file")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise _fail(name, 0, f"{size} bytes, larger than a BVH file can sensibly be")
        raw = path.read_bytes()
    except (OSError, ValueError) as err:  # ValueError: a path with a NUL byte
        if isinstance(err, BvhError):
            raise
        raise _fail(name, 0, f"cannot read: {getattr(err, 'strerror', None) or err}") from err
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        raise _fail(name, line, "not a text file (bytes that are not UTF-8)") from None
    return parse_bvh(text, name)


def parse_bvh(
    text: str, path: str = "<string>", frames_to_read: Callable[[float], int] | None = None
) -> BvhMotion:
    """Parse the text of a BVH file; ``path`` names it in error messages.

    ``frames_to_read``, given the file's frame time, caps the frames read (a positive count):
    a file with more keeps its first ones, and the lines after them are neither read nor
    checked (for a caller that uses only the start of a long file)."""
    nul = text.find("\0")
    if nul >= 0:
        raise _fail(path, text.count("\n", 0, nul) + 1, "not a text file (binary data)")
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    text = text.removeprefix("\ufeff")
    if not text.strip():
        raise _fail(path, 1, "empty file")
    header = _Header(text, path)
    skeleton = _Skeleton(path)
    for line, raw in header.lines():
        if skeleton.feed(line, raw):
            break
    else:
        skeleton.finish_without_motion(header.line)
    frames, frame_time, frames_line = _motion_header(header, path)
    columns = sum(len(c) for c in skeleton.channels)
    if columns == 0:
        raise _fail(path, frames_line, "the hierarchy has no channels, so no motion")
    cap = frames if frames_to_read is None else frames_to_read(frame_time)
    end = _end_of_lines(text, header.pos, cap) if cap < frames else None
    if end is not None:  # else all of them (too few lines: the strict reading says so)
        frames = cap
    block = text[header.pos : end]
    values = _motion_values(block, header.line + 1, frames, columns, path, frames_line)
    return BvhMotion(
        path=path,
        joint_names=tuple(skeleton.names),
        parents=tuple(skeleton.parents),
        offsets=np.array(skeleton.offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(skeleton.channels),
        end_sites=skeleton.end_sites,
        frame_time=frame_time,
        values=values,
    )


class _Header:
    """Walks the non-blank lines of the text up to the motion values, keeping the line
    number and the position where the next line starts."""

    def __init__(self, text: str, path: str) -> None:
        self.text, self.path = text, path
        self.pos, self.line = 0, 0

    def lines(self):
        """(line number, raw line) of each non-blank line from the current position."""
        while self.pos < len(self.text):
            end = self.text.find("\n", self.pos)
            end = len(self.text) if end < 0 else end
            raw = self.text[self.pos : end]
            self.pos, self.line = end + 1, self.line + 1
            if raw.strip():
                yield self.line, raw

    def next_line(self, what: str) -> tuple[int, list[str]]:
        for line, raw in self.lines():
            return line, raw.split()
        raise _fail(self.path, self.line, f"the file ends where {what} should be")


def _number(token: str, path: str, line: int, what: str) -> float:
    if not _NUMBER.fullmatch(token):
        raise _fail(path, line, f"{what}: {_show(token)} is not a number")
    value = float(token)
    if not math.isfinite(value):
        raise _fail(path, line, f"{what}: {_show(token)} is out of range")
    return value


class _Skeleton:
    """The HIERARCHY section, fed one line at a time (iteratively: nesting depth is only
    bounded by MAX_JOINTS, not by Python's recursion limit)."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float] | None] = []
        self.channels: list[tuple[str, ...] | None] = []
        self.end_sites: dict[int, np.ndarray] = {}
        self.started = False
        self.root_done = False
        self.stack: list[tuple[int, bool, int]] = []  # (joint, is End Site, line opened)
        self.pending: tuple[int, bool, str] | None = None  # block waiting for its "{"
        self.end_offset: list[float] | None = None
        self.lines_of: dict[str, int] = {}

    def fail(self, line: int, problem: str) -> BvhError:
        return _fail(self.path, line, problem)

    def feed(self, line: int, raw: str) -> bool:
        """Take one non-blank line; True once it is the MOTION line."""
        tokens = raw.split()
        keyword = tokens[0]
        if not self.started:
            if tokens != ["HIERARCHY"]:
                raise self.fail(line, f"expected HIERARCHY, found {_show(raw.strip())}")
            self.started = True
            return False
        if self.pending is not None and keyword != "{":
            raise self.fail(line, f"expected '{{' to open {self.pending[2]}")
        if keyword in ("ROOT", "JOINT"):
            name = raw.strip()[len(keyword) :].strip()
            opens = name.endswith("{") and (name == "{" or name[-2].isspace())
            name = name[:-1].strip() if opens else name
            self._joint(line, keyword, name)
            if opens:
                self._open(line)
        elif tokens[:2] == ["End", "Site"]:
            self._end_site(line)
            if tokens[2:] == ["{"]:
                self._open(line)
            elif tokens[2:]:
                raise self.fail(line, f"unexpected {_show(' '.join(tokens[2:]))} after End Site")
        elif keyword == "OFFSET":
            self._offset(line, tokens)
        elif keyword == "CHANNELS":
            self._channels(line, tokens)
        elif keyword == "MOTION":
            if tokens != ["MOTION"]:
                raise self.fail(line, f"unexpected {_show(raw.strip())}")
            self._motion(line)
            return True
        elif all(t in ("{", "}") for t in tokens):
            for t in tokens:
                if t == "{":
                    self._open(line)
                else:
                    self._close(line)
        else:
            raise self.fail(line, f"unexpected {_show(keyword)} in the HIERARCHY section")
        return False

    def _top_joint(self, line: int, what: str) -> int:
        if not self.stack or self.stack[-1][1]:
            raise self.fail(line, f"{what} outside a joint block")
        return self.stack[-1][0]

    def _joint(self, line: int, keyword: str, name: str) -> None:
        if keyword == "ROOT":
            if self.root_done or self.stack:
                raise self.fail(line, "a second ROOT: only one skeleton per file is supported")
            parent = -1
        else:
            parent = self._top_joint(line, "JOINT")
            self._require_header(line, parent)
        if not name:
            raise self.fail(line, f"{keyword} without a name")
        if name in self.lines_of:
            raise self.fail(
                line, f"joint name {_show(name)} used twice (first at line {self.lines_of[name]})"
            )
        if len(self.names) >= MAX_JOINTS:
            raise self.fail(line, f"more than {MAX_JOINTS} joints")
        self.lines_of[name] = line
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append(None)
        self.channels.append(None)
        self.pending = (len(self.names) - 1, False, f"{keyword} {name}")

    def _end_site(self, line: int) -> None:
        joint = self._top_joint(line, "End Site")
        self._require_header(line, joint)
        if joint in self.end_sites:
            raise self.fail(line, f"a second End Site in joint {_show(self.names[joint])}")
        self.pending = (joint, True, f"the End Site of {self.names[joint]}")
        self.end_offset = None

    def _require_header(self, line: int, joint: int) -> None:
        if self.offsets[joint] is None or self.channels[joint] is None:
            raise self.fail(
                line, f"joint {_show(self.names[joint])} needs OFFSET and CHANNELS before this"
            )

    def _open(self, line: int) -> None:
        if self.pending is None:
            raise self.fail(line, "unbalanced braces: '{' that opens nothing")
        joint, is_end, _ = self.pending
        self.stack.append((joint, is_end, line))
        self.pending = None

    def _close(self, line: int) -> None:
        if not self.stack:
            raise self.fail(line, "unbalanced braces: '}' without a matching '{'")
        joint, is_end, _ = self.stack.pop()
        if is_end:
            if self.end_offset is None:
                raise self.fail(line, f"the End Site of {_show(self.names[joint])} has no OFFSET")
            self.end_sites[joint] = np.array(self.end_offset, dtype=np.float64)
        else:
            self._require_header(line, joint)
            self.root_done = self.root_done or not self.stack

    def _offset(self, line: int, tokens: list[str]) -> None:
        if not self.stack:
            raise self.fail(line, "OFFSET outside a joint block")
        if len(tokens) != 4:
            raise self.fail(line, f"OFFSET needs 3 numbers, found {len(tokens) - 1}")
        offset = [_number(t, self.path, line, "OFFSET") for t in tokens[1:]]
        joint, is_end, _ = self.stack[-1]
        if is_end:
            if self.end_offset is not None:
                raise self.fail(line, "a second OFFSET in an End Site")
            self.end_offset = offset
            return
        if self.offsets[joint] is not None or self.channels[joint] is not None:
            raise self.fail(line, f"joint {_show(self.names[joint])}: one OFFSET, then CHANNELS")
        self.offsets[joint] = offset

    def _channels(self, line: int, tokens: list[str]) -> None:
        joint = self._top_joint(line, "CHANNELS")
        if self.offsets[joint] is None or self.channels[joint] is not None:
            raise self.fail(line, f"joint {_show(self.names[joint])}: one OFFSET, then CHANNELS")
        if len(tokens) < 2 or not _COUNT.fullmatch(tokens[1]):
            raise self.fail(line, "CHANNELS needs a count, then the channel names")
        count, names = int(tokens[1]), tuple(tokens[2:])
        if count != len(names):
            raise self.fail(line, f"CHANNELS says {count} but names {len(names)}")
        for name in names:
            if name not in _AXIS:
                raise self.fail(
                    line,
                    f"unknown channel {_show(name)} (expected any of "
                    f"{' '.join(POSITION_CHANNELS + ROTATION_CHANNELS)})",
                )
        if len(set(names)) != len(names):
            raise self.fail(line, "CHANNELS names a channel twice")
        self.channels[joint] = names

    def _motion(self, line: int) -> None:
        if self.stack or self.pending is not None:
            opened = self.stack[-1][2] if self.stack else line
            raise self.fail(
                line, f"unbalanced braces: MOTION inside a block still open (from line {opened})"
            )
        if not self.root_done:
            raise self.fail(line, "MOTION before any ROOT")

    def finish_without_motion(self, line: int) -> None:
        if self.stack:
            raise self.fail(
                line,
                f"unbalanced braces: the file ends in a block opened at line {self.stack[-1][2]}",
            )
        raise self.fail(line, "no MOTION section")


def _motion_header(header: _Header, path: str) -> tuple[int, float, int]:
    """``Frames:`` and ``Frame Time:``: (frames, frame time, line of Frames:)."""
    line, tokens = header.next_line("Frames:")
    if len(tokens) != 2 or tokens[0] != "Frames:" or not _COUNT.fullmatch(tokens[1]):
        raise _fail(path, line, f"expected 'Frames: <count>', found {_show(' '.join(tokens))}")
    frames, frames_line = int(tokens[1]), line
    if frames == 0:
        raise _fail(path, line, "zero frames")
    if frames > MAX_FRAMES:
        raise _fail(path, line, f"Frames: {frames} is absurd (at most {MAX_FRAMES})")
    line, tokens = header.next_line("Frame Time:")
    if len(tokens) != 3 or tokens[:2] != ["Frame", "Time:"]:
        raise _fail(
            path, line, f"expected 'Frame Time: <seconds>', found {_show(' '.join(tokens))}"
        )
    if tokens[2].lower().lstrip("+-") in _NOT_FINITE:
        raise _fail(path, line, f"Frame Time: {_show(tokens[2])} is not finite")
    frame_time = _number(tokens[2], path, line, "Frame Time")
    if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
        raise _fail(
            path, line, f"Frame Time: {tokens[2]} s is absurd (needs {MIN_FRAME_TIME:g} <= t <= 1)"
        )
    return frames, frame_time, frames_line


def _end_of_lines(text: str, pos: int, count: int) -> int | None:
    """Where the ``count``-th non-blank line from ``pos`` ends (None: the text has fewer)."""
    while count > 0 and pos < len(text):
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        count -= bool(text[pos:end].strip())
        pos = end + 1
    return pos if count == 0 else None


def _motion_values(
    block: str, first_line: int, frames: int, columns: int, path: str, frames_line: int
) -> np.ndarray:
    """The (frames, columns) values: numpy's C parser on the whole block; any problem is
    then located line by line, so the message names the line."""
    problem = None
    if block.strip():
        try:
            values = np.loadtxt(io.StringIO(block), dtype=np.float64, comments=None, ndmin=2)
            if values.shape == (frames, columns) and np.isfinite(values).all():
                return values
        except ValueError as err:
            problem = str(err)
    _locate_bad_value(block, first_line, frames, columns, path, frames_line)
    problem = " ".join((problem or "numpy refused them").split())
    raise _fail(path, first_line, f"unreadable motion values ({problem})")


def _locate_bad_value(
    block: str, first_line: int, frames: int, columns: int, path: str, frames_line: int
) -> None:
    """Raise the error for the first bad frame line of the block."""
    frame, last = 0, first_line - 1
    for line, raw in enumerate(block.split("\n"), start=first_line):
        tokens = raw.split()
        if not tokens:
            continue
        last = line
        if frame == frames:
            raise _fail(
                path, line, f"more frame lines than 'Frames: {frames}' (line {frames_line}) says"
            )
        frame += 1
        if len(tokens) != columns:
            raise _fail(
                path,
                line,
                f"frame {frame} has {len(tokens)} values, the CHANNELS add up to {columns}",
            )
        for token in tokens:
            if token.lower().lstrip("+-") in _NOT_FINITE:
                raise _fail(path, line, f"frame {frame}: NaN or infinite value {_show(token)}")
            _number(token, path, line, f"frame {frame}")
    if frame < frames:
        raise _fail(
            path,
            last,
            f"truncated: 'Frames: {frames}' (line {frames_line}), "
            f"but the file ends after {frame} frames",
        )
