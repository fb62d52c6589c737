import math

import roma
import torch

from posegpt.body import rotations as R


def test_axis_angle_matrix_round_trip():
    torch.manual_seed(0)
    aa = roma.random_rotvec(100, dtype=torch.float64)
    back = R.matrix_to_axis_angle(R.axis_angle_to_matrix(aa))
    assert torch.allclose(back, aa, atol=1e-9)


def test_rot6d_layout_is_first_two_columns_row_major():
    rot = roma.random_rotmat(10, dtype=torch.float64)
    six = R.matrix_to_rot6d(rot)
    expected = torch.stack(
        [rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 1]], -1
    )
    assert torch.equal(six, expected)
    assert torch.allclose(roma.special_gramschmidt(six.reshape(10, 3, 2)), rot, atol=1e-12)


def test_rot6d_round_trip_and_any_6d_gives_a_rotation():
    rot = roma.random_rotmat((4, 24), dtype=torch.float64)
    assert torch.allclose(R.rot6d_to_matrix(R.matrix_to_rot6d(rot)), rot, atol=1e-12)
    aa = roma.random_rotvec(50, dtype=torch.float64)
    assert torch.allclose(R.rot6d_to_axis_angle(R.axis_angle_to_rot6d(aa)), aa, atol=1e-9)
    six = torch.randn(50, 6, dtype=torch.float64, requires_grad=True)
    noisy = R.rot6d_to_matrix(six)
    assert roma.is_rotation_matrix(noisy, epsilon=1e-9)
    # the same map as roma's Gram-Schmidt, values and gradients
    theirs = roma.special_gramschmidt(six.reshape(50, 3, 2))
    torch.testing.assert_close(noisy, theirs, atol=1e-12, rtol=0)
    g = torch.randn(50, 3, 3, dtype=torch.float64)
    (ours_grad,) = torch.autograd.grad(noisy, six, g)
    (theirs_grad,) = torch.autograd.grad(theirs, six, g)
    torch.testing.assert_close(ours_grad, theirs_grad, atol=1e-10, rtol=0)


def test_quat_round_trip():
    aa = roma.random_rotvec(20, dtype=torch.float64)
    assert torch.allclose(R.quat_to_axis_angle(R.axis_angle_to_quat(aa)), aa, atol=1e-9)


def test_slerp_matches_roma_and_endpoints():
    q0, q1 = roma.random_unitquat(2, dtype=torch.float64)
    steps = torch.linspace(0, 1, 7, dtype=torch.float64)
    ours = R.quat_slerp(q0.expand(7, 4), q1.expand(7, 4), steps)
    ref = roma.unitquat_slerp(q0, q1, steps)
    same = torch.minimum((ours - ref).abs().amax(-1), (ours + ref).abs().amax(-1))
    assert same.max() < 1e-9
    assert torch.allclose(ours[0], q0, atol=1e-12) or torch.allclose(ours[0], -q0, atol=1e-12)


def test_slerp_of_identical_quaternions_is_stable():
    q = roma.random_unitquat(3, dtype=torch.float64)
    out = R.quat_slerp(q, q, torch.full((3,), 0.3, dtype=torch.float64))
    assert torch.allclose(out, q, atol=1e-12)


def test_yaw_matrix_turns_forward_axis():
    rot = R.yaw_matrix(torch.tensor(math.pi / 2, dtype=torch.float64))
    assert torch.allclose(
        rot @ torch.tensor([0.0, 0, 1], dtype=torch.float64),
        torch.tensor([1.0, 0, 0], dtype=torch.float64),
        atol=1e-12,
    )
    assert roma.is_rotation_matrix(rot, epsilon=1e-12)
