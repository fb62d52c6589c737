"""Codebook figures and inline animations: the PCA against an eigendecomposition, the
figures' panels, the GIF grid's HTML."""

import base64

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from posegpt.viz.codebook import pca_2d, plot_embeddings, plot_usage
from posegpt.viz.notebook import gif_grid, gif_grid_html


def test_pca_2d_matches_the_covariance_eigenvectors():
    torch.manual_seed(0)
    x = torch.randn(200, 5) * torch.tensor([5.0, 3.0, 1.0, 0.5, 0.1]) + 7.0
    coords, explained = pca_2d(x)
    centred = (x - x.mean(0)).double().numpy()
    values, vectors = np.linalg.eigh(np.cov(centred, rowvar=False))
    order = np.argsort(values)[::-1]
    reference = centred @ vectors[:, order[:2]]
    # each axis up to its sign
    for axis in range(2):
        sign = np.sign(reference[:, axis] @ coords[:, axis].numpy())
        np.testing.assert_allclose(coords[:, axis].numpy(), sign * reference[:, axis], atol=1e-4)
    np.testing.assert_allclose(explained.numpy(), values[order[:2]] / values.sum(), rtol=1e-4)
    flat, share = pca_2d(torch.arange(6.0)[:, None])  # one dimension: the second axis is 0
    assert flat.shape == (6, 2) and (flat[:, 1] == 0).all() and share.tolist() == [1.0, 0.0]


def test_codebook_figures_have_one_panel_per_codebook():
    counts = torch.tensor([[4.0, 0.0, 2.0, 2.0], [8.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    fig = plot_usage(counts)
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == [
        "codebook 0: perplexity 2.8/4, 1 dead",
        "codebook 1: perplexity 1.0/4, 3 dead",
        "codebook 2: perplexity 4.0/4, 0 dead",
    ]
    plt.close(fig)
    fig = plot_embeddings(torch.randn(3, 4, 2), counts)
    assert sum("codebook" in ax.get_title() for ax in fig.axes) == 3
    plt.close(fig)
    with pytest.raises(ValueError, match="disagree on"):
        plot_embeddings(torch.randn(2, 4, 2), counts)


def test_gif_grid_embeds_every_gif_with_its_caption(tmp_path):
    paths = []
    for i in range(3):
        paths.append(tmp_path / f"sample_{i}.gif")
        paths[-1].write_bytes(b"GIF89a" + bytes([i]))
    html = gif_grid_html(paths, ["walk", "<jump>", "run"], columns=2)
    assert html.count("data:image/gif;base64,") == 3
    assert base64.b64encode(b"GIF89a\x01").decode() in html
    assert "&lt;jump&gt;" in html and "repeat(2,1fr)" in html
    assert "sample_2" in gif_grid_html(paths)  # default captions: the file names
    assert gif_grid(paths).data == gif_grid_html(paths)
    with pytest.raises(ValueError, match="3 GIFs but 1 captions"):
        gif_grid_html(paths, ["walk"])
    with pytest.raises(ValueError, match="columns"):
        gif_grid_html(paths, columns=0)
