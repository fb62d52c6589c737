"""BVH export, checked by parsing the file back and running a plain forward kinematics."""

import math

import pytest
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix, smpl_skeleton
from posegpt.export.bvh import depth_first, write_bvh


def axis_rotation(axis: str, degrees: torch.Tensor) -> torch.Tensor:
    a = torch.deg2rad(degrees.double())
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    rows = {
        "X": [[o, z, z], [z, c, -s], [z, s, c]],
        "Y": [[c, z, s], [z, o, z], [-s, z, c]],
        "Z": [[c, -s, z], [s, c, z], [z, z, o]],
    }[axis]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def parse_bvh(text: str) -> dict:
    """A small independent BVH reader: joints with parents, offsets, channels; frames."""
    tokens = text.split()
    assert tokens[0] == "HIERARCHY"
    pos, joints, stack = 1, [], []
    while tokens[pos] != "MOTION":
        tok = tokens[pos]
        if tok in ("ROOT", "JOINT"):
            joints.append({"name": tokens[pos + 1], "parent": stack[-1] if stack else -1})
            pos += 2
        elif tok == "End":
            joints.append({"name": "end", "parent": stack[-1], "end": True})
            pos += 2
        elif tok == "{":
            stack.append(len(joints) - 1)
            pos += 1
        elif tok == "}":
            stack.pop()
            pos += 1
        elif tok == "OFFSET":
            joints[stack[-1]]["offset"] = [float(x) for x in tokens[pos + 1 : pos + 4]]
            pos += 4
        elif tok == "CHANNELS":
            n = int(tokens[pos + 1])
            joints[stack[-1]]["channels"] = tokens[pos + 2 : pos + 2 + n]
            pos += 2 + n
        else:
            raise AssertionError(f"unexpected token {tok!r}")
    frames = int(tokens[pos + 2])
    frame_time = float(tokens[pos + 5])
    values = torch.tensor([float(x) for x in tokens[pos + 6 :]], dtype=torch.float64)
    return {"joints": joints, "frames": frames, "frame_time": frame_time, "values": values}


def fk_from_bvh(bvh: dict) -> dict[str, torch.Tensor]:
    """World positions (T, 3) of every named joint, composing channels as the BVH spec does."""
    joints = [j for j in bvh["joints"] if not j.get("end")]
    values = bvh["values"].view(bvh["frames"], -1)
    col, world_rot, world_pos = 0, {}, {}
    for i, joint in enumerate(bvh["joints"]):
        if joint.get("end"):
            continue
        rot = torch.eye(3, dtype=torch.float64).expand(bvh["frames"], 3, 3)
        offset = torch.tensor(joint["offset"], dtype=torch.float64)
        pos = offset.expand(bvh["frames"], 3)
        for channel in joint["channels"]:
            v = values[:, col]
            col += 1
            if channel.endswith("position"):
                pos = (
                    pos
                    + torch.nn.functional.one_hot(torch.tensor("XYZ".index(channel[0])), 3)
                    * v[:, None]
                )
            else:
                rot = rot @ axis_rotation(channel[0], v)
        p = joint["parent"]
        if p < 0:
            world_rot[i], world_pos[i] = rot, pos
        else:
            world_pos[i] = world_pos[p] + (world_rot[p] @ offset)
            world_rot[i] = world_rot[p] @ rot
    assert col == values.shape[1] and len(joints) == 24
    return {bvh["joints"][i]["name"]: world_pos[i] for i in world_pos}


def test_bvh_parses_back_to_the_same_joints(tmp_path):
    torch.manual_seed(0)
    frames = 5
    aa = 0.8 * torch.randn(frames, 24, 3)
    aa[0, 3] = torch.tensor([math.pi / 2, 0.0, 0.0])  # x = 90 degrees: ZXY's gimbal lock
    rotmat = axis_angle_to_matrix(aa)
    trans = torch.randn(frames, 3)
    path = write_bvh(tmp_path / "m.bvh", rotmat, trans, fps=30.0)
    bvh = parse_bvh(path.read_text())
    skeleton = smpl_skeleton()
    assert [j["name"] for j in bvh["joints"] if not j.get("end")] == [
        skeleton.joint_names[i] for i in depth_first(skeleton)
    ]
    assert sum(1 for j in bvh["joints"] if j.get("end")) == 5  # head, hands, feet
    assert bvh["frames"] == frames and bvh["frame_time"] == pytest.approx(1 / 30)
    assert bvh["joints"][0]["channels"][:3] == ["Xposition", "Yposition", "Zposition"]
    positions = fk_from_bvh(bvh)
    expected = forward_kinematics_matrix(rotmat.double(), trans.double(), skeleton)
    for j, name in enumerate(skeleton.joint_names):
        torch.testing.assert_close(positions[name], expected[:, j], atol=2e-5, rtol=0)


def test_bvh_scale_and_bad_shapes(tmp_path):
    rotmat = torch.eye(3).expand(2, 24, 3, 3)
    path = write_bvh(tmp_path / "cm.bvh", rotmat, torch.zeros(2, 3), fps=20.0, scale=100.0)
    bvh = parse_bvh(path.read_text())
    left_hip = next(j for j in bvh["joints"] if j["name"] == "left_hip")
    assert left_hip["offset"] == pytest.approx((smpl_skeleton().offsets[1] * 100).tolist())
    with pytest.raises(ValueError, match="expected rotations"):
        write_bvh(tmp_path / "bad.bvh", rotmat[:, :23], torch.zeros(2, 3), fps=20.0)
