"""Showing rendered animations inline in a Jupyter notebook."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def gif_grid_html(
    paths: Sequence[str | Path], captions: Sequence[str] | None = None, columns: int = 4
) -> str:
    """HTML of GIF files side by side, ``columns`` a row, each embedded (base64) with its
    caption below, so the notebook keeps the animations without the files."""
    captions = [Path(p).stem for p in paths] if captions is None else list(captions)
    if len(captions) != len(paths):
        raise ValueError(f"gif_grid: {len(paths)} GIFs but {len(captions)} captions")
    if columns < 1:
        raise ValueError(f"gif_grid: columns must be at least 1, got {columns}")
    cells = []
    for path, caption in zip(paths, captions, strict=True):
        data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
        cells.append(
            '<figure style="margin:4px;text-align:center">'
            f'<img src="data:image/gif;base64,{data}" style="max-width:100%"/>'
            f'<figcaption style="font-size:12px">{html.escape(caption)}</figcaption></figure>'
        )
    style = f"display:grid;grid-template-columns:repeat({columns},1fr);gap:4px"
    return f'<div style="{style}">{"".join(cells)}</div>'


def gif_grid(
    paths: Sequence[str | Path], captions: Sequence[str] | None = None, columns: int = 4
) -> Any:
    """An ``IPython.display.HTML`` of :func:`gif_grid_html`: a notebook cell ending with it
    shows the animations (IPython comes with the notebook's kernel, not with this library)."""
    from IPython.display import HTML

    return HTML(gif_grid_html(paths, captions, columns))
