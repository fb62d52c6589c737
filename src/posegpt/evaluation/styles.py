"""The style figures of the generation protocol: how well a set's motions show the style
they were asked for, scored by a style classifier (``python train.py stage=classifier
data.target=style``) as the action figures are by the action classifier.

For a set of motions with target styles (the real draw's, which a style-conditioned prior
is asked for) and the style evaluator's features and logits of them:

- ``style_accuracy``: the fraction whose predicted style is the target;
- ``style_fid``: the Frechet distance of their style features to the first real draw's;
- per style, the FID of its motions' style features to the first real draw's of that
  style (``per_style_fid``, a style with fewer than :data:`MIN_PER_STYLE` motions on
  either side is left out);
- per (action, style) cell, the motions, and those whose action and style are
  recognised (counts summed over the repetitions: :func:`cell_table`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from posegpt.metrics.fid import FrechetDistance

# motions of a style needed on both sides for its FID
MIN_PER_STYLE = 8


def frechet(features: torch.Tensor, reference: torch.Tensor) -> float:
    """The Frechet distance between two sets of features (N, D), (M, D)."""
    fid = FrechetDistance(num_features=features.shape[1])
    fid.update(reference, real=True)
    fid.update(features, real=False)
    return float(fid.compute())


def style_scores(
    features: torch.Tensor,
    logits: torch.Tensor,
    style: torch.Tensor,
    reference: torch.Tensor,
    reference_style: torch.Tensor,
    action: torch.Tensor,
    action_logits: torch.Tensor,
    num_actions: int,
) -> tuple[dict[str, float], dict[int, float], np.ndarray]:
    """One set's style figures: ``{style_accuracy, style_fid}``, the FID per style id, and
    the (num_actions, num_styles, 3) counts of each cell (motions, action recognised,
    style recognised).

    features / logits: the style evaluator's of the set; style (N,) its target styles
    (-1, any style: left out);
    reference / reference_style: the first real draw's style features and styles;
    action (N,) the target actions and action_logits the action evaluator's logits.
    """
    num_styles = logits.shape[1]
    keep = style >= 0  # -1: motions made for any style have no target
    features, logits, style = features[keep], logits[keep], style[keep]
    action, action_logits = action[keep], action_logits[keep]
    style_hit = logits.argmax(1) == style
    action_hit = action_logits.argmax(1) == action
    scores = {
        "style_accuracy": float(style_hit.float().mean()),
        "style_fid": frechet(features, reference),
    }
    per_style = {}
    for s in range(num_styles):
        mine, theirs = style == s, reference_style == s
        if int(mine.sum()) >= MIN_PER_STYLE and int(theirs.sum()) >= MIN_PER_STYLE:
            per_style[s] = frechet(features[mine], reference[theirs])
    cells = np.zeros((num_actions, num_styles, 3), dtype=np.int64)
    index = (action.long().numpy(), style.long().numpy())
    np.add.at(cells[..., 0], index, 1)
    np.add.at(cells[..., 1], index, action_hit.numpy().astype(np.int64))
    np.add.at(cells[..., 2], index, style_hit.numpy().astype(np.int64))
    return scores, per_style, cells


def cell_table(
    cells: np.ndarray, action_names: Sequence[str], style_names: Sequence[str]
) -> dict[str, dict[str, dict[str, float]]]:
    """Summed cell counts (A, S, 3) -> ``{action: {style: {motions, action_accuracy,
    style_accuracy}}}`` (cells without motions left out)."""
    table: dict[str, dict[str, dict[str, float]]] = {}
    for a, action in enumerate(action_names):
        for s, style in enumerate(style_names):
            n, action_hits, style_hits = (int(v) for v in cells[a, s])
            if n:
                table.setdefault(action, {})[style] = {
                    "motions": n,
                    "action_accuracy": action_hits / n,
                    "style_accuracy": style_hits / n,
                }
    return table
