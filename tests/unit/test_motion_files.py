"""Reading a motion to continue (sample.py observed=...): formats and bad files."""

import numpy as np
import pytest
import torch

from posegpt.body import axis_angle_to_rot6d
from posegpt.errors import BadInputError
from posegpt.export.npz import read_motion


def test_axis_angle_and_rot6d_files_read_the_same(tmp_path):
    rng = np.random.default_rng(0)
    poses = (0.3 * rng.standard_normal((6, 72))).astype(np.float32)
    trans = rng.standard_normal((6, 3)).astype(np.float32)
    np.savez(tmp_path / "aa.npz", poses=poses, trans=trans, fps=30.0)
    rot6d = axis_angle_to_rot6d(torch.from_numpy(poses).view(6, 24, 3)).numpy()
    np.savez(tmp_path / "r6.npz", rot6d=rot6d.reshape(6, 144), trans=trans)
    a, ta, fps_a = read_motion(tmp_path / "aa.npz")
    b, tb, fps_b = read_motion(tmp_path / "r6.npz")
    assert a.shape == (6, 24, 6) and np.allclose(a, b, atol=1e-6) and np.array_equal(ta, tb)
    assert fps_a == 30.0 and fps_b is None


@pytest.mark.parametrize(
    "arrays,message",
    [
        ({"poses": np.zeros((4, 72))}, "needs 'trans'"),
        ({"poses": np.zeros((4, 70)), "trans": np.zeros((4, 3))}, "are not one motion"),
        (
            {"poses": np.zeros((2, 4, 72)), "trans": np.zeros((2, 4, 3))},
            "samples.npz holds several",
        ),
        ({"poses": np.full((4, 72), np.nan), "trans": np.zeros((4, 3))}, "NaN"),
        (
            {"poses": np.zeros((4, 72)), "trans": np.zeros((4, 3)), "fps": -1.0},
            "'fps' must be between 1 and 1000, got -1",
        ),
        (
            {"poses": np.zeros((4, 72)), "trans": np.zeros((4, 3)), "fps": 1e-4},
            "'fps' must be between 1 and 1000, got 0.0001",
        ),
        (
            {"poses": np.zeros((4, 72)), "trans": np.zeros((4, 3)), "fps": np.ones(2)},
            "'fps' must be one number",
        ),
    ],
)
def test_bad_motion_files_name_the_file_and_the_problem(tmp_path, arrays, message):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(BadInputError, match=message) as err:
        read_motion(path)
    assert str(path) in str(err.value)


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(BadInputError, match="missing.npz: cannot be read"):
        read_motion(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(BadInputError, match="junk.npz: cannot be read"):
        read_motion(tmp_path / "junk.npz")
