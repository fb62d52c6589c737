"""Preparation of the real datasets: publisher files -> one compact, validated clip cache.

:class:`PreparedDataModule` is the base of ``data=humanact12 | babel | grab``. A subclass
says which settings shape its clips (:meth:`~PreparedDataModule.settings`) and how to read
the publisher's files (:meth:`~PreparedDataModule.build`); the base does the rest, once:

- the cache ``<cache_dir>/<dataset>-<settings hash>.npz`` holds every split's clips at
  ``data.fps``, written atomically (an interrupted preparation leaves no half cache);
- it stores a manifest of every source file and folder it read or looked for (size and
  modification time, or absent), so adding, changing or removing a source rebuilds it,
  as changing a setting (another hash, another file) or the preparation code does;
- bad input stops with one line naming the file and the problem, or with
  ``data.on_bad=skip`` is skipped and counted; input that is fine but gives no clip
  (BABEL segments without a known label, say) is dropped and counted in any case;
- ``<cache_dir>/summary.json`` lists per split the clips kept and what was skipped or
  dropped, by reason, with example names, clips per tag value (a mocap clip's style) and
  the clips with per-frame labels; long runs log their progress.

``prepare_data`` runs it (Lightning calls it on rank 0); ``load_split`` reads the cache
(and prepares first when it is missing or stale, for use outside a Trainer).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator, Sequence
from functools import cache
from pathlib import Path
from typing import Any, TypeVar

from posegpt.data.clips import (
    Clip,
    SkipReport,
    fingerprint,
    floored,
    load_clips,
    read_cache_meta,
    save_clips,
    tag_counts,
    validate_clips,
)
from posegpt.data.datamodule import SPLITS, MotionDataModule
from posegpt.errors import BadInputError, ConfigError

log = logging.getLogger(__name__)

T = TypeVar("T")

CACHE_VERSION = 1
PROGRESS_EVERY_S = 5.0


class SourceProblem(Exception):
    """A source file or record that gives no clip: a short ``reason`` (how it is counted)
    and a ``message`` saying what is wrong with it."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason
        self.message = message


def file_state(path: Path) -> list[int] | None:
    """[size, mtime_ns] of a file or folder, or None when it is absent."""
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns]


class Preparation:
    """What one preparation run has seen: per-split reports and the source manifest."""

    def __init__(self, dataset: str, on_bad: str) -> None:
        self.dataset = dataset
        self.on_bad = on_bad
        self.reports: dict[str, SkipReport] = {split: SkipReport() for split in SPLITS}
        self.manifest: dict[str, list[int] | None] = {}

    def record(self, path: Path) -> bool:
        """Note a source path (file or folder, present or not); True when it exists."""
        state = file_state(path)
        self.manifest[str(path)] = state
        return state is not None

    def bad(self, split: str, name: str, problem: SourceProblem) -> None:
        """Bad input: raise naming it (data.on_bad=error) or count it (skip)."""
        if self.on_bad == "error":
            raise BadInputError(
                f"{name}: {problem.message} (set data.on_bad=skip to skip and count such input)"
            )
        self.reports[split].add(problem.reason, name)

    def drop(self, split: str, name: str, reason: str) -> None:
        """Input that is fine but gives no clip (no known label, too short a segment)."""
        self.reports[split].add(reason, name)

    def progress(self, items: Iterable[T], total: int, what: str) -> Iterator[T]:
        """Iterate, logging how far it got every few seconds on long runs."""
        start = last = time.perf_counter()
        for done, item in enumerate(items, 1):
            yield item
            now = time.perf_counter()
            if now - last >= PROGRESS_EVERY_S and done < total:
                rate = done / (now - start)
                log.info(
                    "%s: %d/%d %s (%.0f%%), %.1f/s, about %.0f s left",
                    self.dataset,
                    done,
                    total,
                    what,
                    100.0 * done / total,
                    rate,
                    (total - done) / rate,
                )
                last = now


def write_json_atomically(path: Path, payload: dict) -> None:
    """Write ``payload`` as JSON to ``path`` through a temporary file (never half a file)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f, indent=2)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


class PreparedDataModule(MotionDataModule):
    """A dataset read from the publisher's files through a prepared clip cache.

    Args:
        root: the dataset folder (``data.root``).
        cache_dir: where the cache and ``summary.json`` go (``data.cache_dir``).
        num_classes: the size of one of the dataset's class sets (:meth:`classes_for`).
        class_names: None, or exactly that class set's names.
        **kwargs: the :class:`MotionDataModule` arguments.
    """

    dataset_name = "dataset"

    def __init__(
        self,
        *,
        root: str,
        cache_dir: str,
        num_classes: int,
        class_names: Sequence[str] | None = None,
        **kwargs: Any,
    ) -> None:
        names = self.classes_for(num_classes)
        if class_names is not None and list(class_names) != names:
            raise ConfigError(
                f"data.class_names must be the names of {self.dataset_name}'s {num_classes} "
                f"classes ({', '.join(names[:3])}, ...): leave it to its default, "
                f"${{class_names:{self.dataset_name},${{data.num_classes}}}}"
            )
        super().__init__(num_classes=num_classes, class_names=names, **kwargs)
        if self.on_bad not in ("error", "skip"):  # before any input is judged by it
            raise ConfigError(f"data.on_bad must be 'error' or 'skip', got {self.on_bad!r}")
        self.root = Path(root).expanduser()
        self.cache_dir = Path(cache_dir).expanduser()
        self._ready = False

    @staticmethod
    def classes_for(num_classes: int) -> list[str]:
        """The class names of the class set of that size (ConfigError for other sizes)."""
        raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        """Everything besides the source files that changes the prepared clips."""
        return {
            "fps": self.fps,
            "min_frames": self.min_frames,
            "num_classes": self.num_classes,
            "on_bad": self.on_bad,
        }

    def build(self, prep: Preparation) -> dict[str, list[Clip]]:
        """Read the publisher's files into clips per split (at ``self.fps``), reporting bad
        input through ``prep.bad``, drops through ``prep.drop`` and sources through
        ``prep.record``."""
        raise NotImplementedError(f"{type(self).__name__} must implement build")

    def require_root(self, what: str) -> None:
        """Stop with a clear message when ``data.root`` is not a folder."""
        if not self.root.is_dir():
            raise BadInputError(
                f"data.root={self.root}: no such folder; it should hold {what} "
                "(see the Datasets section of README.md)"
            )

    @property
    def cache_path(self) -> Path:
        """Named by the settings; a cache made by other code is rebuilt in its place."""
        settings = {k: v for k, v in self._full_settings().items() if k != "code"}
        return self.cache_dir / f"{self.dataset_name}-{fingerprint(settings)}.npz"

    @property
    def summary_path(self) -> Path:
        return self.cache_dir / "summary.json"

    def _full_settings(self) -> dict[str, Any]:
        return {
            "dataset": self.dataset_name,
            "version": CACHE_VERSION,
            "code": self.code_digest(),
            "root": str(self.root.resolve()),
            **self.settings(),
        }

    def code_digest(self) -> str:
        """Hash of the code that makes the clips (:meth:`code_files` and ``_CLIP_CODE``)."""
        return _code_digest(tuple(self.code_files()))

    def summary_notes(self) -> dict[str, Any]:
        """What ``summary.json`` reports besides the splits (none here)."""
        return {}

    def code_files(self) -> list[str]:
        """The source files besides ``_CLIP_CODE`` whose output the clips hold: the
        modules of this class and of the dataset classes it builds on."""
        return [
            sys.modules[cls.__module__].__file__
            for cls in type(self).__mro__
            if issubclass(cls, PreparedDataModule) and cls is not PreparedDataModule
        ]

    def _cached_meta(self) -> dict | None:
        """The cache's meta when the cache exists and matches the settings and sources."""
        meta = read_cache_meta(self.cache_path)
        if meta is None or meta.get("settings") != json.loads(json.dumps(self._full_settings())):
            return None
        for path, state in meta.get("manifest", {}).items():
            if file_state(Path(path)) != state:
                log.info(
                    "%s: %s changed since the cache was made; rebuilding", self.dataset_name, path
                )
                return None
        return meta

    def prepare_data(self) -> None:
        """Build the cache unless an up-to-date one exists; write ``summary.json``."""
        if self._ready:
            return
        meta = self._cached_meta()
        if meta is None:
            meta = self._prepare()
        elif not self.summary_path.exists() or _summary_cache(self.summary_path) != str(
            self.cache_path
        ):
            write_json_atomically(self.summary_path, meta["summary"])
        self._ready = True

    def _prepare(self) -> dict:
        start = time.perf_counter()
        log.info("%s: preparing %s into %s", self.dataset_name, self.root, self.cache_path)
        prep = Preparation(self.dataset_name, self.on_bad)
        raw = self.build(prep)
        clips: list[Clip] = []
        splits: list[str] = []
        per_split = {}
        for split in SPLITS:
            kept, report = validate_clips(
                raw.get(split, []),
                num_classes=self.num_classes,
                min_frames=self.min_frames,
                multi_label=self.multi_label,
                on_bad=self.on_bad,
                source=f"{self.dataset_name} {split} ({self.root})",
            )
            prep.reports[split].merge(report)
            kept = [floored(clip) for clip in kept]
            clips.extend(kept)
            splits.extend([split] * len(kept))
            per_split[split] = {
                "kept": len(kept),
                "frames": sum(c.num_frames for c in kept),
                "skipped": dict(prep.reports[split].counts.most_common()),
                "examples": prep.reports[split].examples,
            }
            frame_labeled = sum(c.frame_labels is not None for c in kept)
            if frame_labeled:
                per_split[split]["frame_labeled"] = frame_labeled
            tags = tag_counts(kept)
            if tags:
                per_split[split]["tags"] = tags
        if not clips:
            raise BadInputError(
                f"{self.dataset_name}: no usable clip under data.root={self.root} "
                f"({'; '.join(f'{s}: {prep.reports[s].summary()}' for s in SPLITS)})"
            )
        summary = {
            "dataset": self.dataset_name,
            "root": str(self.root),
            "cache": str(self.cache_path),
            "fps": self.fps,
            "seconds": round(time.perf_counter() - start, 2),
            "splits": per_split,
            **self.summary_notes(),
        }
        meta = {"settings": self._full_settings(), "manifest": prep.manifest, "summary": summary}
        save_clips(self.cache_path, clips, splits, meta)
        write_json_atomically(self.summary_path, summary)
        log.info(
            "%s: prepared in %.1f s -> %s (%s)",
            self.dataset_name,
            summary["seconds"],
            self.cache_path,
            "; ".join(
                f"{s}: {per_split[s]['kept']} clips, {prep.reports[s].summary()}" for s in SPLITS
            ),
        )
        return meta

    def load_split(self, split: str) -> list[Clip]:
        self.prepare_data()
        return load_clips(self.cache_path, split)


# Besides the dataset's own module, the code whose output the prepared clips hold: the
# AMASS conversion, this file, clip validation, the safe unpickler, and the body helpers
# (rotations, forward kinematics, resampling, the frame changes, the skeleton the root
# translation uses).
_CLIP_CODE = (
    "posegpt/data/amass.py",
    "posegpt/data/preparation.py",
    "posegpt/data/clips.py",
    "posegpt/data/safe_pickle.py",
    "posegpt/body/rotations.py",
    "posegpt/body/kinematics.py",
    "posegpt/body/transforms.py",
    "posegpt/body/skeleton.py",
    "posegpt/body/assets/smpl_skeleton.json",
)


@cache
def _code_digest(module_files: tuple[str, ...]) -> str:
    """Hash of the code that makes the clips (the dataset's modules and ``_CLIP_CODE``), so
    a new version of it rebuilds the caches of the old one."""
    package_root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for path in (*map(Path, module_files), *(package_root / name for name in _CLIP_CODE)):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _summary_cache(path: Path) -> str | None:
    try:
        return json.loads(path.read_text()).get("cache")
    except (OSError, ValueError):
        return None
