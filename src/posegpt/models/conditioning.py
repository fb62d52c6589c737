"""How the GPT prior is told the action and the length of the motion it generates.

Embeddings of the action (one label, or the sum of the embeddings of the labels of a
multi-hot vector) and of the length in frames, each ``width`` wide, enter the input of
the transformer by one of the supplement's three strategies:

- ``token``: added to the first input (the start token), which every later position
  attends to (the action and the length are constant over time, so one token holds them);
- ``sum``: added to the input at every position;
- ``concat``: the input, position, action and length embeddings of every position are
  concatenated and linearly projected back to ``width`` (the supplement's best).

The action table has one extra row, the *null action*: condition dropout in training
replaces the action by it, which classifier-free guidance needs at sampling.

A prior may also be told a *style* (``num_styles > 0``: "walk, elderly"), a second
label with its own embedding, which enters as one more condition. Its id travels inside
the action tensor as a *condition id* (:func:`condition_ids`), so every path that
carries actions (per-step labels, sliding windows, guidance rows, forecasting's observed
clips) carries the style with them: ``id = action + (num_actions + 1) * (style + 1)``, where a plain action id
(below ``num_actions + 1``) means "any style" (the style table's null row 0). Style
dropout in training puts the null style in, so that either condition can be left out
or guided on its own at sampling.

Per-step actions (a label for every latent step, ``(B, S)`` ids or ``(B, S, C)``
multi-hot; sequences of actions and priors trained on transitions) give conditions
``(B, S, num_conditions, width)``: with ``sum`` and ``concat`` position p gets the
action of step p (the one it predicts); with ``token`` only the start token carries a
condition, so it is the first step's action (a switch then needs a new start token: the
sliding windows of :mod:`posegpt.sampling.long` begin one at every switch).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from posegpt.errors import ConfigError

STRATEGIES = ("token", "sum", "concat")


def condition_ids(
    action: torch.Tensor, style: torch.Tensor | None, num_actions: int
) -> torch.Tensor:
    """The condition ids of actions and styles of the same shape (long; style -1: any
    style; None: any style for all): ``action + (num_actions + 1) * (style + 1)``."""
    if style is None:
        return action
    if action.is_floating_point():
        raise ValueError("a style needs single-label actions, not multi-hot ones")
    return action + (num_actions + 1) * (style.to(action.device).long() + 1)


def split_condition_ids(ids: torch.Tensor, num_actions: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Condition ids -> (actions, style slots): slot 0 is "any style", s + 1 style s."""
    return ids % (num_actions + 1), ids // (num_actions + 1)


class Conditioning(nn.Module):
    """Action, style and length embeddings and their combination with the inputs.

    Args:
        width: embedding width (the GPT's).
        num_actions: labels 0..num_actions-1 (row num_actions is the null action).
        max_frames: longest length embedded (lengths 0..max_frames).
        strategy: 'token', 'sum' or 'concat'.
        action, length: condition on the action, on the length.
        num_styles: styles 0..num_styles-1 (row 0 of the style table is the null style,
            row s + 1 style s); 0: no style condition.
    """

    def __init__(
        self,
        width: int,
        num_actions: int,
        max_frames: int,
        strategy: str = "concat",
        action: bool = True,
        length: bool = True,
        num_styles: int = 0,
    ) -> None:
        super().__init__()
        if strategy not in STRATEGIES:
            raise ConfigError(
                f"model.prior.conditioning must be one of {', '.join(STRATEGIES)}, got {strategy!r}"
            )
        if action and num_actions < 1:
            raise ConfigError("model.prior: action conditioning needs at least one action")
        self.strategy = strategy
        self.num_actions = num_actions
        self.max_frames = max_frames
        self.action_emb = nn.Embedding(num_actions + 1, width) if action else None
        self.length_emb = nn.Embedding(max_frames + 1, width) if length else None
        if num_styles < 0:
            raise ConfigError(f"model.prior: num_styles must be non-negative, got {num_styles}")
        self.num_styles = int(num_styles)
        self.style_emb = nn.Embedding(num_styles + 1, width) if num_styles else None
        self.num_conditions = int(action) + int(length) + int(num_styles > 0)
        # the (B, 0, width) conditions of an unconditional prior, on the module's device
        self.register_buffer("nothing", torch.zeros(1, 0, width), persistent=False)
        self.proj = (
            nn.Linear((2 + self.num_conditions) * width, width) if strategy == "concat" else None
        )

    def forward(
        self,
        action: torch.Tensor | None,
        length: torch.Tensor | None,
        batch: int,
        drop: torch.Tensor | None = None,
        drop_style: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The condition embeddings (batch, num_conditions, width), or per step
        (batch, S, num_conditions, width) for per-step actions.

        action: (B,) labels or condition ids (:func:`condition_ids`), (B, C) multi-hot,
        or per step (B, S) / (B, S, C); length: (B,) frames; drop: (B,) bool, True where
        the action is replaced by the null action (or None); drop_style: (B,) bool, True
        where the style is replaced by the null style.
        """
        parts = []
        steps = action.shape[1] if per_step(action) else None
        slots = None
        if action is not None and not action.is_floating_point():
            action, slots = split_condition_ids(action, self.num_actions)
            if self.style_emb is None and bool((slots > 0).any()):
                raise ValueError(
                    f"action ids must be below {self.num_actions + 1}: larger condition ids "
                    "carry a style, and this prior has no style condition (trained without "
                    "data.style_from)"
                )
            if self.style_emb is not None and bool((slots > self.num_styles).any()):
                raise ValueError(f"style ids must be below {self.num_styles}")
        if self.action_emb is not None:
            table = self.action_emb.weight
            if action is None:
                raise ValueError("this prior is conditioned on an action; none was given")
            if not action.is_floating_point():
                emb = self.action_emb(action)
            else:  # multi-hot: the sum of the embeddings of its labels
                emb = action.to(table.dtype) @ table[: self.num_actions]
            if drop is not None:
                keep = drop.view(-1, *([1] * (emb.ndim - 1)))
                emb = torch.where(keep, table[self.num_actions], emb)
            parts.append(emb)
        if self.length_emb is not None:
            if length is None:
                raise ValueError("this prior is conditioned on the length; none was given")
            emb = self.length_emb(length)
            parts.append(emb if steps is None else emb[:, None].expand(-1, steps, -1))
        if self.style_emb is not None:
            if slots is None:
                raise ValueError("this prior is conditioned on a style: give condition ids")
            if drop_style is not None:
                slots = torch.where(drop_style.view(-1, *([1] * (slots.ndim - 1))), 0, slots)
            parts.append(self.style_emb(slots))
        if not parts:
            return self.nothing.expand(batch, -1, -1)
        return torch.stack(parts, -2)

    def combine(
        self, tokens: torch.Tensor, positions: torch.Tensor, cond: torch.Tensor, first: int
    ) -> torch.Tensor:
        """Inputs (B, n, width) of sequence positions first..first+n-1.

        tokens (B, n, width) token embeddings, positions (n, width) their position
        embeddings, cond (B, num_conditions, width) or per step (B, P, num_conditions,
        width) from :meth:`forward` (P covering positions first..first+n-1).
        """
        if cond.ndim == 4:  # per step: the conditions of these positions
            n = tokens.shape[1]
            if cond.shape[1] < first + n:
                raise ValueError(
                    f"per-step actions cover {cond.shape[1]} steps; positions up to "
                    f"{first + n} need one each"
                )
            cond = cond[:, first : first + n] if self.strategy != "token" else cond[:, 0]
        if self.strategy == "concat":
            return self._project_concat(tokens, positions, cond)
        x = tokens + positions
        if not cond.shape[-2]:
            return x
        total = cond.sum(-2, keepdim=cond.ndim == 3)
        if self.strategy == "sum":
            return x + total
        if first > 0:  # token: only the start token carries the condition
            return x
        return torch.cat([x[:, :1] + total, x[:, 1:]], 1)

    def _project_concat(
        self, tokens: torch.Tensor, positions: torch.Tensor, cond: torch.Tensor
    ) -> torch.Tensor:
        """``proj(cat[tokens, positions, conditions])``, one column block of the weight at
        a time: the positions are the same for every clip and the conditions the same at
        every position, so each is projected once (n rows, B rows) instead of B x n times,
        which takes three quarters of the FLOPs out of the concat layer."""
        w = tokens.shape[-1]
        weight = self.proj.weight
        out = F.linear(tokens, weight[:, :w]) + F.linear(
            positions, weight[:, w : 2 * w], self.proj.bias
        )
        if cond.ndim == 4:  # per step: (B, n, conditions, width)
            return out + F.linear(cond.flatten(2), weight[:, 2 * w :])
        if cond.shape[1]:
            out = out + F.linear(cond.flatten(1), weight[:, 2 * w :])[:, None]
        return out


def per_step(action: torch.Tensor | None) -> bool:
    """Whether ``action`` holds a label per latent step: (B, S) ids or (B, S, C) multi-hot
    (not (B,) ids or (B, C) multi-hot)."""
    if action is None:
        return False
    return action.ndim == 3 or (action.ndim == 2 and not action.is_floating_point())
