"""Adam parameter groups, the fused kernel, gradient clipping with it, and the optimizer
as config data (``stage.module.optim``) that every stage builds the same way."""

import lightning as L
import pytest
import torch
from torch import nn

from posegpt.errors import ConfigError
from posegpt.stages.base import Stage
from posegpt.utils.optim import (
    FusedClipping,
    OptimSettings,
    adam_with_schedule,
    parameter_groups,
)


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


def test_optim_settings_fill_defaults_and_refuse_bad_values_naming_the_key():
    settings = OptimSettings.from_config({"lr": 3e-4, "betas": [0.9, 0.95], "schedule": "cosine"})
    assert settings == OptimSettings(lr=3e-4, betas=(0.9, 0.95), schedule="cosine")
    assert OptimSettings.from_config(None) == OptimSettings()
    bad = {
        "momentum": "stage.module.optim: unknown keys",
        "lr": "stage.module.optim.lr",
        "betas": "stage.module.optim.betas",
        "weight_decay": "stage.module.optim.weight_decay",
        "warmup_steps": "stage.module.optim.warmup_steps",
        "schedule": "stage.module.optim.schedule",
    }
    values = {
        "momentum": 0.9,
        "lr": 0.0,
        "betas": [0.9],
        "weight_decay": -0.1,
        "warmup_steps": 1.5,
        "schedule": "linear",
    }
    for key, message in bad.items():
        with pytest.raises(ConfigError, match=message):
            OptimSettings.from_config({key: values[key]})


class Tiny(Stage):
    """A stage with a decayed layer and a frozen one."""

    def __init__(self, optim=None) -> None:
        super().__init__(optim)
        self.save_hyperparameters()
        self.layer = nn.Linear(4, 4)
        self.frozen = nn.Linear(4, 4).requires_grad_(False)


def test_stage_base_builds_the_configured_optimizer_and_schedule():
    stage = Tiny({"lr": 2e-3, "betas": [0.8, 0.9], "weight_decay": 0.1, "warmup_steps": 4})
    assert stage.hparams.optim["lr"] == 2e-3  # kept in the checkpoint's hparams
    config = stage.configure_optimizers()
    optimizer, scheduler = config["optimizer"], config["lr_scheduler"]["scheduler"]
    assert isinstance(optimizer, torch.optim.AdamW) and optimizer.defaults["betas"] == (0.8, 0.9)
    assert [g["name"] for g in optimizer.param_groups] == ["decay", "no_decay"]
    trained = {id(p) for g in optimizer.param_groups for p in g["params"]}
    assert trained == {id(p) for p in stage.layer.parameters()}
    assert optimizer.param_groups[0]["lr"] == pytest.approx(2e-3 / 4)  # warm-up step 1 of 4
    for _ in range(4):
        optimizer.step()
        scheduler.step()
    assert optimizer.param_groups[0]["lr"] == pytest.approx(2e-3)
    plain = Tiny().configure_optimizers()["optimizer"]
    assert type(plain) is torch.optim.Adam and plain.defaults["lr"] == OptimSettings().lr
    with pytest.raises(ConfigError, match="stage.module.optim.schedule"):
        Tiny({"schedule": "step"})
