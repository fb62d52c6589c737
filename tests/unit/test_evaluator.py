"""The evaluator: the published Action2Motion GRU in its own frame, our classifiers, frozen."""

import numpy as np
import pytest
import torch

from posegpt.errors import CheckpointError, ConfigError
from posegpt.evaluation.motion_set import read_motion_set
from posegpt.models.classifier import ActionClassifier
from posegpt.models.evaluator import MotionEvaluator, load_a2m_evaluator, to_frame


@pytest.fixture(scope="module")
def a2m(shared_data):
    folder = shared_data / "action2motion"
    joints = torch.from_numpy(np.load(folder / "generated_joints.npy")).view(20, 60, 24, 3)
    labels = np.load(folder / "generated_labels.npy")
    return folder / "humanact12_gru.tar", joints, labels


def test_published_gru_classifies_15_of_20_in_our_frame(a2m, tmp_path):
    tar, joints, labels = a2m
    evaluator = load_a2m_evaluator(str(tar), hidden_init="zeros")
    # The 20 motions are in HumanAct12's published frame (y down: the head below the pelvis)
    assert (joints[..., 15, 1] < joints[..., 0, 1]).all()
    ours = to_frame(joints, "a2m", "posegpt")  # as our datasets and models hold motion
    assert (ours[..., 15, 1] > ours[..., 0, 1]).all()
    out = evaluator(ours, torch.full((20,), 60))
    assert out.features.shape == (20, 30) and out.logits.shape == (20, 12)
    assert (out.logits.argmax(-1).numpy() == labels).sum() == 15  # the shared README's count
    # moving the motions does not change what it sees (first-frame root at the origin)
    moved = evaluator(ours + torch.tensor([1.0, 0.2, -3.0]), torch.full((20,), 60))
    assert torch.allclose(moved.features, out.features, atol=1e-5)
    # without the turn into its frame it is lost: the transform matters
    upright = MotionEvaluator(evaluator.net, input_frame="posegpt")
    assert (upright(ours, torch.full((20,), 60)).logits.argmax(-1).numpy() == labels).sum() < 8
    # the same through a motions file stored in the published frame
    np.savez(tmp_path / "m.npz", joints=joints.numpy(), action=labels.astype(np.int64))
    motions = read_motion_set(tmp_path / "m.npz", frame="a2m", num_classes=12)
    assert torch.allclose(motions.joints, ours)


def test_random_start_is_the_default_and_stochastic(a2m):
    tar, joints, _ = a2m
    evaluator = load_a2m_evaluator(str(tar))
    assert evaluator.hidden_init == "randn"
    x = to_frame(joints[:4], "a2m", "posegpt")
    length = torch.full((4,), 60)
    assert not torch.equal(evaluator(x, length).features, evaluator(x, length).features)
    evaluator.hidden_init = "zeros"
    assert torch.equal(evaluator(x, length).features, evaluator(x, length).features)
    with pytest.raises(ConfigError, match="hidden_init"):
        evaluator.hidden_init = "ones"


def test_frozen_in_eval_mode_and_out_of_the_state_dict():
    evaluator = MotionEvaluator(ActionClassifier(num_classes=3, hidden_init="zeros"))
    holder = torch.nn.Module()
    holder.evaluator = evaluator
    holder.head = torch.nn.Linear(2, 2)
    holder.train()
    assert not evaluator.training and not evaluator.net.training
    assert not any(p.requires_grad for p in evaluator.parameters())
    state = holder.state_dict()
    assert set(state) == {"head.weight", "head.bias"}
    before = {k: v.clone() for k, v in evaluator.net.state_dict().items()}
    holder.load_state_dict(state, strict=True)  # no missing evaluator keys
    assert all(torch.equal(before[k], v) for k, v in evaluator.net.state_dict().items())


def test_bad_evaluator_files(tmp_path):
    with pytest.raises(CheckpointError, match=r"evaluator\.ckpt=.*missing\.tar: no such file"):
        load_a2m_evaluator(str(tmp_path / "missing.tar"))
    torch.save({"weights": {}}, tmp_path / "other.tar")
    with pytest.raises(CheckpointError, match="no 'model' state dict"):
        load_a2m_evaluator(str(tmp_path / "other.tar"))
    torch.save({"model": ActionClassifier(num_classes=12).state_dict()}, tmp_path / "a2m.tar")
    with pytest.raises(CheckpointError, match="do not fit the Action2Motion GRU with 10 classes"):
        load_a2m_evaluator(str(tmp_path / "a2m.tar"), num_classes=10)
    with pytest.raises(ConfigError, match="hidden_init"):
        load_a2m_evaluator(str(tmp_path / "a2m.tar"), hidden_init="ones")
    with pytest.raises(ConfigError, match="input_frame='zup'"):
        MotionEvaluator(ActionClassifier(num_classes=3), input_frame="zup")
