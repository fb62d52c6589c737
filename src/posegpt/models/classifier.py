"""The action classifier used as evaluator: the Action2Motion GRU architecture.

GRU(72 -> 128, 2 layers) over time-major joint sequences, then Linear(128, 30), tanh,
Linear(30, C), read at the last valid frame. Parameter names match the published
HumanAct12 checkpoint (``recurrent``, ``linear1``, ``linear2``) so it loads as is.
"""

from __future__ import annotations

import torch
from torch import nn

from posegpt.errors import ConfigError


class ActionClassifier(nn.Module):
    """GRU classifier over flattened joints (j0x, j0y, j0z, j1x, ...).

    ``hidden_init='randn'`` starts the GRU from a random state as the reference
    implementation does (features are then stochastic); ``'zeros'`` is deterministic.
    """

    def __init__(
        self,
        num_classes: int,
        input_dim: int = 72,
        hidden_dim: int = 128,
        num_layers: int = 2,
        feature_dim: int = 30,
        hidden_init: str = "randn",
    ) -> None:
        super().__init__()
        if hidden_init not in ("randn", "zeros"):
            raise ConfigError(f"hidden_init must be 'randn' or 'zeros', got {hidden_init!r}")
        self.input_dim = input_dim
        self.hidden_dim = hidden_dim
        self.num_layers = num_layers
        self.hidden_init = hidden_init
        self.recurrent = nn.GRU(input_dim, hidden_dim, num_layers)
        self.linear1 = nn.Linear(hidden_dim, feature_dim)
        self.linear2 = nn.Linear(feature_dim, num_classes)

    def features(self, joints: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """(B, T, 24, 3) or (B, T, 72) joints, (B,) valid lengths -> (B, feature_dim)."""
        x = joints.reshape(joints.shape[0], joints.shape[1], -1)
        if x.shape[-1] != self.input_dim:
            raise ValueError(
                f"classifier: expected {self.input_dim} values per frame, got {x.shape[-1]}"
            )
        if (lengths < 1).any() or (lengths > x.shape[1]).any():
            raise ValueError("classifier: lengths must be in 1..T")
        shape = (self.num_layers, x.shape[0], self.hidden_dim)
        if self.hidden_init == "randn":
            h0 = torch.randn(shape, device=x.device, dtype=x.dtype)
        else:
            h0 = torch.zeros(shape, device=x.device, dtype=x.dtype)
        out, _ = self.recurrent(x.transpose(0, 1), h0)
        last = out[lengths.to(out.device) - 1, torch.arange(x.shape[0], device=out.device)]
        return torch.tanh(self.linear1(last))

    def classify(self, features: torch.Tensor) -> torch.Tensor:
        """(B, feature_dim) features -> (B, C) logits."""
        return self.linear2(features)

    def forward(self, joints: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """Logits (B, C) for joints (B, T, 24, 3) with valid lengths (B,)."""
        return self.classify(self.features(joints, lengths))
