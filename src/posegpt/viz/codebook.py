"""Codebook figures: how often each code is used, and where the codes lie (2-D PCA).

Both take per-codebook code counts (K, V), e.g. from
:func:`posegpt.metrics.codebook.count_codes`, and return matplotlib figures.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.figure import Figure

from posegpt.models.quantizer import codebook_perplexity


def pca_2d(vectors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Project vectors (N, d) on their two principal axes: coordinates (N, 2) and the
    fraction of the variance each axis explains (2,). With d = 1 the second axis is 0."""
    x = vectors.double() - vectors.double().mean(0)
    _, s, vh = torch.linalg.svd(x, full_matrices=False)
    coords = x @ vh[:2].T
    variance = s.pow(2)
    explained = variance[:2] / variance.sum().clamp(min=1e-12)
    if coords.shape[1] < 2:
        coords = torch.cat([coords, coords.new_zeros(len(coords), 2 - coords.shape[1])], 1)
        explained = torch.cat([explained, explained.new_zeros(2 - len(explained))])
    return coords.float(), explained.float()


def _grid(k: int, width: float) -> tuple[Figure, np.ndarray]:
    cols = min(k, 4)
    rows = -(-k // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, 3.2 * rows), squeeze=False)
    axes = axes.ravel()
    for ax in axes[k:]:
        ax.set_axis_off()
    return fig, axes


def plot_usage(counts: torch.Tensor) -> Figure:
    """One bar chart per codebook of counts (K, V) by code id; each title gives its
    perplexity (V: all codes equally used) and its dead codes (never picked)."""
    counts = counts.detach().cpu().double()
    k, v = counts.shape
    perplexity = codebook_perplexity(counts)
    fig, axes = _grid(k, 4.5)
    for i, ax in enumerate(axes[:k]):
        dead = int((counts[i] == 0).sum())
        ax.bar(np.arange(v), counts[i].numpy(), width=1.0, color="#1f77b4")
        ax.set_title(f"codebook {i}: perplexity {perplexity[i]:.1f}/{v}, {dead} dead", fontsize=9)
        ax.set_xlabel("code")
        ax.set_ylabel("count")
        ax.set_xlim(-0.5, v - 0.5)
    fig.tight_layout()
    return fig


def plot_embeddings(codebook: torch.Tensor, counts: torch.Tensor) -> Figure:
    """The codes of each codebook (K, V, d) in that codebook's 2-D PCA, coloured by
    log(1 + count) from counts (K, V); codes never picked are grey crosses."""
    codebook = codebook.detach().cpu()
    counts = counts.detach().cpu().double()
    if codebook.shape[:2] != counts.shape:
        raise ValueError(
            f"plot_embeddings: codebook {tuple(codebook.shape)} and counts "
            f"{tuple(counts.shape)} disagree on (K, V)"
        )
    k = codebook.shape[0]
    fig, axes = _grid(k, 4.0)
    colour = torch.log1p(counts)
    top = float(colour.max()) or 1.0
    for i, ax in enumerate(axes[:k]):
        coords, explained = pca_2d(codebook[i])
        used = counts[i] > 0
        ax.scatter(*coords[~used].T, marker="x", color="#999999", s=18, label="dead")
        points = ax.scatter(
            *coords[used].T, c=colour[i][used], cmap="viridis", vmin=0, vmax=top, s=22
        )
        ax.set_title(
            f"codebook {i} (PCA: {100 * explained[0]:.0f}% + {100 * explained[1]:.0f}%)",
            fontsize=9,
        )
        ax.set_xticks([])
        ax.set_yticks([])
        if not used.all():
            ax.legend(loc="best", fontsize=7)
    fig.colorbar(points, ax=list(axes[:k]), label="log(1 + count)", shrink=0.8)
    return fig
