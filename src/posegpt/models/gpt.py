"""The GPT prior over the VQ indices of a motion (PoseGPT's G).

A causal transformer over the latent steps of a clip. The input of step t is the
embedding of the K indices of step t-1 (one embedding of width / K per codebook,
concatenated), and position 0 holds a learned start token; learned 1-D position
embeddings; the action and length enter by one of the strategies of
:mod:`posegpt.models.conditioning`; a prediction head of :mod:`posegpt.models.heads`
maps the hidden state of step t to the logits of its K indices. With the ``flattened``
head the sequence is instead the K indices laid out along time (K times longer).

Weights start as in GPT-2 / nanoGPT: normal(0, 0.02), zero biases, and the projections
that end a residual branch scaled by 1 / sqrt(2 * layers), so the residual stream does
not grow with depth. Incremental decoding goes through :meth:`MotionGPT.next_indices`
with a KV cache from :meth:`MotionGPT.new_cache` (see :mod:`posegpt.sampling`, which
makes the prior's transformer decode fast with :func:`posegpt.models.fast_cpu.fast_decoding`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import nn

from posegpt.errors import ConfigError
from posegpt.models.conditioning import Conditioning
from posegpt.models.heads import AutoregressiveHead, FlattenedHead, IndependentHeads
from posegpt.models.transformer import KVCache, TransformerBlock

HEADS = ("autoregressive", "independent", "flattened")

Picker = Callable[[torch.Tensor], torch.Tensor]


class MotionGPT(nn.Module):
    """Causal transformer with action / length conditioning over (B, T, K) index grids.

    Args:
        num_codebooks, codebook_size: K and V of the VQ's product quantizer.
        num_actions: size of the label set.
        width: model width; num_layers, heads, head_dim (attention width heads x head_dim),
            ff_dim: the transformer; dropout: on the input, attention and residual branches.
        max_steps: longest sequence in latent steps (the position table covers it).
        max_frames: longest length in frames the length embedding covers.
        conditioning: 'token', 'sum' or 'concat'.
        head: 'autoregressive', 'independent' or 'flattened'.
        action_cond, length_cond: condition on the action, on the length.
        cond_dropout: probability, in training, of replacing the action by the null
            action (classifier-free guidance needs it to be positive).
        num_styles: size of the style set (filled in from the data's ``data.style_from``);
            0: no style condition. style_cond: condition on the style when there is one
            (false: the ablation without it). style_dropout: probability, in training,
            of replacing the style by the null style, drawn apart from the action's
            (guidance on the style, and "any style" at sampling, need it positive).
    """

    def __init__(
        self,
        num_codebooks: int,
        codebook_size: int,
        num_actions: int,
        width: int = 256,
        num_layers: int = 8,
        heads: int = 4,
        head_dim: int = 64,
        ff_dim: int = 1024,
        dropout: float = 0.2,
        max_steps: int = 512,
        max_frames: int = 1024,
        conditioning: str = "concat",
        head: str = "autoregressive",
        action_cond: bool = True,
        length_cond: bool = True,
        cond_dropout: float = 0.0,
        num_styles: int = 0,
        style_cond: bool = True,
        style_dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if head not in HEADS:
            raise ConfigError(f"model.prior.head must be one of {', '.join(HEADS)}, got {head!r}")
        if head != "flattened" and width % num_codebooks:
            raise ConfigError(
                f"model.prior.width={width} must be divisible by the {num_codebooks} codebooks "
                "(each index gets width / K of the input embedding)"
            )
        if not 0.0 <= cond_dropout < 1.0:
            raise ConfigError(f"model.prior.cond_dropout must be in [0, 1), got {cond_dropout}")
        if cond_dropout > 0 and not action_cond:
            raise ConfigError("model.prior.cond_dropout needs action_cond=true")
        if not 0.0 <= style_dropout < 1.0:
            raise ConfigError(f"model.prior.style_dropout must be in [0, 1), got {style_dropout}")
        num_styles = num_styles if style_cond else 0
        self.style_dropout = style_dropout if num_styles else 0.0
        self.num_codebooks, self.codebook_size = num_codebooks, codebook_size
        self.width = width
        self.max_steps = max_steps
        self.cond_dropout = cond_dropout
        self.flattened = head == "flattened"
        self.tokens_per_step = num_codebooks if self.flattened else 1
        self.max_positions = max_steps * self.tokens_per_step
        emb_dim = width if self.flattened else width // num_codebooks
        self.tok_emb = nn.Embedding(num_codebooks * codebook_size, emb_dim)
        self.register_buffer(
            "offsets", torch.arange(num_codebooks) * codebook_size, persistent=False
        )
        self.start = nn.Parameter(torch.zeros(width))
        self.pos_emb = nn.Parameter(torch.zeros(self.max_positions, width))
        self.cond = Conditioning(
            width, num_actions, max_frames, conditioning, action_cond, length_cond, num_styles
        )
        self.drop = nn.Dropout(dropout)
        self.blocks = TransformerBlock(
            num_layers, width, heads, head_dim, ff_dim, dropout, causal=True
        )
        self.ln_f = nn.LayerNorm(width)
        if head == "autoregressive":
            self.head = AutoregressiveHead(width, num_codebooks, codebook_size, emb_dim)
        elif head == "independent":
            self.head = IndependentHeads(width, num_codebooks, codebook_size)
        else:
            self.head = FlattenedHead(width, num_codebooks, codebook_size)
        self._init_weights(num_layers)

    @torch.no_grad()
    def _init_weights(self, num_layers: int, std: float = 0.02) -> None:
        for module in self.modules():
            if isinstance(module, nn.Linear | nn.Embedding):
                nn.init.normal_(module.weight, 0.0, std)
            if isinstance(module, nn.Linear) and module.bias is not None:
                nn.init.zeros_(module.bias)
        for p in (self.start, self.pos_emb):
            nn.init.normal_(p, 0.0, std)
        residual_std = std / math.sqrt(2 * num_layers)
        for layer in self.blocks.layers:
            nn.init.normal_(layer.attn.proj.weight, 0.0, residual_std)
            nn.init.normal_(layer.ff[2].weight, 0.0, residual_std)
        if isinstance(self.head, AutoregressiveHead):
            self.head.reset_extra(std)

    @property
    def num_actions(self) -> int:
        return self.cond.num_actions

    @property
    def max_frames(self) -> int:
        return self.cond.max_frames

    @property
    def num_styles(self) -> int:
        """The styles it is conditioned on (0: none)."""
        return self.cond.num_styles

    def condition(
        self,
        action: torch.Tensor | None,
        length: torch.Tensor | None,
        batch: int,
        drop: torch.Tensor | None = None,
        drop_style: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Condition embeddings (batch, n, width) of actions (B,) or (B, C) multi-hot (or
        condition ids with a style, :func:`~posegpt.models.conditioning.condition_ids`)
        and lengths (B,) in frames, or per position (batch, positions, n, width) of
        per-step actions (B, S) / (B, S, C); ``drop`` (B,) bool puts the null action where
        True, ``drop_style`` the null style."""
        cond = self.cond(action, length, batch, drop, drop_style)
        if cond.ndim == 4 and self.flattened:  # a position per codebook of every step
            cond = cond.repeat_interleave(self.tokens_per_step, dim=1)
        return cond

    def flat_tokens(self, indices: torch.Tensor) -> torch.Tensor:
        """(B, T, K) indices -> (B, T * K) ids of the flattened layout (codebook offsets added)."""
        return (indices + self.offsets).flatten(1)

    def _embed_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        if self.flattened:
            return self.tok_emb(tokens)
        return self.tok_emb(tokens + self.offsets).flatten(-2)

    def hidden(
        self,
        tokens: torch.Tensor,
        cond: torch.Tensor,
        first: int = 0,
        cache: KVCache | None = None,
    ) -> torch.Tensor:
        """Final hidden states (B, n + 1 - first, width) of positions first..n.

        ``tokens`` are the n known inputs: (B, n, K) index steps, or (B, n) flattened ids;
        position 0 holds the start token and position p > 0 the token p - 1. With a cache,
        ``first`` must be ``cache.length`` (the positions before it are stored).
        """
        n = tokens.shape[1]
        if n + 1 > self.max_positions:
            raise ValueError(
                f"MotionGPT: {n + 1} positions exceed model.prior.max_steps={self.max_steps}"
                + (f" x {self.tokens_per_step} codebooks" if self.flattened else "")
            )
        x = self._embed_tokens(tokens[:, max(first, 1) - 1 :])
        if first == 0:
            x = torch.cat([self.start.expand(x.shape[0], 1, -1), x], 1)
        x = self.cond.combine(x, self.pos_emb[first : n + 1], cond, first)
        return self.ln_f(self.blocks(self.drop(x), None, cache))

    def forward(
        self, indices: torch.Tensor, action: torch.Tensor | None, length: torch.Tensor | None
    ) -> torch.Tensor:
        """Teacher-forced logits (B, T, K, V) of a (B, T, K) index grid.

        In training, the action is replaced by the null action with probability
        ``cond_dropout``, and the style by the null style with probability
        ``style_dropout`` (drawn apart). Padded steps need no mask: attention is causal
        and they come last.
        """
        b, t, k = indices.shape
        drop = drop_style = None
        if self.training and self.cond_dropout > 0:
            drop = torch.rand(b, device=indices.device) < self.cond_dropout
        if self.training and self.style_dropout > 0:
            drop_style = torch.rand(b, device=indices.device) < self.style_dropout
        cond = self.condition(action, length, b, drop, drop_style)
        if self.flattened:
            h = self.hidden(self.flat_tokens(indices)[:, :-1], cond)
            return self.head(h.view(b, t, k, -1))
        h = self.hidden(indices[:, :-1], cond)
        return self.head(h, self.tok_emb(indices + self.offsets))

    def new_cache(self, steps: int, dtype: torch.dtype | None = None) -> KVCache:
        """A KV cache for decoding ``steps`` latent steps, its keys and values in ``dtype``
        (None: the model's). After :func:`~posegpt.models.fast_cpu.fast_decoding` the
        transformer's layers of each step run in it too (bfloat16: faster on the CPU, the
        logits close to float32's but not equal)."""
        return self.blocks.new_cache(steps * self.tokens_per_step, dtype)

    def next_indices(
        self, grid: torch.Tensor, cond: torch.Tensor, cache: KVCache | None, pick: Picker
    ) -> torch.Tensor:
        """The K indices (B, K) of the step after ``grid`` (B, t, K), drawn by ``pick``.

        ``pick`` maps logits (B, V), or (B, K, V) for independent heads, to indices of
        the same leading shape. With a cache, only the positions it lacks are computed
        (each call adds the previous step's); without one, everything is recomputed.
        """
        b, k_total = grid.shape[0], self.num_codebooks
        out = grid.new_empty(b, k_total)
        if self.flattened:
            flat = self.flat_tokens(grid)
            for k in range(k_total):
                tokens = flat if k == 0 else torch.cat([flat, out[:, :k] + self.offsets[:k]], 1)
                first = cache.length if cache is not None else 0
                h = self.hidden(tokens, cond, first, cache)[:, -1]
                out[:, k] = pick(self.head.codebook_logits(h, k))
            return out
        first = cache.length if cache is not None else 0
        base = self.head.base(self.hidden(grid, cond, first, cache)[:, -1])
        if not self.head.autoregressive:
            return pick(base)
        for k in range(k_total):
            prev = self.tok_emb(out[:, :k] + self.offsets[:k])
            out[:, k] = pick(self.head.codebook_logits(base, prev, k))
        return out
