"""File names from class names: slugs, and the files sample.py and the sample videos write
for BABEL's names with '/' and for a long multi-label name."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from posegpt.data.babel import BABEL_CLASSES
from posegpt.utils.filenames import MAX_SLUG_LENGTH, slug, unique_slugs
from posegpt.viz import callbacks
from posegpt.viz.callbacks import SampleVideos
from posegpt.viz.samples import Motions, write_motions

BABEL_60 = list(BABEL_CLASSES[:60])
SLASHED = "interact with/use object"
EVERY_LABEL = "+".join(BABEL_60)  # a multi-hot sample with all 60 labels: ~900 bytes


def test_slugs_are_safe_bounded_and_keep_long_names_apart():
    assert slug("walk") == "walk"
    assert slug(SLASHED) == "interact-with-use-object"
    assert slug("move up/down incline") == "move-up-down-incline"
    assert slug(" Café: ../../etc ") == "Cafe-etc"
    assert slug("walk+t pose") == "walk+t-pose"
    assert slug("v1.5") == "v1-5"  # no '.': a suffix added after is the only one
    assert len(slug("../")) == 8 and slug("../") != slug("//")  # nothing left: a digest
    long = slug(EVERY_LABEL)
    assert len(long) <= MAX_SLUG_LENGTH and long.startswith("walk+stand+hand-movements+turn+")
    assert slug(EVERY_LABEL[:-1]) != long  # cut to the same head, told apart by the digest
    assert len(slug(EVERY_LABEL, max_length=20)) == 20
    with pytest.raises(ValueError, match="max_length"):
        slug("walk", max_length=8)
    assert unique_slugs(["a/b", "a b", "c", "a?b"]) == ["a-b", "a-b-1", "c", "a-b-3"]


def test_sample_files_are_named_by_slugs_in_the_output_folder(tmp_path):
    n, frames = 2, 3
    action = torch.zeros(n, len(BABEL_60))
    action[0, BABEL_60.index(SLASHED)] = 1
    action[1] = 1  # every label
    motions = Motions(
        rotmat=torch.eye(3).expand(n, frames, 24, 3, 3).clone(),
        trans=torch.zeros(n, frames, 3),
        action=action,
        length=torch.full((n,), frames),
        fps=30.0,
        class_names=BABEL_60,
    )
    cfg = OmegaConf.create({"out": str(tmp_path), "render": "none", "format": "bvh"})
    write_motions(motions, cfg.out, cfg.render, cfg.format)
    written = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    assert written == [
        "sample_000_interact-with-use-object.bvh",
        f"sample_001_{slug(EVERY_LABEL)}.bvh",
        "samples.npz",
    ]
    assert all(len(name.encode()) <= 255 for name in written)
    with np.load(tmp_path / "samples.npz") as saved:  # the real names stay in the file
        assert saved["class_names"].tolist() == BABEL_60


def test_sample_videos_are_named_by_slugs_and_titled_by_names(tmp_path, monkeypatch):
    names = ["walk", SLASHED, "a" * 300]
    rendered: list[tuple[Path, str]] = []
    monkeypatch.setattr(
        callbacks,
        "render_animation",
        lambda joints, path, fps, title: rendered.append((path, title)),
    )
    frames = 4
    stage = SimpleNamespace(
        hparams=SimpleNamespace(class_names=names, multi_label=False, num_classes=len(names)),
        device=torch.device("cpu"),
        fps=30.0,
        sampling=None,
        sampler=lambda: SimpleNamespace(
            sample_motions=lambda action, length, sampling, generator: SimpleNamespace(
                rotmat=torch.eye(3).expand(len(action), frames, 24, 3, 3).clone(),
                trans=torch.zeros(len(action), frames, 3),
            )
        ),
    )
    trainer = SimpleNamespace(
        sanity_checking=False,
        is_global_zero=True,
        current_epoch=0,
        max_epochs=1,
        default_root_dir=str(tmp_path),
        loggers=[],
    )
    SampleVideos(every_n_epochs=1, length=frames).on_validation_epoch_end(trainer, stage)
    paths = [path for path, _ in rendered]
    assert [title for _, title in rendered] == names
    assert all(path.parent == tmp_path / "videos" for path in paths)
    assert [p.name for p in paths[:2]] == [
        "samples_epoch000_walk.gif",
        "samples_epoch000_interact-with-use-object.gif",
    ]
    assert len(paths[2].name) == len("samples_epoch000_.gif") + MAX_SLUG_LENGTH
