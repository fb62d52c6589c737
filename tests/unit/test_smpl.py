"""SMPL skinning against smplx's own lbs, and the model file's bad-input paths."""

import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix
from posegpt.body.smpl import SMPLVertices, read_smpl_model
from posegpt.errors import BadInputError
from tests.fixtures.smpl import write_fake_smpl


@pytest.fixture
def model_file(tmp_path):
    return write_fake_smpl(tmp_path / "SMPL_NEUTRAL.npz")


def test_skinning_matches_smplx_lbs(model_file):
    lbs = pytest.importorskip("smplx.lbs")
    data = np.load(model_file)
    rot = axis_angle_to_matrix(0.5 * torch.randn(5, 24, 3, dtype=torch.float64))
    trans = torch.randn(5, 3, dtype=torch.float64)
    ours = SMPLVertices(model_file).double()(rot, trans)
    t = lambda k: torch.from_numpy(data[k]).double()  # noqa: E731
    parents = torch.tensor(data["kintree_table"][0].astype(np.int64))
    parents[0] = -1
    ref, ref_joints = lbs.lbs(
        torch.zeros(5, 10, dtype=torch.float64),
        rot,
        t("v_template"),
        t("shapedirs"),
        t("posedirs").reshape(-1, 207).T,
        t("J_regressor"),
        parents,
        t("weights"),
        pose2rot=False,
    )
    assert torch.allclose(ours, ref + trans[:, None], atol=1e-6)
    # the regressed joints are the skeleton's, so vertices follow forward kinematics
    assert torch.allclose(
        ref_joints + trans[:, None], forward_kinematics_matrix(rot, trans), atol=1e-6
    )


def test_rest_pose_and_vertex_stride(model_file):
    model = SMPLVertices(model_file, vertex_stride=4)
    template = torch.from_numpy(np.load(model_file)["v_template"]).float()
    eye = torch.eye(3).expand(2, 7, 24, 3, 3)
    verts = model(eye, torch.zeros(2, 7, 3))
    assert verts.shape == (2, 7, 36, 3) and model.num_vertices == 36
    assert torch.allclose(verts[1, 3], template[::4], atol=1e-6)
    assert "template" not in model.state_dict()  # the user's model file stays out of checkpoints


def test_bad_model_files_are_named(tmp_path, model_file):
    with pytest.raises(BadInputError, match="not found"):
        read_smpl_model(tmp_path / "missing.npz")
    with pytest.raises(BadInputError, match="pickles"):
        read_smpl_model(tmp_path / "SMPL_NEUTRAL.pkl")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(BadInputError, match="junk.npz: not a readable"):
        read_smpl_model(tmp_path / "junk.npz")
    data = dict(np.load(model_file))
    np.savez(tmp_path / "short.npz", **{k: v for k, v in data.items() if k != "weights"})
    with pytest.raises(BadInputError, match="lacks weights"):
        read_smpl_model(tmp_path / "short.npz")
    np.savez(tmp_path / "shape.npz", **{**data, "posedirs": data["posedirs"][..., :10]})
    with pytest.raises(BadInputError, match="posedirs has shape"):
        read_smpl_model(tmp_path / "shape.npz")
    bad = data["weights"].copy()
    bad[0, 0] = np.nan
    np.savez(tmp_path / "nan.npz", **{**data, "weights": bad})
    with pytest.raises(BadInputError, match="weights holds NaN"):
        read_smpl_model(tmp_path / "nan.npz")
    tree = data["kintree_table"].copy()
    tree[0, 5] = 3
    np.savez(tmp_path / "tree.npz", **{**data, "kintree_table": tree})
    with pytest.raises(BadInputError, match="kintree_table"):
        read_smpl_model(tmp_path / "tree.npz")
