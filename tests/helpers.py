"""Callbacks the tests inject into runs through the config (``+callbacks.x._target_=...``),
assertion helpers, and the notebook runner."""

from __future__ import annotations

import contextlib
import json
import os
import re
from collections.abc import Iterator
from pathlib import Path

import lightning as L
import pytest

from posegpt.errors import find_user_error


class Interrupt(L.Callback):
    """Stop a run with an error at the start of batch ``batch`` of epoch ``epoch``."""

    def __init__(self, epoch: int, batch: int = 1) -> None:
        self.epoch, self.batch = epoch, batch

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.current_epoch == self.epoch and batch_idx == self.batch:
            raise RuntimeError("interrupted by the test")


class RecordIndices(L.Callback):
    """Write the clip indices each rank trains on to ``<dir>/indices_rank<r>.json``."""

    def __init__(self, out_dir: str) -> None:
        self.out_dir = out_dir
        self.seen: list[int] = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self.seen.extend(batch.index.tolist())

    def on_train_end(self, trainer, pl_module) -> None:
        path = Path(self.out_dir) / f"indices_rank{trainer.global_rank}.json"
        path.write_text(json.dumps({"world_size": trainer.world_size, "indices": self.seen}))


@contextlib.contextmanager
def raises_user_error(kind: type, match: str) -> Iterator[None]:
    """Expect the user error ``kind`` with a message matching ``match``, also when Hydra's
    instantiate wraps it (as the CLI finds it)."""
    with pytest.raises(Exception) as info:
        yield
    error = find_user_error(info.value)
    assert isinstance(error, kind), repr(info.value)
    assert re.search(match, str(error)), str(error)


def execute_notebook(path: Path, env: dict[str, str], timeout: int = 240):
    """Run the notebook at ``path`` top to bottom in a fresh kernel, from its own folder
    (as Jupyter runs it), with the environment variables ``env`` on top of this process's
    and this checkout's ``src`` first on PYTHONPATH; the executed notebook (a cell that
    raises fails the test, naming the cell)."""
    import nbformat
    from nbclient import NotebookClient

    src = str(Path(__file__).resolve().parents[1] / "src")
    path_var = os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH")) if p)
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3")
    client.execute(cwd=str(path.parent), env={**os.environ, "PYTHONPATH": path_var, **env})
    return nb
