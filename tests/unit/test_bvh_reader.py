"""The BVH reader: forward kinematics against independent computations (scipy, SMPL FK,
the bvhio parser), the real Bandai-Namco clips, and one clear error per malformed input."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from posegpt.body import forward_kinematics_matrix, smpl_skeleton
from posegpt.data.bvh import MAX_JOINTS, BvhError, BvhMotion, parse_bvh, read_bvh
from posegpt.errors import BadInputError
from posegpt.export.bvh import write_bvh

# Root: XYZ position + YXZ rotation; Spine: ZYX; Neck: no channels, an End Site; "Leg L"
# (a name with a space): a single rotation channel. 6 + 3 + 0 + 1 = 10 columns.
RIG = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Neck
    {
      OFFSET 0.5 5 0
      CHANNELS 0
      End Site
      {
        OFFSET 0 3 0
      }
    }
  }
  JOINT Leg L
  {
    OFFSET 3 -2 1
    CHANNELS 1 Xrotation
  }
}
MOTION
Frames: 3
Frame Time: 0.04
1 90 -2 30 -45 10 20 5 -60 15
0 91 -2.5 -170 80 45 -90 30 10 -120
-3.5 89 4 0 0 0 0 0 0 0
"""
COLUMNS = 10


def write(tmp_path: Path, content: str | bytes, name: str = "clip.bvh") -> Path:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, newline="")
    return path


def rig_values() -> np.ndarray:
    frames = RIG.split("Frame Time: 0.04\n")[1].strip().splitlines()
    return np.array([[float(v) for v in line.split()] for line in frames])


def test_forward_kinematics_matches_scipy_rotations_on_a_mixed_rig():
    motion = parse_bvh(RIG)
    assert motion.joint_names == ("Hips", "Spine", "Neck", "Leg L")
    assert motion.parents == (-1, 0, 1, 0)
    assert motion.channels[2] == () and motion.channels[3] == ("Xrotation",)
    assert list(motion.end_sites) == [2]
    np.testing.assert_array_equal(motion.end_sites[2], [0, 3, 0])
    assert motion.num_frames == 3 and motion.fps == pytest.approx(25.0)
    world_rot, world_pos = motion.world_transforms()
    for t, v in enumerate(rig_values()):
        # scipy: upper-case axes are intrinsic, "YXZ" is Ry @ Rx @ Rz.
        r_hips = Rotation.from_euler("YXZ", v[3:6], degrees=True).as_matrix()
        r_spine = Rotation.from_euler("ZYX", v[6:9], degrees=True).as_matrix()
        r_leg = Rotation.from_euler("X", v[9], degrees=True).as_matrix()
        hips = v[0:3]
        spine = hips + r_hips @ [0, 10, 0]
        neck = spine + r_hips @ r_spine @ [0.5, 5, 0]
        leg = hips + r_hips @ [3, -2, 1]
        np.testing.assert_allclose(world_pos[t], [hips, spine, neck, leg], atol=1e-9)
        expected_rot = [r_hips, r_hips @ r_spine, r_hips @ r_spine, r_hips @ r_leg]
        np.testing.assert_allclose(world_rot[t], expected_rot, atol=1e-12)


def test_the_transforms_of_some_joints_are_those_of_all_joints():
    motion = parse_bvh(RIG)
    world_rot, world_pos = motion.world_transforms()
    local_rot, local_trans = motion.local_transforms()
    for joints in ([3], [2, 0], [1, 3, 2]):  # a leaf, a joint and the root, any order
        rot, pos = motion.world_transforms(joints)
        np.testing.assert_allclose(rot, world_rot[:, joints], atol=1e-12)
        np.testing.assert_allclose(pos, world_pos[:, joints], atol=1e-12)
        rot, trans = motion.local_transforms(joints)
        np.testing.assert_allclose(rot, local_rot[:, joints], atol=1e-12)
        np.testing.assert_allclose(trans, local_trans[:, joints], atol=1e-12)


def test_a_capped_reading_keeps_the_first_frames_and_leaves_the_rest_unread():
    frame_times = []

    def two(frame_time: float) -> int:
        frame_times.append(frame_time)
        return 2

    capped = parse_bvh(RIG.replace("-3.5 89 4", "not a number 89 4"), "clip.bvh", two)
    assert frame_times == [0.04] and capped.num_frames == 2
    np.testing.assert_array_equal(capped.values, rig_values()[:2])
    assert parse_bvh(RIG, "clip.bvh", lambda _: 5).num_frames == 3  # fewer: all of them
    with pytest.raises(BvhError, match="truncated: 'Frames: 4'"):
        parse_bvh(RIG.replace("Frames: 3", "Frames: 4"), "clip.bvh", lambda _: 5)
    with pytest.raises(BvhError, match="frame 1 has 3 values"):
        parse_bvh(RIG.replace("1 90 -2 30", "1 90 -2\n30"), "clip.bvh", two)


def test_position_channels_replace_only_the_offset_component_they_name():
    text = RIG.replace(
        "OFFSET 3 -2 1\n    CHANNELS 1 Xrotation",
        "OFFSET 3 -2 1\n    CHANNELS 2 Yposition Xrotation",
    ).replace("Frames: 3", "Frames: 1")
    text = text.split("Frame Time: 0.04\n")[0] + "Frame Time: 0.04\n0 0 0 0 0 0 0 0 0 7 0\n"
    _, trans = parse_bvh(text).local_transforms()
    np.testing.assert_array_equal(trans[0, 3], [3, 7, 1])
    np.testing.assert_array_equal(trans[0, 1], [0, 10, 0])


def random_smpl_motion(frames: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed)
    rotvec = rng.normal(scale=0.6, size=(frames * 24, 3))
    rotmat = torch.from_numpy(Rotation.from_rotvec(rotvec).as_matrix()).view(frames, 24, 3, 3)
    trans = torch.from_numpy(rng.normal(scale=0.5, size=(frames, 3)))
    return rotmat, trans


def test_round_trip_through_our_writer_gives_the_smpl_joints(tmp_path):
    skeleton = smpl_skeleton()
    rotmat, trans = random_smpl_motion(12, seed=0)
    path = write_bvh(tmp_path / "smpl.bvh", rotmat, trans, fps=20, scale=100.0)
    motion = read_bvh(path)
    assert motion.num_joints == 24 and motion.fps == pytest.approx(20.0)
    _, world = motion.world_transforms()
    order = [motion.index(name) for name in skeleton.joint_names]
    expected = forward_kinematics_matrix(rotmat, trans, skeleton).numpy()
    np.testing.assert_allclose(world[:, order] / 100.0, expected, atol=1e-4)


def bvhio_world_positions(path: Path, frames: list[int]) -> np.ndarray:
    """(len(frames), J, 3) world joint positions by the bvhio parser, in file order."""
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(path))
    joints = [joint for joint, _, _ in root.layout()]
    out = []
    for frame in frames:
        root.loadPose(frame)
        out.append([list(joint.PositionWorld) for joint in joints])
    return np.array(out)


def test_bvhio_agrees_on_our_writers_file(tmp_path):
    pytest.importorskip("bvhio")
    rotmat, trans = random_smpl_motion(6, seed=1)
    path = write_bvh(tmp_path / "smpl.bvh", rotmat, trans, fps=30, scale=100.0)
    _, world = read_bvh(path).world_transforms()
    np.testing.assert_allclose(bvhio_world_positions(path, list(range(6))), world, atol=2e-3)


@pytest.fixture(scope="module")
def bandai_clips(shared_data: Path) -> list[Path]:
    folder = shared_data / "bandai_namco_2" / "data"
    if not folder.is_dir():
        pytest.skip("../shared/data/bandai_namco_2 is absent (only developers' checkouts have it)")
    return sorted(folder.glob("*.bvh"))


def test_shared_bandai_clips_parse_with_plausible_positions(bandai_clips):
    assert len(bandai_clips) == 30
    for path in bandai_clips:
        motion = read_bvh(path)
        assert motion.num_joints == 22 and motion.joint_names[:2] == ("joint_Root", "Hips")
        assert motion.fps == pytest.approx(30.0, abs=1e-3)
        _, world = motion.world_transforms()
        hips = world[:, motion.index("Hips"), 1]
        toes = world[:, [motion.index("Toes_L"), motion.index("Toes_R")], 1]
        head = world[:, motion.index("Head"), 1]
        assert hips.min() > 70 and hips.max() < 100, path.name  # centimetres, y up
        assert -2 < toes.min() < 10, path.name  # a foot on the floor
        assert (head > hips).all(), path.name


def test_bvhio_agrees_on_a_bandai_clip(bandai_clips):
    pytest.importorskip("bvhio")
    motion = read_bvh(bandai_clips[0])
    frames = list(range(0, motion.num_frames, 7))
    _, world = motion.world_transforms()
    np.testing.assert_allclose(
        bvhio_world_positions(bandai_clips[0], frames), world[frames], atol=1e-3
    )


def same_motion(a: BvhMotion, b: BvhMotion) -> None:
    assert (a.joint_names, a.parents, a.channels, a.frame_time) == (
        b.joint_names,
        b.parents,
        b.channels,
        b.frame_time,
    )
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.values, b.values)
    assert a.end_sites.keys() == b.end_sites.keys()


@pytest.mark.parametrize(
    "variant",
    [
        lambda t: t.replace("\n", "\r\n"),
        lambda t: t.replace("\n", "\r"),
        lambda t: t.replace("  ", "\t"),
        lambda t: re.sub(r"(?<=\d) ", " \t ", t),
        lambda t: t.rstrip("\n"),
        lambda t: "\ufeff" + t.replace("\n", "\n\n"),
        lambda t: t.replace("Xrotation\n", "Xrotation \n").replace("Zrotation\n", "Zrotation  \n"),
        lambda t: t.replace("Site\n      {", "Site {").replace("ROOT Hips\n{", "ROOT Hips {"),
        lambda t: t.replace(" 90 ", " 9.0e1 ").replace(" 5 ", " 5E+00 ").replace(" 15\n", " 15e0\n"),
    ],
    ids=["crlf", "cr", "tabs", "mixed-space", "no-final-newline", "bom-blank-lines",
         "trailing-space", "brace-same-line", "scientific"],
)  # fmt: skip
def test_layout_variants_parse_identically(tmp_path, variant):
    same_motion(read_bvh(write(tmp_path, variant(RIG))), parse_bvh(RIG))


def test_odd_joint_names_are_kept(tmp_path):
    text = RIG.replace("JOINT Spine", "JOINT mixamorig:Spine.001 (ü)")
    assert read_bvh(write(tmp_path, text)).joint_names[1] == "mixamorig:Spine.001 (ü)"


def deep_chain(joints: int) -> str:
    lines = [
        "HIERARCHY",
        "ROOT j0",
        "{",
        "OFFSET 0 0 0",
        "CHANNELS 3 Xposition Yposition Zposition",
    ]
    for j in range(1, joints):
        lines += [f"JOINT j{j}", "{", "OFFSET 0 1 0", "CHANNELS 0"]
    lines += ["}"] * joints + ["MOTION", "Frames: 1", "Frame Time: 0.1", "0 0 0"]
    return "\n".join(lines) + "\n"


def test_a_deep_chain_parses_without_recursion():
    motion = parse_bvh(deep_chain(MAX_JOINTS))
    assert motion.num_joints == MAX_JOINTS
    assert motion.world_transforms()[1][0, -1, 1] == MAX_JOINTS - 1


def frames_replaced(lines: str, count: int | None = None) -> str:
    """RIG with other frame lines (and ``Frames:`` set to ``count``)."""
    head = RIG.split("Frames: 3\n")[0]
    return f"{head}Frames: {count}\nFrame Time: 0.04\n{lines}"


ROW = "1 2 3 4 5 6 7 8 9 10\n"
# (id, file content, where the error is: a string that starts on that line, "$" for the
# last line, or the line number; a word of the message).
BAD = [
    ("truncated", frames_replaced(ROW * 2, 3), "$", "truncated"),
    ("extra-frame", frames_replaced(ROW * 3 + "3 3 3 3 3 3 3 3 3 3\n", 3), "3 3 3", "more frame"),
    ("short-frame", frames_replaced(ROW + "1 2 3 4 5 6 7 8 9\n" + ROW, 3), "7 8 9\n", "9 values"),
    ("long-frame", frames_replaced(ROW + "1 2 3 4 5 6 7 8 9 10 11\n" + ROW, 3), "11", "11 values"),
    ("nan", frames_replaced(ROW + "1 2 NaN 4 5 6 7 8 9 10\n" + ROW, 3), "NaN", "NaN"),
    ("inf", frames_replaced(ROW * 2 + "1 2 3 -inf 5 6 7 8 9 10\n", 3), "-inf", "infinite"),
    ("overflow", frames_replaced(ROW + "1 2 3 4 5 6 7 8 9 1e999\n" + ROW, 3), "1e999", "range"),
    ("non-numeric", frames_replaced(ROW + "1 2 3 4 five 6 7 8 9 10\n" + ROW, 3), "five", "number"),
    ("two-dots", frames_replaced(ROW + "1 2 3 4 5 6 7 8 1.2.3 10\n" + ROW, 3), "1.2.3", "number"),
    ("comma", frames_replaced(ROW + "1 2 3 4 5 6 7 8,9 10\n" + ROW, 3), "8,9", "9 values"),
    ("unknown-channel", RIG.replace("1 Xrotation", "1 Wrotation"), "Wrot", "unknown"),
    ("channel-count", RIG.replace("CHANNELS 3 Zrot", "CHANNELS 4 Zrot"), "CHANNELS 4", "says 4"),
    ("channel-twice", RIG.replace("1 Xrotation", "2 Xrotation Xrotation"), "2 Xrot", "twice"),
    ("zero-frames", frames_replaced("", 0), "Frames: 0", "zero frames"),
    ("no-frame-count", RIG.replace("Frames: 3", "Frames: many"), "many", "Frames"),
    ("absurd-frames", frames_replaced(ROW, 10**12), "Frames: 1000000000000", "absurd"),
    ("frame-time-zero", RIG.replace("Time: 0.04", "Time: 0"), "Time: 0", "absurd"),
    ("frame-time-negative", RIG.replace("Time: 0.04", "Time: -0.04"), "Time: -", "absurd"),
    ("frame-time-slow", RIG.replace("Time: 0.04", "Time: 2.5"), "Time: 2.5", "absurd"),
    ("frame-time-tiny", RIG.replace("Time: 0.04", "Time: 1e-9"), "Time: 1e-9", "absurd"),
    ("frame-time-nan", RIG.replace("Time: 0.04", "Time: nan"), "Time: nan", "finite"),
    ("frame-time-inf", RIG.replace("Time: 0.04", "Time: inf"), "Time: inf", "finite"),
    ("no-hierarchy", RIG.replace("HIERARCHY\n", ""), "ROOT", "HIERARCHY"),
    ("no-motion", RIG.split("MOTION")[0], "$", "MOTION"),
    ("missing-close", RIG.replace("  }\n  JOINT Leg", "  JOINT Leg"), "MOTION", "unbalanced"),
    ("extra-close", RIG.replace("}\nMOTION", "}\n}\nMOTION"), "}\nMOTION", "unbalanced"),
    ("eof-in-block", RIG.split("  JOINT Leg")[0], "$", "unbalanced"),
    ("missing-open", RIG.replace("JOINT Spine\n  {\n", "JOINT Spine\n"), "OFFSET 0 10", "'{'"),
    ("offset-short", RIG.replace("OFFSET 0 10 0", "OFFSET 0 10"), "OFFSET 0 10", "3 numbers"),
    ("offset-nan", RIG.replace("OFFSET 0 10 0", "OFFSET 0 nan 0"), "OFFSET 0 nan", "number"),
    ("duplicate-name", RIG.replace("JOINT Leg L", "JOINT Spine"), "Spine\n  {\n    OFFSET 3", "twice"),
    ("second-root", RIG.replace("}\nMOTION", "}\nROOT B\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nMOTION"),
     "ROOT B", "second ROOT"),
    ("too-many-joints", deep_chain(MAX_JOINTS + 1), f"JOINT j{MAX_JOINTS}\n", "joints"),
    ("binary", RIG.encode()[:40] + b"\0\x01\x02" + RIG.encode()[40:], "\0", "binary"),
    ("undecodable", b"HIERARCHY\nROOT H\xfcps" + RIG.encode()[19:], "ROOT", "UTF-8"),
    ("empty", "", 1, "empty"),
    ("blank", "  \n\n\t\n", 1, "empty"),
]  # fmt: skip


def expected_line(content: str | bytes, marker: str | int) -> int:
    """The line number a case's marker stands for (an int is the line itself)."""
    text = content.decode("latin-1") if isinstance(content, bytes) else content
    if isinstance(marker, int):
        return marker
    if marker == "$":
        return len(text.rstrip("\n").split("\n"))
    return text[: text.index(marker)].count("\n") + 1


def check_message(err: BvhError, path: Path, line: int, word: str) -> None:
    message = str(err)
    assert "\n" not in message
    assert message.startswith(f"{path}:{line}: "), message
    assert word in message, message


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_each_bad_input_is_one_line_naming_file_and_line(tmp_path, case):
    _, content, marker, word = case
    path = write(tmp_path, content, "bad clip.bvh")
    with pytest.raises(BvhError) as info:
        read_bvh(path)
    check_message(info.value, path, expected_line(content, marker), word)


def test_a_missing_file_or_a_folder_is_named_at_line_0(tmp_path):
    for path, word in [(tmp_path / "nope.bvh", "no such file"), (tmp_path, "not a regular file")]:
        with pytest.raises(BvhError) as info:
            read_bvh(path)
        check_message(info.value, path, 0, word)


def test_bvh_error_is_a_bad_input_error_the_cli_reports():
    assert issubclass(BvhError, BadInputError)
    with pytest.raises(BadInputError, match=r"^<string>:1: empty file$"):
        parse_bvh("")


def test_index_names_the_joint_and_lists_the_joints():
    motion = parse_bvh(RIG)
    assert motion.index("Leg L") == 3
    with pytest.raises(
        KeyError, match=re.escape("no joint 'Tail'; joints: Hips, Spine, Neck, Leg L")
    ):
        motion.index("Tail")
