"""The notebooks run top to bottom on the session's tiny checkpoints, and git holds them
without outputs.

Every ``notebooks/*.ipynb`` is either fed here (``FEEDS``: the environment variables it
reads, from session fixtures, and what its run must show) or named in
``EXECUTED_ELSEWHERE`` with the test file that runs it; a notebook in neither fails
:func:`test_every_notebook_is_executed`, so none goes unexecuted.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import nbformat
import pytest

from posegpt.utils.strip_notebooks import needs_stripping, stripped
from tests.conftest import ROOT
from tests.helpers import execute_notebook

NOTEBOOKS = ROOT / "notebooks"

# Notebooks another test file executes (it feeds them its own artifacts), by name: the
# path of that file from the repository root, which must mention the notebook. The
# sweep-analysis notebook (POSEGPT_MULTIRUN_DIR) belongs here, with the sweep tests.
EXECUTED_ELSEWHERE: dict[str, str] = {
    "sweep_analysis.ipynb": "tests/integration/test_sweeps.py",
}


def outputs(nb: nbformat.NotebookNode) -> tuple[str, list[dict]]:
    """All text a run printed (streams and plain-text results) and its rich outputs."""
    text, rich = [], []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.output_type == "stream":
                text.append(out.text)
            elif out.output_type in ("display_data", "execute_result"):
                rich.append(out.data)
    return "".join(text), rich


def check_quickstart(nb: nbformat.NotebookNode, out: Path) -> None:
    text, rich = outputs(nb)
    assert "12 actions: ['walk', 'run'" in text and "12 motions of 8 frames" in text
    gifs = sorted(p.name for p in out.glob("sample_*.gif"))
    assert len(gifs) == 12 and gifs[0] == "sample_000_walk.gif", gifs
    assert (out / "samples.npz").is_file()
    shown = [d["text/html"] for d in rich if "text/html" in d]
    assert len(shown) == 1 and shown[0].count("data:image/gif;base64,") == 12
    assert ">bow</figcaption>" in shown[0]


def check_codebook(nb: nbformat.NotebookNode, out: Path) -> None:
    text, rich = outputs(nb)
    # fed through the fallback: no POSEGPT_VQ_CKPT, the newest run under POSEGPT_LOG_DIR
    assert "POSEGPT_VQ_CKPT is unset: using the newest stage=vq run under" in text
    assert "2 codebooks of 64 codes" in text
    assert "codebook 0: perplexity" in text and "codebook 1: perplexity" in text
    assert "MPJPE" in text
    assert sum("image/png" in d for d in rich) == 2  # usage, embeddings
    shown = [d["text/html"] for d in rich if "text/html" in d]
    assert len(shown) == 1 and shown[0].count("data:image/gif;base64,") == 1
    assert (out / "reconstruction.gif").is_file()


@dataclass
class Feed:
    """What a notebook needs: ``env`` maps a fixture getter (name -> value) to the
    environment variables it reads; ``check`` asserts on the executed notebook and its
    output folder."""

    env: Callable[[Callable[[str], Any]], dict[str, str]]
    check: Callable[[nbformat.NotebookNode, Path], None]


FEEDS: dict[str, Feed] = {
    "quickstart.ipynb": Feed(
        lambda fixture: {
            "POSEGPT_PRIOR_CKPT": str(fixture("scored_prior")[0] / "checkpoints" / "last.ckpt"),
            "POSEGPT_SAMPLE_FRAMES": "8",
        },
        check_quickstart,
    ),
    "codebook.ipynb": Feed(
        lambda fixture: {"POSEGPT_LOG_DIR": str(fixture("tiny_vq_ckpt").parents[2])},
        check_codebook,
    ),
}


def committed_notebooks() -> list[Path]:
    return sorted(NOTEBOOKS.glob("*.ipynb"))


def test_every_notebook_is_executed():
    names = {p.name for p in committed_notebooks()}
    assert {"quickstart.ipynb", "codebook.ipynb"} <= names
    unfed = names - set(FEEDS) - set(EXECUTED_ELSEWHERE)
    assert not unfed, f"no test executes {sorted(unfed)}: add it to FEEDS or EXECUTED_ELSEWHERE"
    assert set(FEEDS) <= names, f"FEEDS names missing notebooks: {sorted(set(FEEDS) - names)}"
    assert not set(FEEDS) & set(EXECUTED_ELSEWHERE)
    for name, test_file in EXECUTED_ELSEWHERE.items():
        assert name in (ROOT / test_file).read_text(), f"{test_file} does not run {name}"


# the codebook notebook (15 s) runs with `make test-all`: the default suite keeps to its
# 10 minutes on 2 cores
@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.slow) if n == "codebook.ipynb" else n
        for n in sorted(FEEDS)
    ],
)
def test_notebook_runs_top_to_bottom(name, request, tmp_path, monkeypatch):
    feed = FEEDS[name]
    for var in ("POSEGPT_PRIOR_CKPT", "POSEGPT_VQ_CKPT", "POSEGPT_LOG_DIR"):
        monkeypatch.delenv(var, raising=False)  # only what the feed sets
    env = {
        "WANDB_MODE": "disabled",
        "POSEGPT_LOG_DIR": str(tmp_path / "no_logs"),
        "POSEGPT_NOTEBOOK_OUT": str(tmp_path / "out"),
        **feed.env(request.getfixturevalue),
    }
    path = NOTEBOOKS / name
    nb = execute_notebook(path, env)
    feed.check(nb, tmp_path / "out")
    # what git holds is this run, stripped
    assert stripped(nb) == nbformat.read(path, as_version=4)


@pytest.mark.parametrize("path", committed_notebooks(), ids=lambda p: p.name)
def test_committed_notebooks_are_stripped(path):
    nbformat.validate(nbformat.read(path, as_version=4))
    assert not needs_stripping(path), f"{path} holds outputs: make strip-notebooks"
