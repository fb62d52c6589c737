"""Adam parameter groups, the fused kernel, and gradient clipping with it."""

import lightning as L
import pytest
import torch
from torch import nn

from posegpt.utils.optim import FusedClipping, adam_with_schedule, parameter_groups


class Net(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.pos = nn.Parameter(torch.randn(8, 4))
        self.embed = nn.Embedding(5, 4)
        self.linear = nn.Linear(4, 4)
        self.norm = nn.LayerNorm(4)
        self.frozen = nn.Linear(4, 4)
        self.frozen.requires_grad_(False)


def test_only_linear_weights_decay_and_frozen_parameters_are_left_out():
    net = Net()
    decay, no_decay = parameter_groups(net, 0.1)
    assert decay["weight_decay"] == 0.1 and no_decay["weight_decay"] == 0.0
    assert [id(p) for p in decay["params"]] == [id(net.linear.weight)]
    assert (decay["name"], no_decay["name"]) == ("decay", "no_decay")
    (single,) = parameter_groups(net, 0.0)
    assert len(single["params"]) == len(decay["params"]) + len(no_decay["params"])
    expected = {id(p) for p in (net.pos, net.embed.weight, net.linear.bias, *net.norm.parameters())}
    assert {id(p) for p in no_decay["params"]} == expected


def test_adam_is_fused_on_cpu_and_groups_keep_their_decay():
    net = Net()
    opt = adam_with_schedule(
        parameter_groups(net, 0.1),
        None,
        lr=1e-3,
        betas=(0.9, 0.99),
        weight_decay=0.1,
        warmup_steps=0,
        schedule="constant",
    )["optimizer"]
    assert isinstance(opt, torch.optim.AdamW) and opt.defaults["fused"]
    assert [g["weight_decay"] for g in opt.param_groups] == [0.1, 0.0]


class Clipped(FusedClipping, L.LightningModule):
    """One linear layer whose gradient norm is far above the clip value."""

    def __init__(self) -> None:
        super().__init__()
        self.layer = nn.Linear(4, 1)
        self.norms: list[float] = []

    def training_step(self, batch, batch_idx):
        return 1e3 * self.layer(batch[0]).pow(2).mean()

    def configure_gradient_clipping(
        self, optimizer, gradient_clip_val=None, gradient_clip_algorithm=None
    ):
        super().configure_gradient_clipping(optimizer, gradient_clip_val, gradient_clip_algorithm)
        norms = torch.stack([p.grad.norm() for p in self.parameters()])
        self.norms.append(float(torch.linalg.vector_norm(norms)))

    def configure_optimizers(self):
        return adam_with_schedule(
            self.parameters(),
            self._trainer,
            lr=1e-3,
            betas=(0.9, 0.99),
            weight_decay=0.0,
            warmup_steps=0,
            schedule="constant",
        )


@pytest.mark.parametrize("precision", ["32-true", "bf16-mixed"])
def test_fused_adam_clips_under_lightning(precision, tmp_path):
    module = Clipped()
    data = torch.utils.data.DataLoader(
        torch.utils.data.TensorDataset(10 * torch.randn(8, 4)), batch_size=4
    )
    trainer = L.Trainer(
        max_steps=2,
        precision=precision,
        gradient_clip_val=0.5,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
    )
    trainer.fit(module, data)
    assert trainer.optimizers[0].defaults["fused"]
    assert len(module.norms) == 2 and max(module.norms) <= 0.5 + 1e-4
