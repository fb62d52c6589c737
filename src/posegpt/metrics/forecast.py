"""Forecasting metrics: best-of-N ADE and FDE against the true future, and APD.

For each observed input the model proposes N continuations. With the per-frame error
e(a, b)_t between two motions (``distance="joint"``: the mean over joints of the joint
position error, the protocol's default; ``"pose"``: the Euclidean norm of the whole
flattened pose, the convention of the stochastic human motion prediction papers, e.g.
DLow):

- ADE = min over the N samples of the mean of e(sample, truth)_t over the future frames;
- FDE = min over the N samples of e(sample, truth) at the last future frame;
- APD = mean over the N (N - 1) ordered pairs of distinct samples of their distance: the
  mean of e over the future frames (``"joint"``), or the norm of the whole flattened
  future (``"pose"``, DLow's definition). Undefined (NaN) for N = 1.

All three are averaged over inputs, in the units of the joints (metres). The states are
float64 sums and counts, so the values are correct under DDP.
"""

from __future__ import annotations

from typing import Any

import torch
from torchmetrics import Metric

DISTANCES = ("joint", "pose")


class ForecastMetrics(Metric):
    """Best-of-N ADE and FDE, and APD, of forecasts of joint positions.

    ``update(pred, target, mask)``: pred (B, N, T, J, 3) the N forecasts of each input,
    target (B, T, J, 3) the true motion, mask (B, T) True on the frames to score (the
    future frames, within each clip's length). ``compute()`` returns
    ``{"ade", "fde", "apd"}``.
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(self, distance: str = "joint", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if distance not in DISTANCES:
            raise ValueError(
                f"ForecastMetrics: distance must be one of {DISTANCES}, got {distance!r}"
            )
        self.distance = distance
        for name in ("ade_sum", "fde_sum", "apd_sum"):
            self.add_state(name, torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("apd_count", torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def _frame_error(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """(..., T, J, 3) x2 -> (..., T) per-frame errors."""
        diff = a - b
        if self.distance == "joint":
            return diff.norm(dim=-1).mean(-1)
        return diff.flatten(-2).norm(dim=-1)

    def update(self, pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> None:
        if pred.ndim != 5 or target.shape != pred.shape[:1] + pred.shape[2:]:
            raise ValueError(
                f"ForecastMetrics: pred must be (B, N, T, J, 3) and target (B, T, J, 3); got "
                f"{tuple(pred.shape)} and {tuple(target.shape)}"
            )
        if mask.shape != target.shape[:2]:
            raise ValueError(
                f"ForecastMetrics: mask must be {tuple(target.shape[:2])}, got {tuple(mask.shape)}"
            )
        valid = mask.bool()
        frames = valid.sum(1)
        if (frames == 0).any():
            raise ValueError("ForecastMetrics: every input needs at least one frame to score")
        pred, target = pred.detach().double(), target.detach().double()
        weight = valid[:, None].double() / frames[:, None, None]  # (B, 1, T)
        error = self._frame_error(pred, target[:, None])  # (B, N, T)
        ade = (error * weight).sum(-1).min(1).values
        last = (torch.arange(valid.shape[1], device=valid.device) * valid).argmax(1)  # (B,)
        fde = error.gather(2, last[:, None, None].expand(-1, error.shape[1], 1))[..., 0]
        self.ade_sum += ade.sum()
        self.fde_sum += fde.min(1).values.sum()
        self.count += pred.shape[0]
        n = pred.shape[1]
        if n < 2:
            return
        total = pred.new_zeros(pred.shape[0])
        for i in range(n):  # one sample against all, so memory stays at N motions per input
            if self.distance == "joint":
                pair = (self._frame_error(pred[:, i : i + 1], pred) * weight).sum(-1)
            else:
                diff = (pred[:, i : i + 1] - pred) * valid[:, None, :, None, None]
                pair = diff.flatten(2).norm(dim=-1)
            total += pair.sum(1)  # the i == i term is 0
        pair_mean = total / (n * (n - 1))
        self.apd_sum += pair_mean.sum()
        self.apd_count += pred.shape[0]

    def compute(self) -> dict[str, torch.Tensor]:
        if int(self.count) == 0:
            raise ValueError("ForecastMetrics: no forecasts were added")
        apd = (
            self.apd_sum / self.apd_count
            if int(self.apd_count)
            else self.apd_sum.new_tensor(float("nan"))
        )
        return {"ade": self.ade_sum / self.count, "fde": self.fde_sum / self.count, "apd": apd}
