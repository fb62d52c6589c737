import math

import roma
import torch

from posegpt.body import (
    axis_angle_to_matrix,
    canonicalize,
    canonicalize_joints,
    forward_kinematics_matrix,
    heading_angle,
    joints_heading,
    matrix_to_axis_angle,
    mirror,
    mirror_joints,
    resample,
    resample_joints,
    root_to_origin,
    rotate_global,
    rotate_joints,
    smpl_skeleton,
    yaw_matrix,
    zup_to_yup,
)


def random_motion(frames=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    aa = 0.4 * torch.randn(frames, 24, 3, generator=g, dtype=torch.float64)
    trans = torch.randn(frames, 3, generator=g, dtype=torch.float64)
    return aa, trans


def test_rotate_global_rotates_the_joints_about_the_origin():
    aa, trans = random_motion()
    rotmat = axis_angle_to_matrix(aa)
    g = roma.random_rotmat(dtype=torch.float64)
    new_rot, new_trans = rotate_global(rotmat, trans, g)
    expected = forward_kinematics_matrix(rotmat, trans) @ g.T
    assert torch.allclose(forward_kinematics_matrix(new_rot, new_trans), expected, atol=1e-9)


def test_canonicalize_faces_plus_z_above_origin_and_keeps_height():
    aa, trans = random_motion()
    rotmat = axis_angle_to_matrix(aa)
    new_rot, new_trans = canonicalize(rotmat, trans)
    joints = forward_kinematics_matrix(new_rot, new_trans)
    old = forward_kinematics_matrix(rotmat, trans)
    assert abs(float(heading_angle(new_rot[0, 0]))) < 1e-9
    assert torch.allclose(joints[0, 0, [0, 2]], torch.zeros(2, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(joints[..., 1], old[..., 1], atol=1e-9)  # yaw + horizontal shift only
    assert torch.allclose(torch.cdist(joints[3], joints[3]), torch.cdist(old[3], old[3]), atol=1e-9)


def test_heading_angle_of_a_yaw():
    for angle in (-2.0, 0.3, 1.2):
        assert math.isclose(
            float(heading_angle(yaw_matrix(torch.tensor(angle, dtype=torch.float64)))),
            angle,
            abs_tol=1e-9,
        )


def test_zup_to_yup_maps_z_to_y():
    rest_up = torch.eye(3, dtype=torch.float64).repeat(1, 24, 1, 1)
    # a body lying along +z in a z-up world stands along +y after the conversion
    lying = roma.rotvec_to_rotmat(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64))
    rest_up[:, 0] = lying
    rot, trans = zup_to_yup(rest_up, torch.zeros(1, 3, dtype=torch.float64))
    joints = forward_kinematics_matrix(rot, trans)
    sk = smpl_skeleton()
    assert joints[0, sk.index("head"), 1] > joints[0, 0, 1] + 0.4


def test_root_to_origin():
    joints = torch.randn(2, 5, 24, 3)
    moved = root_to_origin(joints)
    assert torch.allclose(moved[:, 0, 0], torch.zeros(2, 3))
    # float rounding of (joints - root) - joints is ~1e-7: compare with an absolute tolerance
    assert torch.allclose(moved - joints, (moved - joints)[:, :1, :1].expand_as(joints), atol=1e-6)


def test_mirror_reflects_joints_and_is_an_involution():
    aa, trans = random_motion()
    maa, mtrans = mirror(aa, trans)
    back_aa, back_trans = mirror(maa, mtrans)
    assert torch.allclose(axis_angle_to_matrix(back_aa), axis_angle_to_matrix(aa), atol=1e-9)
    assert torch.allclose(back_trans, trans, atol=1e-12)
    sk = smpl_skeleton()
    joints = forward_kinematics_matrix(axis_angle_to_matrix(aa), trans)
    mjoints = forward_kinematics_matrix(axis_angle_to_matrix(maa), mtrans)
    reflected = joints[:, sk.mirror_permutation()] * torch.tensor(
        [-1.0, 1.0, 1.0], dtype=torch.float64
    )
    # the SMPL rest skeleton is symmetric to about a centimetre
    assert (mjoints - reflected).norm(dim=-1).max() < 0.03


def test_resample_same_rate_is_identity_and_double_rate_interpolates():
    aa, trans = random_motion(frames=5)
    same_aa, same_trans = resample(aa, trans, 30, 30)
    assert same_aa is aa and same_trans is trans
    up_aa, up_trans = resample(aa, trans, 10, 20)
    assert up_aa.shape == (9, 24, 3) and up_trans.shape == (9, 3)
    assert torch.allclose(axis_angle_to_matrix(up_aa[::2]), axis_angle_to_matrix(aa), atol=1e-9)
    assert torch.allclose(up_trans[1], (trans[0] + trans[1]) / 2)
    mid = roma.rotvec_slerp(aa[0], aa[1], torch.tensor([0.5], dtype=torch.float64))[0]
    assert torch.allclose(axis_angle_to_matrix(up_aa[1]), axis_angle_to_matrix(mid), atol=1e-9)
    down_aa, _ = resample(aa, trans, 120, 30)
    assert down_aa.shape[0] == 2
    assert torch.allclose(axis_angle_to_matrix(down_aa[1]), axis_angle_to_matrix(aa[4]), atol=1e-9)
    assert torch.allclose(
        matrix_to_axis_angle(axis_angle_to_matrix(down_aa[0])),
        matrix_to_axis_angle(axis_angle_to_matrix(aa[0])),
    )


def fk(aa, trans):
    return forward_kinematics_matrix(axis_angle_to_matrix(aa), trans)


def test_joints_heading_follows_the_root_yaw():
    rest = torch.zeros(1, 24, 3, dtype=torch.float64)
    for angle in (0.0, 0.7, -2.0, 3.0):
        aa = rest.clone()
        aa[0, 0] = torch.tensor([0.0, angle, 0.0])
        joints = fk(aa, torch.zeros(1, 3, dtype=torch.float64))[0]
        got = float(joints_heading(joints))
        assert abs(math.remainder(got - angle, 2 * math.pi)) < 0.02  # the rest pose is ~symmetric


def test_canonicalize_joints_matches_canonicalize_on_rotations():
    aa, trans = random_motion(seed=3)
    aa[:, 1:] *= 0.1  # near-rest limbs and an upright root: hips and shoulders give its heading
    aa[:, 0, [0, 2]] *= 0.1
    rotmat, ctrans = canonicalize(axis_angle_to_matrix(aa), trans)
    expected = forward_kinematics_matrix(rotmat, ctrans)
    joints = canonicalize_joints(fk(aa, trans))
    assert abs(float(joints_heading(joints[0]))) < 1e-6
    assert joints[0, 0, [0, 2]].abs().max() < 1e-9
    assert (joints - expected).norm(dim=-1).max() < 0.03


def test_rotate_mirror_and_resample_joints():
    aa, trans = random_motion(seed=4)
    joints = fk(aa, trans)
    yaw = yaw_matrix(torch.tensor(0.4, dtype=torch.float64))
    rotated = forward_kinematics_matrix(*rotate_global(axis_angle_to_matrix(aa), trans, yaw))
    assert torch.allclose(rotate_joints(joints, yaw), rotated, atol=1e-9)
    mirrored = fk(*mirror(aa, trans))
    assert (mirror_joints(joints) - mirrored).norm(dim=-1).max() < 0.03
    assert torch.allclose(mirror_joints(mirror_joints(joints)), joints)
    doubled = resample_joints(joints, 10.0, 20.0)
    assert doubled.shape[0] == 2 * joints.shape[0] - 1
    assert torch.allclose(doubled[::2], joints) and torch.allclose(
        doubled[1], (joints[0] + joints[1]) / 2
    )
    assert resample_joints(joints, 20.0, 20.0) is joints
