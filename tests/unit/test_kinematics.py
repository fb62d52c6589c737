import math

import pytest
import roma
import torch

from posegpt.body import (
    forward_kinematics,
    forward_kinematics_matrix,
    matrix_to_rot6d,
    smpl_skeleton,
)
from posegpt.body.skeleton import Skeleton


def identity6d(*shape):
    return matrix_to_rot6d(torch.eye(3).expand(*shape, 3, 3))


def test_rest_pose_gives_smpl_neutral_rest_joints():
    joints = forward_kinematics(identity6d(24), torch.zeros(3))
    assert torch.allclose(joints[0], torch.tensor([-0.0018, -0.2233, 0.0282]), atol=1e-6)
    assert torch.allclose(joints, smpl_skeleton().rest_joints(), atol=1e-6)
    # left is +x, head above pelvis, feet at the bottom
    sk = smpl_skeleton()
    assert joints[sk.index("left_wrist"), 0] > 0.6 > -0.6 > joints[sk.index("right_wrist"), 0]
    assert joints[sk.index("head"), 1] > joints[0, 1] > joints[sk.index("left_foot"), 1]


def test_skeleton_asset_names_parents_and_provenance():
    sk = smpl_skeleton()
    assert sk.num_joints == 24 and sk.joint_names[0] == "pelvis" and sk.parents[0] == -1
    assert all(p < j for j, p in enumerate(sk.parents))
    assert "PHC" in sk.provenance
    perm = sk.mirror_permutation()
    assert perm[sk.index("left_hip")] == sk.index("right_hip") and perm[0] == 0
    with pytest.raises(KeyError, match="left_tail"):
        sk.index("left_tail")


def test_hand_computed_two_joint_chain():
    sk = Skeleton(
        ("root", "tip"), (-1, 0), torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), "test"
    )
    rot = torch.stack([roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, math.pi / 2])), torch.eye(3)])
    joints = forward_kinematics_matrix(rot, torch.tensor([0.0, 0.0, 1.0]), sk)
    # root rotates about its own rest position: it only moves by trans
    assert torch.allclose(joints[0], torch.tensor([1.0, 0.0, 1.0]), atol=1e-6)
    # Rz(90) maps the child offset (0, 1, 0) to (-1, 0, 0)
    assert torch.allclose(joints[1], torch.tensor([0.0, 0.0, 1.0]), atol=1e-6)
    # a local rotation of the child moves nothing below it (it has no children)
    rot2 = rot.clone()
    rot2[1] = roma.rotvec_to_rotmat(torch.tensor([1.0, 0.5, 0.0]))
    assert torch.allclose(
        forward_kinematics_matrix(rot2, torch.tensor([0.0, 0.0, 1.0]), sk), joints
    )


def test_child_rotation_composes_along_the_chain():
    sk = smpl_skeleton()
    rot = torch.eye(3).repeat(24, 1, 1)
    rot[sk.index("left_shoulder")] = roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, math.pi / 2]))
    joints = forward_kinematics_matrix(rot, torch.zeros(3))
    rest = sk.rest_joints()
    shoulder = sk.index("left_shoulder")
    # the arm now points up: elbow straight above the shoulder
    up = joints[sk.index("left_elbow")] - joints[shoulder]
    assert up[1] > 0.25 and abs(up[0]) < 0.02
    assert torch.allclose(joints[: shoulder + 1], rest[: shoulder + 1], atol=1e-6)


def test_batched_shapes_and_translation():
    six = identity6d(2, 5, 24)
    trans = torch.randn(2, 5, 3)
    joints = forward_kinematics(six, trans)
    assert joints.shape == (2, 5, 24, 3)
    assert torch.allclose(
        joints - trans[..., None, :], smpl_skeleton().rest_joints().expand(2, 5, 24, 3), atol=1e-6
    )


def test_gradients_reach_rotations_and_translation():
    torch.manual_seed(0)
    six = (identity6d(3, 24) + 0.1 * torch.randn(3, 24, 6)).double().requires_grad_()
    trans = torch.randn(3, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda a, b: forward_kinematics(a, b), (six, trans), eps=1e-6, atol=1e-5
    )
    forward_kinematics(six, trans).square().sum().backward()
    assert six.grad.abs().sum() > 0 and trans.grad.abs().sum() > 0


def test_shape_errors_name_the_problem():
    with pytest.raises(ValueError, match="24, 3, 3"):
        forward_kinematics(torch.zeros(5, 23, 6), torch.zeros(5, 3))
    with pytest.raises(ValueError, match="trans"):
        forward_kinematics(identity6d(5, 24), torch.zeros(4, 3))


def test_the_cached_skeleton_made_under_inference_mode_still_serves_training():
    from posegpt.body import skeleton as skeleton_module

    skeleton_module.smpl_skeleton.cache_clear()
    with torch.inference_mode():
        skeleton_module.smpl_skeleton()  # the first call, from a sampler say
    rotmat = torch.eye(3).repeat(1, 24, 1, 1).requires_grad_()
    forward_kinematics_matrix(rotmat, torch.zeros(1, 3)).sum().backward()
    assert rotmat.grad is not None
