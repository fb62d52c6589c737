"""The evaluator: a frozen action classifier that turns joints into features and logits.

Every metric of the protocol is computed on its outputs: the 30-d features (FID,
diversity, multimodality) and the logits (accuracy). Two sources (the ``evaluator=``
config group):

- ``evaluator=a2m_humanact12 evaluator.ckpt=<tar>``: the published Action2Motion GRU
  (HumanAct12, 12 classes), read with ``weights_only=True``. It was trained on HumanAct12
  joints as published, upside down with respect to our frame (y down, facing -z), so
  motions are turned into that frame before it sees them;
- ``evaluator=classifier evaluator.ckpt=<ckpt>``: a checkpoint of our classifier stage,
  trained in our frame (y up, facing +z).

Input in both cases: joint positions (B, T, 24, 3) in our frame, metres, with the root of
the first frame moved to the origin (the trajectory is kept).

The evaluator never trains: its parameters do not require gradients, ``train()`` leaves it
in eval mode (Lightning calls it on the whole module tree), and it is kept out of the
state dict of any module that holds it, so a stage that scores with it saves no copy of
it in its checkpoints and loads them strictly without it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from hydra.utils import instantiate
from torch import nn

from posegpt.body.transforms import root_to_origin
from posegpt.data.humanact12 import UPRIGHT
from posegpt.errors import CheckpointError, ConfigError
from posegpt.models.classifier import ActionClassifier
from posegpt.utils.checkpoint_io import read_checkpoint, stored_config

HIDDEN_INITS = ("randn", "zeros")

# Rotations from our frame (y up, facing +z) into a classifier's input frame.
FRAMES = {
    "posegpt": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    # HumanAct12 as Action2Motion publishes it: a half turn about x (y down, facing -z),
    # its own inverse, so the same matrix the dataset turns upright with
    "a2m": tuple(map(tuple, UPRIGHT.tolist())),
}


def frame_rotation(frame: str, key: str = "frame") -> torch.Tensor:
    """The rotation (3, 3) from our frame into ``frame`` (``key`` names it in errors)."""
    if frame not in FRAMES:
        raise ConfigError(f"{key}={frame!r}: frames are {', '.join(FRAMES)}")
    return torch.tensor(FRAMES[frame])


def to_frame(joints: torch.Tensor, src: str, dst: str) -> torch.Tensor:
    """Joints (..., 3) expressed in frame ``src`` turned into frame ``dst``."""
    rot = frame_rotation(dst) @ frame_rotation(src).T
    return joints @ rot.to(joints).T


@dataclass
class EvaluatorOutput:
    """features (B, D) for FID / diversity / multimodality, logits (B, C) for accuracy."""

    features: torch.Tensor
    logits: torch.Tensor


class MotionEvaluator(nn.Module):
    """A frozen :class:`ActionClassifier` with the input transform its training data had.

    Args:
        net: the classifier (its weights are frozen here).
        input_frame: the frame it was trained in (a key of :data:`FRAMES`).
        class_names: its classes, when known.
        fps: the frame rate it was trained at, when known (motions must match it).
        multi_label: it was trained on multi-hot labels.
        description: what it is, for reports.
        data_config: the data it was trained on (our classifier checkpoints), so the real
            clips of the protocol default to them.
    """

    def __init__(
        self,
        net: ActionClassifier,
        input_frame: str = "posegpt",
        class_names: list[str] | None = None,
        fps: float | None = None,
        multi_label: bool = False,
        description: str = "",
        data_config: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.net = net.requires_grad_(False)
        self.input_frame = input_frame
        self.register_buffer(
            "rotation", frame_rotation(input_frame, "input_frame"), persistent=False
        )
        self.class_names = list(class_names) if class_names is not None else None
        self.fps = fps
        self.multi_label = multi_label
        self.description = description
        self.data_config = data_config
        self.register_state_dict_post_hook(_leave_out_of_state_dict)
        self.register_load_state_dict_pre_hook(_keep_own_weights)
        self.train(False)

    @property
    def num_classes(self) -> int:
        return self.net.linear2.out_features

    @property
    def feature_dim(self) -> int:
        return self.net.linear1.out_features

    @property
    def hidden_init(self) -> str:
        return self.net.hidden_init

    @hidden_init.setter
    def hidden_init(self, value: str) -> None:
        if value not in HIDDEN_INITS:
            raise ConfigError(f"evaluator.hidden_init must be randn or zeros, got {value!r}")
        self.net.hidden_init = value

    def train(self, mode: bool = True) -> MotionEvaluator:
        """Always eval mode, whatever a parent module asks for."""
        return super().train(False)

    def forward(self, joints: torch.Tensor, length: torch.Tensor) -> EvaluatorOutput:
        """Joints (B, T, 24, 3) in our frame with valid lengths (B,) -> features and logits.

        Runs in float32 without gradients, outside autocast. ``hidden_init=randn`` draws
        the GRU's start state from torch's global generator.
        """
        with torch.no_grad(), torch.autocast(joints.device.type, enabled=False):
            x = root_to_origin(joints.float()) @ self.rotation.T
            features = self.net.features(x, length)
            return EvaluatorOutput(features, self.net.classify(features))


def _leave_out_of_state_dict(
    module: nn.Module, state_dict: dict[str, Any], prefix: str, local_metadata: dict
) -> None:
    for key in [k for k in state_dict if k.startswith(prefix)]:
        del state_dict[key]


def _keep_own_weights(
    module: nn.Module,
    state_dict: dict[str, Any],
    prefix: str,
    local_metadata: dict,
    strict: bool,
    missing_keys: list[str],
    unexpected_keys: list[str],
    error_msgs: list[str],
) -> None:
    """A checkpoint holds no evaluator: load the evaluator's own weights onto itself."""
    for key, value in module.net.state_dict(prefix=f"{prefix}net.").items():
        state_dict[key] = value


def _check_hidden_init(hidden_init: str) -> None:
    if hidden_init not in HIDDEN_INITS:
        raise ConfigError(f"evaluator.hidden_init must be randn or zeros, got {hidden_init!r}")


def load_a2m_evaluator(
    ckpt: str, hidden_init: str = "randn", num_classes: int = 12, fps: float = 20.0
) -> MotionEvaluator:
    """The published Action2Motion GRU: a ``torch.save`` of ``{"model": state dict,
    "optimizer", "iteration"}``, read with ``weights_only=True`` (only ``model`` is used).
    It expects HumanAct12's published frame and 20 fps clips."""
    _check_hidden_init(hidden_init)
    data = read_checkpoint(ckpt, key="evaluator.ckpt")
    state = data.get("model") if isinstance(data, dict) else None
    if not isinstance(state, dict):
        raise CheckpointError(
            f"evaluator.ckpt={ckpt}: not an Action2Motion evaluator (no 'model' state dict)"
        )
    net = ActionClassifier(num_classes=num_classes, hidden_init=hidden_init)
    try:
        net.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(
            f"evaluator.ckpt={ckpt}: its weights do not fit the Action2Motion GRU with "
            f"{num_classes} classes ({str(err).splitlines()[0]})"
        ) from err
    return MotionEvaluator(
        net,
        input_frame="a2m",
        fps=fps,
        description=f"Action2Motion GRU ({ckpt})",
    )


def load_classifier_evaluator(ckpt: str, hidden_init: str = "randn") -> MotionEvaluator:
    """The classifier of one of our ``stage=classifier`` checkpoints, with its data's
    classes, frame rate and config.

    Rebuilt from the checkpoint's own data (the net config and label set the stage saved
    as hyperparameters, and the ``net.`` weights), so scoring needs no training stage."""
    _check_hidden_init(hidden_init)
    data = read_checkpoint(ckpt, key="evaluator.ckpt")
    config = stored_config(data, ckpt, key="evaluator.ckpt")
    if config["stage"].get("name") != "classifier":
        stage = str(config["stage"].get("module", {}).get("_target_", "?")).rsplit(".", 1)[-1]
        raise CheckpointError(
            f"evaluator.ckpt={ckpt}: a {stage} checkpoint; the evaluator is a "
            "classifier checkpoint (python train.py stage=classifier ...)"
        )
    hparams = data["hyper_parameters"]
    net = instantiate(hparams["net"], num_classes=hparams["num_classes"])
    weights = {k[len("net.") :]: v for k, v in data["state_dict"].items() if k.startswith("net.")}
    net.load_state_dict(weights)
    net.hidden_init = hidden_init
    data_config = config["data"]
    return MotionEvaluator(
        net.eval(),
        input_frame="posegpt",
        class_names=hparams.get("class_names"),
        fps=float(data_config["fps"]) if data_config.get("fps") else None,
        multi_label=bool(hparams.get("multi_label", False)),
        description=f"classifier ({ckpt})",
        data_config=data_config,
    )


def build_evaluator(node: Any, device: torch.device) -> MotionEvaluator:
    """The evaluator of an ``evaluator`` config node (with ``_target_`` and ``ckpt``), on
    ``device``; a missing node or checkpoint says how to give one."""
    if not node:
        raise ConfigError(
            "the protocol needs an evaluator: evaluator=classifier evaluator.ckpt=<classifier "
            "ckpt> (python train.py stage=classifier ...), or evaluator=a2m_humanact12 "
            "evaluator.ckpt=<the published Action2Motion GRU> for HumanAct12"
        )
    if node.get("ckpt", None) in (None, "???", ""):
        raise ConfigError(f"evaluator.ckpt is required (evaluator: {node['_target_']})")
    evaluator = instantiate(node)
    if not isinstance(evaluator, MotionEvaluator):
        raise ConfigError(
            f"evaluator._target_ must build a MotionEvaluator, got {type(evaluator).__name__}"
        )
    return evaluator.to(device)
