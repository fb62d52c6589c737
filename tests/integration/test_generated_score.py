"""GeneratedMotionScore inside a LightningModule: val/fid and val/accuracy_generated logged,
the evaluator frozen in eval mode through fit, absent from checkpoints, strict reload."""

import lightning as L
import torch

from posegpt.metrics.generated import GeneratedMotionScore
from posegpt.models.classifier import ActionClassifier
from posegpt.utils.checkpoint_io import read_checkpoint
from tests.evaluation_helpers import motion_set


class GeneratingToy(L.LightningModule):
    """A stand-in for the prior: real motions with their bodies stretched to 1.5x about the
    root (a change the evaluator sees: it removes only the root's position) and one
    learnable offset added, as 'generated'."""

    def __init__(self, evaluator: dict) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.offset = torch.nn.Parameter(torch.zeros(3))
        self.generated_score = GeneratedMotionScore(evaluator)
        self.modes = []

    def training_step(self, batch, batch_idx):
        self.modes.append(self.generated_score.evaluator.training)
        return ((batch[0] + self.offset) ** 2).mean()

    def validation_step(self, batch, batch_idx):
        joints, length, action = batch
        if not self.generated_score.real_complete:
            self.generated_score.update(joints, length, real=True)
        root = joints[:, :, :1]
        stretched = root + 1.5 * (joints - root)
        self.generated_score.update(stretched + self.offset.detach(), length, action)

    def on_validation_epoch_end(self):
        self.log_dict({f"val/{k}": v for k, v in self.generated_score.compute().items()})
        self.generated_score.reset()

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_score_logs_and_stays_out_of_checkpoints(tmp_path, recwarn):
    torch.manual_seed(0)
    tar = tmp_path / "gru.tar"  # the published evaluator's format, random weights
    torch.save({"model": ActionClassifier(num_classes=12).state_dict(), "iteration": 0}, tar)
    evaluator = {
        "_target_": "posegpt.models.evaluator.load_a2m_evaluator",
        "ckpt": str(tar),
        "hidden_init": "zeros",
    }
    motions = motion_set(num=48, num_classes=12)
    data = torch.utils.data.TensorDataset(motions.joints, motions.length, motions.action)
    loader = torch.utils.data.DataLoader(data, batch_size=16)
    module = GeneratingToy(evaluator)
    trainer = L.Trainer(
        max_epochs=2,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
        num_sanity_val_steps=0,
    )
    trainer.fit(module, loader, loader)
    assert module.modes and not any(module.modes)  # eval mode in every training step
    assert not [w for w in recwarn if "eval mode" in str(w.message)]
    assert {"val/fid", "val/accuracy_generated"} <= set(trainer.callback_metrics)
    # Real against real scores 0 (the same clips); the stretched bodies far above it.
    assert float(trainer.callback_metrics["val/fid"]) > 1e-3
    ckpt = next((tmp_path / "checkpoints").glob("*.ckpt"))
    keys = read_checkpoint(ckpt)["state_dict"].keys()
    assert keys == {"offset"}  # no evaluator weights
    reloaded = GeneratingToy.load_from_checkpoint(ckpt, weights_only=True)  # strict
    assert torch.equal(reloaded.offset, module.offset)
    assert torch.equal(
        reloaded.generated_score.evaluator.net.linear1.weight,
        module.generated_score.evaluator.net.linear1.weight,
    )
