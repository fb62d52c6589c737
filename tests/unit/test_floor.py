"""Every prepared clip stands on the floor (posegpt.data.clips.floored): the lowest joint
over the clip at y = 0, what the motion-quality measures read heights from."""

import numpy as np
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix
from posegpt.data.clips import Clip, floored


def _joints(clip: Clip) -> np.ndarray:
    rot = axis_angle_to_matrix(torch.from_numpy(clip.poses).view(-1, 24, 3))
    return forward_kinematics_matrix(rot, torch.from_numpy(clip.trans)).numpy()


def test_a_clip_captured_above_or_below_the_origin_is_put_on_the_floor():
    rng = np.random.default_rng(0)
    poses = (0.2 * rng.standard_normal((30, 72))).astype(np.float32)
    for height in (-0.9, 0.0, 1.7):  # an AMASS-style origin at the pelvis, or a stage
        trans = np.stack([np.linspace(0, 1, 30), np.full(30, height), np.zeros(30)], 1)
        clip = floored(Clip("c", poses, trans.astype(np.float32), 0, 20.0))
        joints = _joints(clip)
        assert abs(joints[..., 1].min()) < 1e-6
        np.testing.assert_allclose(clip.trans[:, [0, 2]], trans[:, [0, 2]])  # only height moves
        np.testing.assert_allclose(clip.poses, poses)


def test_a_joints_only_clip_is_floored_too_and_a_floored_clip_stays():
    joints = np.random.default_rng(1).standard_normal((12, 24, 3)).astype(np.float32)
    clip = floored(Clip("j", None, None, 0, 20.0, joints=joints))
    assert clip.joints[..., 1].min() == 0.0
    np.testing.assert_allclose(clip.joints[..., [0, 2]], joints[..., [0, 2]])
    again = floored(clip)
    np.testing.assert_array_equal(again.joints, clip.joints)
