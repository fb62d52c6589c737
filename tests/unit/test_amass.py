"""AMASS helpers: SMPL-H/X to SMPL 24 joints, z-up to y-up with resampling, feat_p paths."""

from pathlib import Path

import numpy as np
import pytest
import torch

from posegpt.body.rotations import axis_angle_to_matrix
from posegpt.body.transforms import resample
from posegpt.data.amass import feat_p_candidates, smpl_joints_from_pose, smpl_motion_from_zup
from posegpt.data.preparation import SourceProblem
from tests.fixtures.datasets import motion, smplh_pose, smplx_pose, zup


def test_smplh_and_smplx_poses_give_the_same_smpl_joints():
    rng = np.random.default_rng(0)
    aa24 = rng.standard_normal((7, 24, 3)).astype(np.float32)
    for pose in (smplh_pose(aa24, rng), smplx_pose(aa24, rng)):
        assert np.array_equal(smpl_joints_from_pose(pose, "poses"), aa24)
    with pytest.raises(SourceProblem, match=r"poses shape \(7, 72\), expected \(T, 156\) SMPL-H"):
        smpl_joints_from_pose(np.zeros((7, 72)), "poses")


def test_zup_motion_comes_back_upright_and_resampled():
    m = motion("walk", 120, 120.0, 0)
    poses, trans = smpl_motion_from_zup(*zup(m), 120.0, 30.0)
    aa, tr = resample(
        torch.from_numpy(m.poses).view(-1, 24, 3), torch.from_numpy(m.trans), 120.0, 30.0
    )
    assert poses.shape == (30, 72) and trans.shape == (30, 3)
    assert np.allclose(trans, tr.numpy(), atol=1e-5)
    got = axis_angle_to_matrix(torch.from_numpy(poses).view(-1, 24, 3))
    assert torch.allclose(got, axis_angle_to_matrix(aa), atol=1e-5)


def test_feat_p_candidates_cover_both_layouts_and_the_smplx_names():
    root = Path("/amass")
    feat_p = "BioMotionLab_NTroje/BioMotionLab_NTroje/rub001/0001 treadmill_poses.npz"
    got = [str(p.relative_to(root)) for p in feat_p_candidates(root, feat_p)]
    assert got == [
        feat_p,
        "BioMotionLab_NTroje/rub001/0001 treadmill_poses.npz",
        "BMLrub/BMLrub/rub001/0001_treadmill_stageii.npz",
        "BMLrub/rub001/0001_treadmill_stageii.npz",
    ]
    assert len(feat_p_candidates(root, feat_p, "smplx")) == 2
    assert (
        feat_p_candidates(root, "CMU/CMU/11/11_01_poses.npz", "smplh")[1]
        == root / "CMU/11/11_01_poses.npz"
    )
    for bad in ("../etc/x.npz", "/abs/x.npz"):
        with pytest.raises(SourceProblem, match="not a path inside amass_root"):
            feat_p_candidates(root, bad)
