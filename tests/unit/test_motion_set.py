"""Motion files (motions= / reference=): reading, frames, padding, and every bad-input path."""

import numpy as np
import pytest
import torch

from posegpt.errors import BadInputError
from posegpt.evaluation.motion_set import pad_after_length, read_motion_set


def _write(path, **arrays):
    np.savez(path, **arrays)
    return path


def test_reads_joints_labels_lengths_and_pads_after_the_length(tmp_path):
    joints = np.random.default_rng(0).normal(size=(3, 10, 72)).astype(np.float32)
    path = _write(
        tmp_path / "m.npz",
        joints=joints,
        action=np.array([0, 2, 1]),
        length=np.array([10, 4, 7]),
        fps=20.0,
    )
    motions = read_motion_set(path, num_classes=3)
    assert motions.joints.shape == (3, 10, 24, 3) and motions.fps == 20.0
    assert torch.equal(motions.joints[1, 4:], motions.joints[1, 3:4].expand(6, 24, 3))
    assert torch.equal(motions.joints[0], torch.from_numpy(joints[0]).view(10, 24, 3))
    plain = read_motion_set(_write(tmp_path / "p.npz", joints=joints, action=np.array([0, 2, 1])))
    assert plain.length.tolist() == [10, 10, 10] and plain.fps is None
    hot = read_motion_set(
        _write(tmp_path / "h.npz", joints=joints, action=np.eye(3)), num_classes=3
    )
    assert hot.action.dtype == torch.float32 and hot.action.shape == (3, 3)


def test_pad_after_length():
    x = torch.arange(8.0).view(2, 4, 1, 1).expand(2, 4, 24, 3)
    out = pad_after_length(x, torch.tensor([2, 4]))
    assert out[0, :, 0, 0].tolist() == [0, 1, 1, 1] and out[1, :, 0, 0].tolist() == [4, 5, 6, 7]


@pytest.mark.parametrize(
    ("arrays", "message"),
    [
        ({"action": np.zeros(2, dtype=np.int64)}, "needs 'joints' and 'action'"),
        (
            {"joints": np.zeros((2, 5, 23, 3)), "action": np.zeros(2, dtype=np.int64)},
            "expected \\(N, T, 24, 3\\)",
        ),
        (
            {"joints": np.full((2, 5, 24, 3), np.nan), "action": np.zeros(2, dtype=np.int64)},
            "finite floats",
        ),
        (
            {"joints": np.zeros((2, 5, 24, 3)), "action": np.zeros(3, dtype=np.int64)},
            "'action' has shape \\(3,\\)",
        ),
        ({"joints": np.zeros((2, 5, 24, 3)), "action": np.array([0.5, 1.0])}, "integer class ids"),
        (
            {"joints": np.zeros((2, 5, 24, 3)), "action": np.array([0, 7])},
            "outside the evaluator's 0..3",
        ),
        (
            {"joints": np.zeros((2, 5, 24, 3)), "action": np.zeros((2, 5))},
            "5 classes, the evaluator 4",
        ),
        (
            {
                "joints": np.zeros((2, 5, 24, 3)),
                "action": np.array([0, 1]),
                "length": np.array([0, 5]),
            },
            "'length' must be",
        ),
        (
            {"joints": np.zeros((2, 5, 24, 3)), "action": np.array([0, 1]), "fps": -1.0},
            "'fps' must be positive",
        ),
    ],
)
def test_bad_motion_files_name_the_key_the_file_and_the_problem(tmp_path, arrays, message):
    path = _write(tmp_path / "bad.npz", **arrays)
    with pytest.raises(BadInputError, match=message) as err:
        read_motion_set(path, key="motions", num_classes=4)
    assert f"motions={path}" in str(err.value)


def test_missing_corrupt_and_pickled_files_are_refused(tmp_path):
    with pytest.raises(BadInputError, match="reference=.*: no such file"):
        read_motion_set(tmp_path / "none.npz", key="reference")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(BadInputError, match="cannot be read as an npz"):
        read_motion_set(tmp_path / "junk.npz")
    objects = np.empty(2, dtype=object)
    np.savez(tmp_path / "obj.npz", joints=np.zeros((2, 5, 24, 3)), action=objects)
    with pytest.raises(BadInputError, match="cannot be read"):  # object arrays need pickle: refused
        read_motion_set(tmp_path / "obj.npz")
