import numpy as np
import pytest
import torch

from posegpt.data.batch import MotionBatch
from posegpt.models.classifier import ActionClassifier
from posegpt.stages.classifier import ClassifierStage

NET = {"_target_": "posegpt.models.classifier.ActionClassifier", "hidden_init": "zeros"}


def test_published_humanact12_evaluator_loads_and_classifies(shared_data):
    ckpt = torch.load(
        shared_data / "action2motion" / "humanact12_gru.tar", map_location="cpu", weights_only=True
    )
    model = ActionClassifier(num_classes=12, hidden_init="zeros").eval()
    model.load_state_dict(ckpt["model"])
    joints = torch.from_numpy(
        np.load(shared_data / "action2motion" / "generated_joints.npy")
    ).float()
    labels = np.load(shared_data / "action2motion" / "generated_labels.npy")
    with torch.no_grad():
        pred = model(joints, torch.full((20,), 60)).argmax(-1).numpy()
        centred = joints.view(20, 60, 24, 3) - joints.view(20, 60, 24, 3)[:, :1, :1]
        pred_centred = model(centred, torch.full((20,), 60)).argmax(-1).numpy()
    assert (pred == labels).sum() == 15  # as the shared README records
    assert (pred_centred == labels).sum() == 15


def test_output_is_read_at_the_last_valid_frame():
    torch.manual_seed(0)
    model = ActionClassifier(num_classes=4, hidden_init="zeros")
    x = torch.randn(2, 12, 24, 3)
    padded = x.clone()
    padded[0, 7:] = 100.0  # garbage after the valid frames
    lengths = torch.tensor([7, 12])
    assert torch.allclose(model.features(x, lengths), model.features(padded, lengths), atol=1e-6)
    assert torch.allclose(
        model.features(x[:1, :7], lengths[:1]), model.features(x, lengths)[:1], atol=1e-6
    )
    with pytest.raises(ValueError, match="lengths"):
        model(x, torch.tensor([0, 12]))


def test_random_hidden_start_is_stochastic_and_zeros_deterministic():
    x = torch.randn(3, 10, 72)
    lengths = torch.full((3,), 10)
    randn = ActionClassifier(num_classes=4, hidden_init="randn")
    assert not torch.allclose(randn.features(x, lengths), randn.features(x, lengths))
    randn.hidden_init = "zeros"
    assert torch.equal(randn.features(x, lengths), randn.features(x, lengths))
    with pytest.raises(ValueError, match="hidden_init"):
        ActionClassifier(num_classes=4, hidden_init="ones")


def _batch(action, multi=False):
    b, t = 4, 9
    rot6d = torch.zeros(b, t, 24, 6)
    rot6d[..., 0] = 1
    rot6d[..., 3] = 1
    return MotionBatch(
        rot6d,
        torch.randn(b, t, 3) * 0.1,
        torch.ones(b, t, dtype=torch.bool),
        action,
        torch.full((b,), t),
        torch.arange(b),
        20.0,
    )


@pytest.mark.parametrize("multi_label", [False, True])
def test_stage_learns_a_batch_single_and_multi_label(multi_label):
    torch.manual_seed(0)
    stage = ClassifierStage(NET, num_classes=3, multi_label=multi_label, optim={"lr": 1e-2})
    action = (
        torch.tensor([[1.0, 0, 1], [0, 1, 0], [1, 0, 0], [0, 0, 1]])
        if multi_label
        else torch.tensor([0, 1, 2, 1])
    )
    batch = _batch(action)
    batch.trans = (
        torch.arange(4.0)[:, None, None].expand(4, 9, 3) * torch.linspace(0, 1, 9)[None, :, None]
    )
    opt = stage.configure_optimizers()["optimizer"]
    stage.log = stage.log_dict = lambda *a, **k: None  # no trainer attached
    losses = []
    for _ in range(60):
        opt.zero_grad()
        loss = stage.training_step(batch, 0)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0]
    assert stage.hparams.net == NET and stage(batch).shape == (4, 3)
