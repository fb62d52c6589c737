"""Foot locking (posegpt.sampling.foot_lock): the rotations and the IK exactly, and on a
real walk whose feet were made to slide: pinned, with the rest of the body untouched."""

import torch

from posegpt.body import forward_kinematics_matrix, smpl_skeleton
from posegpt.body.kinematics import world_rotations
from posegpt.metrics.motion_quality import motion_quality
from posegpt.sampling.foot_lock import foot_lock, swing, two_bone_ik
from tests.motion_quality_helpers import real_walk_rotations

SKELETON = smpl_skeleton()
LEG = tuple(SKELETON.index(n) for n in ("left_hip", "left_knee", "left_ankle"))


def _sliding_walk() -> tuple[torch.Tensor, torch.Tensor]:
    """The real walk with its root swaying 6 cm at 2.5 Hz: planted feet slide."""
    rot, trans = real_walk_rotations()
    t = torch.arange(trans.shape[1], dtype=trans.dtype) / 30.0
    sway = 0.06 * torch.sin(2 * torch.pi * 2.5 * t)[None, :, None] * torch.tensor([1.0, 0.0, 0.6])
    return rot, trans + sway


def test_swing_takes_a_onto_b_and_is_a_rotation():
    g = torch.Generator().manual_seed(0)
    a, b = (
        torch.randn(50, 3, generator=g, dtype=torch.float64),
        torch.randn(50, 3, generator=g, dtype=torch.float64),
    )
    b[0] = -a[0]  # opposite directions
    r = swing(a, b)
    turned = (r @ a[..., None])[..., 0]
    torch.testing.assert_close(
        turned / turned.norm(dim=-1, keepdim=True), b / b.norm(dim=-1, keepdim=True)
    )
    torch.testing.assert_close(
        r @ r.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(50, 3, 3)
    )
    torch.testing.assert_close(torch.linalg.det(r), torch.ones(50, dtype=torch.float64))


def test_two_bone_ik_reaches_the_target_with_the_bones_and_the_foot_kept():
    rot, trans = real_walk_rotations()
    rot, trans = rot[0, :20].double(), trans[0, :20].double()
    joints = forward_kinematics_matrix(rot, trans)
    world = world_rotations(rot)
    target = joints[:, LEG[2]] + torch.tensor([0.05, 0.02, -0.04], dtype=torch.float64)
    solved = two_bone_ik(world, joints, LEG, target)
    parents = SKELETON.parents
    local = rot.clone()
    for j in LEG:
        local[:, j] = solved[:, parents[j]].transpose(-1, -2) @ solved[:, j]
    moved = forward_kinematics_matrix(local, trans)
    torch.testing.assert_close(moved[:, LEG[2]], target, atol=1e-6, rtol=0)
    torch.testing.assert_close(
        world_rotations(local)[:, LEG[2]], world[:, LEG[2]], atol=1e-6, rtol=0
    )


def test_locking_pins_sliding_feet_and_leaves_the_body_above_the_hips():
    rot, trans = _sliding_walk()
    mask = torch.ones(rot.shape[:2], dtype=torch.bool)
    before = motion_quality(forward_kinematics_matrix(rot, trans), mask, 30.0)
    locked, same_trans = foot_lock(rot, trans, 30.0)
    joints = forward_kinematics_matrix(locked, same_trans)
    after = motion_quality(joints, mask, 30.0)
    real = motion_quality(forward_kinematics_matrix(*real_walk_rotations()), mask, 30.0)
    assert before["skating_ratio"] > 2 * real["skating_ratio"]  # the sway made them skate
    assert after["skating_ratio"] <= real["skating_ratio"]
    assert after["foot_sliding_cm_s"] < 0.2 * before["foot_sliding_cm_s"]
    assert torch.equal(same_trans, trans)
    legs = {SKELETON.index(f"{s}_{j}") for s in ("left", "right") for j in ("hip", "knee", "ankle")}
    others = [j for j in range(24) if j not in legs]
    assert torch.equal(locked[:, :, others], rot[:, :, others])  # only the legs re-posed
    upper = [
        j
        for j in range(24)
        if "knee" not in SKELETON.joint_names[j]
        and "ankle" not in SKELETON.joint_names[j]
        and "foot" not in SKELETON.joint_names[j]
    ]
    torch.testing.assert_close(
        joints[:, :, upper], forward_kinematics_matrix(rot, trans)[:, :, upper]
    )
    eye = torch.eye(3, dtype=locked.dtype).expand_as(locked)
    torch.testing.assert_close(locked @ locked.transpose(-1, -2), eye, atol=1e-5, rtol=0)
    torch.testing.assert_close(
        torch.linalg.det(locked), torch.ones(locked.shape[:-2]), atol=1e-5, rtol=0
    )


def test_a_motion_off_the_floor_is_left_as_it_is():
    rot, trans = real_walk_rotations()
    lifted = trans + torch.tensor([0.0, 0.5, 0.0])
    locked, _ = foot_lock(rot, lifted, 30.0)
    assert torch.equal(locked, rot)


def test_fixed_first_frames_never_change_and_a_stretch_through_them_does_not_jump():
    """Observed frames a motion continues stay as given; a planted toe crossing the last
    of them stays where that frame left it (no pop at the seam)."""
    rot, trans = _sliding_walk()
    toes = [SKELETON.index("left_foot"), SKELETON.index("right_foot")]
    for fixed in (10, 25, 40):
        locked, _ = foot_lock(rot, trans, 30.0, fixed=fixed)
        assert torch.equal(locked[:, :fixed], rot[:, :fixed])
        joints = forward_kinematics_matrix(locked, trans)[0, :, toes]
        seam = (joints[fixed] - joints[fixed - 1]).norm(dim=-1).max()
        inside = (joints[1:] - joints[:-1]).norm(dim=-1).amax(-1).median()
        assert seam < 3 * inside + 0.01  # metres per frame at 30 fps
