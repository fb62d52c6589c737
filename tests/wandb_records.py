"""Read what an offline wandb run wrote: the records of its ``run-<id>.wandb`` file.

wandb 0.31 ships no Python reader of its run files (its sync is in Go), and an offline
run leaves its config and summary only there. The file is a log of 32 KiB blocks, after a
7-byte header (``:W&B``, magic, version); a record is a 7-byte header (CRC-32, length,
type: full, first, middle, last) and a piece of a protobuf ``Record``.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

BLOCK = 32768
HEADER = 7
FULL, LAST = 1, 4


def records(path: Path) -> list[Any]:
    """The protobuf Records of a ``.wandb`` file, in order."""
    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    assert data[:4] == b":W&B", f"{path}: not a wandb run file"
    out, pos, pieces = [], HEADER, b""
    while pos + HEADER <= len(data):
        left = BLOCK - pos % BLOCK
        if left < HEADER:  # a block's tail too short for a header is padding
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + HEADER])
        pieces += data[pos + HEADER : pos + HEADER + length]
        pos += HEADER + length
        if kind in (FULL, LAST):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pieces)
            out.append(record)
            pieces = b""
    return out


def _key(item: Any) -> tuple[str, ...]:
    return tuple(item.nested_key) if item.nested_key else (item.key,)


def _put(tree: dict, key: tuple[str, ...], value: Any) -> None:
    for part in key[:-1]:
        tree = tree.setdefault(part, {})
    tree[key[-1]] = value


@dataclass
class OfflineRun:
    """An offline run's folder and what its run file holds."""

    folder: Path
    run: Any = None  # the RunRecord (group, display name, job type, notes)
    config: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    history: list[dict[str, Any]] = field(default_factory=list)

    def media(self, kind: str) -> list[Path]:
        """The files wandb copied into the run's ``files/media/<kind>/``."""
        return sorted(p for p in (self.folder / "files" / "media" / kind).rglob("*") if p.is_file())

    def scalar_keys(self) -> set[str]:
        """Every history key that was logged as a number (wandb's own ``_`` keys left out)."""
        return {
            key
            for row in self.history
            for key, value in row.items()
            if not key.startswith("_") and isinstance(value, int | float)
        }


def read_offline_run(folder: Path) -> OfflineRun:
    """The run record, config, final summary and history rows of an offline run folder."""
    (path,) = folder.glob("run-*.wandb")
    run = OfflineRun(folder)
    for record in records(path):
        kind = record.WhichOneof("record_type")
        if kind == "run":
            run.run = record.run
            for item in record.run.config.update:
                run.config[item.key] = json.loads(item.value_json)
        elif kind == "config":
            for item in record.config.update:
                run.config[item.key] = json.loads(item.value_json)
        elif kind == "summary":
            for item in record.summary.update:
                _put(run.summary, _key(item), json.loads(item.value_json))
            for item in record.summary.remove:
                run.summary.pop(_key(item)[0], None)
        elif kind == "history":
            row: dict[str, Any] = {}
            for item in record.history.item:
                _put(row, _key(item), json.loads(item.value_json))
            run.history.append(row)
    return run
