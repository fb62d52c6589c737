"""``data=bvh`` on BVH files of our own export and ``data=bandai_namco`` on the shared
Bandai-Namco sample: preparation, labels, tags, splits, the cache, batches, mirrored
labels, and bad or crafted input (a one-line error naming the file, or a counted skip)."""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from posegpt.body.rotations import axis_angle_to_matrix
from posegpt.body.transforms import resample
from posegpt.cli.train import train
from posegpt.data.bandai_namco import CONTENTS, STYLES
from posegpt.data.bvh import read_bvh
from posegpt.data.calibration import RigCalibration
from posegpt.data.clips import load_clips, read_cache_meta
from posegpt.data.datamodule import SPLITS, MotionDataset, build_datamodule
from posegpt.data.retarget import CalibrationSums, retarget
from posegpt.errors import BadInputError, ConfigError
from posegpt.export.bvh import write_bvh
from posegpt.utils.checkpoint_io import stored_calibration
from posegpt.utils.config import to_primitive
from tests.conftest import SHARED_DATA
from tests.fixtures.cmu import write_cmu_bvh
from tests.fixtures.datasets import motion, write_json
from tests.helpers import raises_user_error
from tests.integration.test_datasets import STEPS, VQ

CLASSES = ["walk", "run", "jump"]
CLASS_NAMES = f"data.class_names=[{','.join(CLASSES)}]"
BANDAI = SHARED_DATA / "bandai_namco_2"
SOURCE_FPS = 30.0


def write_clip(path: Path, action: str, frames: int, seed: int) -> Path:
    """One synthetic SMPL motion written by our BVH exporter, at 30 fps."""
    m = motion(action, frames, SOURCE_FPS, seed)
    rotmat = axis_angle_to_matrix(torch.from_numpy(m.poses).view(-1, 24, 3))
    return write_bvh(path, rotmat, torch.from_numpy(m.trans), SOURCE_FPS)


def write_library(root: Path, per_class: int = 4) -> list[Path]:
    """``per_class`` clips of each class, ``<class>_<take>.bvh`` in two subfolders."""
    paths = []
    for c, action in enumerate(CLASSES):
        for i in range(per_class):
            folder = root / ("day1" if i % 2 else "day2")
            paths.append(write_clip(folder / f"{action}_{i:02d}.bvh", action, 45 + i, 10 * c + i))
    return paths


@pytest.fixture
def library(tmp_path) -> Path:
    write_library(tmp_path / "lib")
    return tmp_path / "lib"


def datamodule(compose_cfg, tmp_path: Path, overrides: list[str], cache: str = "cache"):
    cfg = compose_cfg("train", [*overrides, f"data.cache_dir={tmp_path / cache}"])
    return build_datamodule(to_primitive(cfg.data))


def prepared(compose_cfg, tmp_path: Path, overrides: list[str], on_bad: str = "error") -> dict:
    """Prepare into a fresh cache; the summary.json it writes."""
    dm = datamodule(compose_cfg, tmp_path, [*overrides, f"data.on_bad={on_bad}"], f"c-{on_bad}")
    dm.prepare_data()
    return json.loads(dm.summary_path.read_text())


def skipped(summary: dict) -> dict:
    out: Counter = Counter()
    for info in summary["splits"].values():
        out.update(info["skipped"])
    return dict(out)


def per_split_labels(dm) -> dict[str, Counter]:
    return {s: Counter(c.label for c in dm.load_split(s)) for s in ("train", "val", "test")}


# --- data=bvh -----------------------------------------------------------------------------


def test_bvh_library_labelled_by_file_name(compose_cfg, tmp_path, library):
    overrides = [
        "data=bvh",
        f"data.root={library}",
        CLASS_NAMES,
        "data.label_pattern='(?P<label>[a-z]+)_(?P<take>[0-9]+)'",
    ]
    dm = datamodule(compose_cfg, tmp_path, overrides)
    assert dm.num_classes == 3 and dm.class_names == CLASSES
    dm.prepare_data()
    # a seeded split stratified by class: 4 clips a class -> 2 / 1 / 1
    counts = per_split_labels(dm)
    assert counts == {
        "train": Counter({0: 2, 1: 2, 2: 2}),
        **{s: Counter({0: 1, 1: 1, 2: 1}) for s in ("val", "test")},
    }
    clips = [c for s in ("train", "val", "test") for c in dm.load_split(s)]
    for clip in clips:
        stem = Path(clip.name).stem
        assert CLASSES[clip.label] == stem.split("_")[0]
        assert clip.tags == {"take": stem.split("_")[1]} and clip.fps == 20.0
    # the retargeted motion is the exported one, resampled to 20 fps
    clip = next(c for c in clips if c.name.endswith("run_01.bvh"))
    m = motion("run", 46, SOURCE_FPS, 11)
    aa, trans = resample(
        torch.from_numpy(m.poses).view(-1, 24, 3), torch.from_numpy(m.trans), 30, 20
    )
    assert clip.num_frames == len(aa) == 31
    # the same path, up to the height (the retarget puts its lowest joint on the floor)
    shift = clip.trans - trans.numpy()
    assert np.allclose(shift, shift[:1], atol=1e-4) and np.allclose(shift[0, [0, 2]], 0, atol=1e-4)
    got = axis_angle_to_matrix(torch.from_numpy(clip.poses).view(-1, 24, 3))
    assert torch.allclose(got, axis_angle_to_matrix(aa), atol=1e-4)
    summary = json.loads(dm.summary_path.read_text())
    for split, info in summary["splits"].items():
        takes = Counter(c.tags["take"] for c in dm.load_split(split))
        assert info["tags"] == {"take": dict(takes)} and sum(takes.values()) == info["kept"]
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    longest = max(c.num_frames for c in dm.load_split("train"))
    assert batch.rot6d.shape == (6, longest, 24, 6) and batch.trans.shape == (6, longest, 3)
    assert batch.action.dtype == torch.long and batch.mask.shape == (6, longest)


def test_bvh_cache_is_reused_and_rebuilt_when_a_file_is_added(compose_cfg, tmp_path, library):
    overrides = ["data=bvh", f"data.root={library}", CLASS_NAMES]
    dm = datamodule(compose_cfg, tmp_path, overrides)
    dm.prepare_data()
    first = dm.cache_path.stat().st_mtime_ns
    summary = dm.summary_path.read_text()
    again = datamodule(compose_cfg, tmp_path, overrides)
    again.prepare_data()
    assert again.cache_path == dm.cache_path and dm.cache_path.stat().st_mtime_ns == first
    assert again.summary_path.read_text() == summary
    write_clip(library / "day3" / "walk_09.bvh", "walk", 40, 99)  # a new folder, a new file
    more = datamodule(compose_cfg, tmp_path, overrides)
    more.prepare_data()
    assert dm.cache_path.stat().st_mtime_ns != first
    assert sum(len(more.load_split(s)) for s in ("train", "val", "test")) == 13


def test_bvh_library_labelled_by_sidecar(compose_cfg, tmp_path, library):
    for i, path in enumerate(sorted(library.rglob("*.bvh"))):
        action = path.stem.split("_")[0]
        # a class name or an index; other keys are tags
        label = action if i % 2 else CLASSES.index(action)
        write_json(path.with_suffix(".json"), {"action": label, "actor": f"A{i % 2}", "take": i})
        path.rename(path.with_name(f"clip{i:02d}.bvh"))
        path.with_suffix(".json").rename(path.with_name(f"clip{i:02d}.json"))
    overrides = [
        "data=bvh",
        f"data.root={library}",
        CLASS_NAMES,
        "data.label_from=sidecar",
        "data.label_key=action",
    ]
    dm = datamodule(compose_cfg, tmp_path, overrides)
    dm.prepare_data()
    assert per_split_labels(dm)["train"] == Counter({0: 2, 1: 2, 2: 2})
    clips = dm.load_split("test")
    assert all(set(c.tags) == {"actor", "take"} for c in clips)
    summary = json.loads(dm.summary_path.read_text())
    actors = Counter()
    for info in summary["splits"].values():
        actors.update(info["tags"]["actor"])
    assert actors == {"A0": 6, "A1": 6}


def test_bvh_config_values_are_checked(compose_cfg, tmp_path, library):
    base = ["data=bvh", f"data.root={library}"]
    cases = [
        (["data.class_names=[walk,walk]"], "data.class_names: walk given twice"),
        (["data.class_names=[]"], "data.class_names must be a non-empty list"),
        (
            [CLASS_NAMES, "data.label_from=folder"],
            "data.label_from must be one of pattern, sidecar",
        ),
        ([CLASS_NAMES, "data.label_pattern='[a-z]+'"], r"has no group \(\?P<label>"),
        ([CLASS_NAMES, "data.label_pattern='(?P<label>'"], "data.label_pattern"),
        ([CLASS_NAMES, "data.rig.up=w"], "rig 'smpl': up='w'"),
    ]
    for extra, message in cases:
        with raises_user_error(ConfigError, message):
            datamodule(compose_cfg, tmp_path, [*base, *extra])
    # another rig file of conf/data/rig/, and one key of it changed
    dm = datamodule(compose_cfg, tmp_path, [*base, CLASS_NAMES, "data/rig=bandai_namco"])
    assert dm.rig.name == "bandai_namco" and dm.rig.unit_m == 0.01
    dm = datamodule(compose_cfg, tmp_path, [*base, CLASS_NAMES, "data.rig.unit_m=0.0254"])
    assert dm.rig.name == "smpl" and dm.rig.unit_m == 0.0254


# --- bad and crafted input ------------------------------------------------------------------


def _truncated(library: Path) -> tuple[Path, str]:
    path = write_clip(library / "walk_50.bvh", "walk", 40, 5)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-10]) + "\n")  # 10 frames short of its Frames: count
    return path, r"line \d+: .*frame"


def _unknown_label(library: Path) -> tuple[Path, str]:
    path = write_clip(library / "dance_01.bvh", "walk", 40, 5)
    return path, r"unknown label 'dance' from the file name \(data.class_names: walk, run, jump\)"


def _missing_joint(library: Path) -> tuple[Path, str]:
    path = write_clip(library / "walk_51.bvh", "walk", 40, 5)
    path.write_text(path.read_text().replace("JOINT left_knee", "JOINT knee_L"))
    return path, r"joints \['left_knee'\] of rig 'smpl' are not in the file"


def _no_match(library: Path) -> tuple[Path, str]:
    path = write_clip(library / "Walk-52.bvh", "walk", 40, 5)
    return path, "the file name does not match data.label_pattern"


BAD_BVH = {
    "unreadable file": _truncated,
    "unknown label": _unknown_label,
    "missing joints": _missing_joint,
}


@pytest.mark.parametrize("reason", sorted(BAD_BVH))
def test_bad_bvh_is_named_or_counted(compose_cfg, tmp_path, library, reason):
    path, message = BAD_BVH[reason](library)
    overrides = ["data=bvh", f"data.root={library}", CLASS_NAMES]
    with raises_user_error(BadInputError, rf"^{path}: {message}.*data.on_bad=skip"):
        prepared(compose_cfg, tmp_path, overrides)
    summary = prepared(compose_cfg, tmp_path, overrides, on_bad="skip")
    assert skipped(summary) == {reason: 1}
    assert sum(info["kept"] for info in summary["splits"].values()) == 12


def test_a_well_formed_clip_too_short_is_dropped_and_counted(compose_cfg, tmp_path, library):
    write_clip(library / "run_60.bvh", "run", 20, 5)  # 20 frames at 30 fps: 13 at 20 fps
    overrides = ["data=bvh", f"data.root={library}", CLASS_NAMES]
    summary = prepared(compose_cfg, tmp_path, overrides)  # data.on_bad=error
    assert skipped(summary) == {"too short": 1}
    assert sum(info["kept"] for info in summary["splits"].values()) == 12


def test_a_name_the_pattern_does_not_match_is_an_unknown_label(compose_cfg, tmp_path, library):
    path, message = _no_match(library)
    overrides = [
        "data=bvh",
        f"data.root={library}",
        CLASS_NAMES,
        "data.label_pattern='(?P<label>[a-z]+)_[0-9]+'",
    ]
    with raises_user_error(BadInputError, rf"^{path}: {message}"):
        prepared(compose_cfg, tmp_path, overrides)
    assert skipped(prepared(compose_cfg, tmp_path, overrides, on_bad="skip")) == {
        "unknown label": 1
    }


SIDECARS = {
    "bad sidecar": (b'{"label": "walk",', r"sidecar x\.json: not valid JSON"),
    "nested": (
        b"[" * 100_000 + b"]" * 100_000,
        r"sidecar x\.json: not valid JSON \(nested too deeply\)",
    ),
    "not an object": (b'["walk"]', r"sidecar x\.json: a JSON object expected, got list"),
    "no label key": (b'{"style": "x"}', r"sidecar x\.json has no key 'label' \(data.label_key\)"),
    "unknown label": (b'{"label": "../../x"}', r"sidecar x\.json: unknown label '\.\./\.\./x'"),
    "index out of range": (
        b'{"label": 3}',
        r"sidecar x\.json: unknown label 3 \(a class name or an index 0..2",
    ),
    "missing": (None, r"no x\.json beside it with its label"),
}
SIDECAR_REASONS = {
    "nested": "bad sidecar",
    "not an object": "bad sidecar",
    "no label key": "missing label",
    "index out of range": "unknown label",
    "missing": "missing label",
}


@pytest.mark.parametrize("case", sorted(SIDECARS))
def test_bad_sidecar_is_named_or_counted(compose_cfg, tmp_path, library, case):
    for path in library.rglob("*.bvh"):
        write_json(path.with_suffix(".json"), {"label": path.stem.split("_")[0]})
    content, message = SIDECARS[case]
    path = write_clip(library / "x.bvh", "walk", 40, 5)
    if content is not None:
        path.with_suffix(".json").write_bytes(content)
    overrides = ["data=bvh", f"data.root={library}", CLASS_NAMES, "data.label_from=sidecar"]
    with raises_user_error(BadInputError, rf"^{path}: {message}"):
        prepared(compose_cfg, tmp_path, overrides)
    summary = prepared(compose_cfg, tmp_path, overrides, on_bad="skip")
    assert skipped(summary) == {SIDECAR_REASONS.get(case, case): 1}


def test_crafted_labels_and_tags_never_become_paths(compose_cfg, tmp_path, library):
    for path in library.rglob("*.bvh"):
        tags = {"style": "../../../outside", "cmd": "$(touch pwned)", "nested": {"a": [1]}}
        write_json(path.with_suffix(".json"), {"label": path.stem.split("_")[0], **tags})
    before = sorted(p for p in tmp_path.rglob("*"))
    overrides = ["data=bvh", f"data.root={library}", CLASS_NAMES, "data.label_from=sidecar"]
    dm = datamodule(compose_cfg, tmp_path, overrides)
    dm.prepare_data()
    after = sorted(p for p in tmp_path.rglob("*"))
    cache = tmp_path / "cache"
    assert [p for p in after if p not in before and cache not in p.parents and p != cache] == []
    assert sorted(p.name for p in cache.iterdir()) == [dm.cache_path.name, "summary.json"]
    clip = load_clips(dm.cache_path, "train")[0]
    assert clip.tags == {
        "style": "../../../outside",
        "cmd": "$(touch pwned)",
        "nested": '{"a": [1]}',
    }


def test_prepare_command_stops_on_a_bad_file_with_one_line(tmp_path, library, user_error):
    """In-process (test_datasets runs the prepare command as a process)."""
    from posegpt.cli.prepare import main as prepare_main

    path, _ = _truncated(library)
    argv = ["data=bvh", f"data.root={library}", CLASS_NAMES, f"paths.cache_dir={tmp_path / 'c'}"]
    err = user_error(prepare_main, argv)
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and errors[0].startswith(f"error: {path}: line ")
    assert err.strip().splitlines()[-1] == errors[0] and "Traceback" not in err
    assert not list((tmp_path / "c").rglob("*.npz"))


# --- one calibration per rig ---------------------------------------------------------------


def test_a_motion_rig_is_calibrated_once_over_the_library(compose_cfg, tmp_path):
    """data/rig=cmu (calibrate: motion) on CMU-style files: one calibration pooled over
    every file, stored beside the cache, named in the summary, its digest in the cache's
    settings, and every clip retargeted with it. Another data.fps makes another clip cache
    from the same stored calibration; a new file pools again (a new digest, a new cache);
    a file that cannot be read is passed over and counted once, by the preparation."""
    root = tmp_path / "cmu"
    paths = [
        write_cmu_bvh(root / f"{action}_{i:02d}.bvh", frames=60, seed=10 * c + i, fps=30.0)
        for c, action in enumerate(CLASSES)
        for i in range(2)
    ]
    overrides = ["data=bvh", "data/rig=cmu", f"data.root={root}", CLASS_NAMES]
    dm = datamodule(compose_cfg, tmp_path, overrides)
    dm.prepare_data()
    sums = CalibrationSums(dm.rig)
    for path in paths:
        sums.add(read_bvh(path))
    reference = sums.calibration("the six files").constants
    stored = json.loads(dm.calibration_path.read_text())
    pooled = RigCalibration.from_json(stored["calibration"], "stored")
    # the demo's demo.calibrations reads the stored file as it is
    assert RigCalibration.read(dm.calibration_path).digest == pooled.digest
    assert pooled.constants.keys() == reference.keys()
    assert all(np.abs(pooled.constants[n] - c).max() < 1e-9 for n, c in reference.items())
    assert stored["files"] == 6 and stored["passed_over"] == 0
    assert dm.calibration_path.parent == dm.cache_path.parent
    assert json.loads(dm.summary_path.read_text())["calibration"] == {
        "file": str(dm.calibration_path),
        "digest": pooled.digest,
        "clips": 6,
    }
    assert read_cache_meta(dm.cache_path)["settings"]["calibration"] == pooled.digest
    for clip in (c for split in SPLITS for c in dm.load_split(split)):
        poses, trans = retarget(read_bvh(clip.name), dm.rig, pooled)
        aa, _ = resample(
            torch.from_numpy(poses).view(-1, 24, 3), torch.from_numpy(trans), SOURCE_FPS, 20
        )
        got = axis_angle_to_matrix(torch.from_numpy(clip.poses).view(-1, 24, 3))
        assert torch.allclose(got, axis_angle_to_matrix(aa), atol=1e-4)

    stamp = dm.calibration_path.stat().st_mtime_ns
    slower = datamodule(compose_cfg, tmp_path, [*overrides, "data.fps=15"])
    slower.prepare_data()
    assert slower.cache_path != dm.cache_path
    assert dm.calibration_path.stat().st_mtime_ns == stamp

    write_cmu_bvh(root / "jump_07.bvh", frames=60, seed=77, fps=30.0)
    (root / "walk_08.bvh").write_text("HIERARCHY\nROOT Hips\n")
    more = datamodule(compose_cfg, tmp_path, [*overrides, "data.on_bad=skip"])
    more.prepare_data()
    assert more.library_calibration().clips == 7
    assert json.loads(more.calibration_path.read_text())["passed_over"] == 1
    assert more.library_calibration().digest != pooled.digest
    assert more.cache_path != dm.cache_path
    assert skipped(json.loads(more.summary_path.read_text())) == {"unreadable file": 1}


# --- data=bandai_namco ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def bandai() -> Path:
    if not BANDAI.is_dir():
        pytest.skip(f"{BANDAI} is absent (the shared Bandai-Namco sample: developers' checkouts)")
    return BANDAI


def test_bandai_namco_sample_prepares_contents_with_styles(compose_cfg, tmp_path, bandai):
    dm = datamodule(compose_cfg, tmp_path, ["data=bandai_namco", f"data.root={bandai}"])
    assert dm.class_names == list(CONTENTS[2]) and dm.num_classes == 10 and dm.fps == 20.0
    dm.prepare_data()
    splits = {s: dm.load_split(s) for s in ("train", "val", "test")}
    clips = [c for s in splits.values() for c in s]
    assert len(clips) == 30
    assert Counter(c.label for c in clips) == {i: 3 for i in range(10)}
    # stratified by content: each content's 3 clips go one to each split
    assert all(Counter(c.label for c in s) == {i: 1 for i in range(10)} for s in splits.values())
    for clip in clips:
        stem = Path(clip.name).stem  # dataset-2_<content>_<style>_001
        _, content, style, _ = stem.split("_")
        assert CONTENTS[2][clip.label] == content and clip.tags == {"style": style}
        assert clip.fps == 20.0 and clip.num_frames >= 16 and np.isfinite(clip.poses).all()
    summary = json.loads(dm.summary_path.read_text())
    styles = Counter()
    for info in summary["splits"].values():
        styles.update(info["tags"]["style"])
    assert styles == {"active": 10, "elderly": 10, "normal": 10}
    assert summary["calibration"]["clips"] == 30  # one calibration, pooled over the clips
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch.rot6d.shape[0] == 10 and batch.rot6d.shape[2:] == (24, 6)
    assert batch.rot6d.shape[1] == min(64, max(c.num_frames for c in splits["train"]))
    assert batch.trans.shape == (*batch.rot6d.shape[:2], 3) and batch.action.shape == (10,)


def test_bandai_namco_mirrors_sided_contents_into_their_twins(compose_cfg, tmp_path, bandai):
    dm = datamodule(compose_cfg, tmp_path, ["data=bandai_namco", f"data.root={bandai}"])
    names = dm.class_names
    twin = {names[i]: names[j] for i, j in enumerate(dm.mirror_labels) if i != j}
    assert twin == {
        "walk-turn-left": "walk-turn-right",
        "walk-turn-right": "walk-turn-left",
        "wave-left-hand": "wave-right-hand",
        "wave-right-hand": "wave-left-hand",
        "raise-up-left-hand": "raise-up-right-hand",
        "raise-up-right-hand": "raise-up-left-hand",
    }
    train_set = dm.dataset("train")
    assert train_set.mirror_prob == 0.5
    plain = MotionDataset(train_set.clips, train_set.seq_len)  # the same crops, unmirrored
    relabelled = 0
    for index, clip in enumerate(train_set.clips):
        for seed in range(6):
            item = train_set[(index, seed)]
            mirrored = not torch.allclose(item["rot6d"], plain[(index, seed)]["rot6d"])
            expected = (
                twin.get(names[clip.label], names[clip.label]) if mirrored else names[clip.label]
            )
            assert names[item["action"]] == expected
            relabelled += item["action"] != clip.label
    assert relabelled > 0  # some sided crops were mirrored and relabelled
    with raises_user_error(ConfigError, "data.augment.mirror_labels"):
        datamodule(
            compose_cfg,
            tmp_path,
            ["data=bandai_namco", f"data.root={bandai}", "data.augment.mirror_labels={}"],
        )


def copy_sample(bandai: Path, dest: Path, stems: list[str] | None = None) -> Path:
    """The sample's cfg/ and some of its clips (all by default) under ``dest``."""
    shutil.copytree(bandai / "cfg", dest / "cfg")
    (dest / "data").mkdir(parents=True)
    for bvh in sorted((bandai / "data").glob("*.bvh")):
        if stems is None or bvh.stem in stems:
            shutil.copy(bvh, dest / "data" / bvh.name)
            shutil.copy(bvh.with_suffix(".json"), dest / "data" / f"{bvh.stem}.json")
    return dest


def test_bandai_namco_bad_folders_and_labels(compose_cfg, tmp_path, bandai):
    nowhere = tmp_path / "repo" / "dataset" / "Bandai-Namco-Research-Motiondataset-2"
    clone = (
        r"git clone https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset"
    )
    with raises_user_error(
        BadInputError, rf"no such folder; get the data with: {clone} {tmp_path / 'repo'}$"
    ):
        prepared(compose_cfg, tmp_path, ["data=bandai_namco", f"data.root={nowhere}"])
    # Dataset-1's names on Dataset-2's folder
    with raises_user_error(
        BadInputError, r"content_label.txt: lists the contents .*is data.subset right\?"
    ):
        prepared(
            compose_cfg, tmp_path, ["data=bandai_namco", "data.subset=1", f"data.root={bandai}"]
        )
    with raises_user_error(ConfigError, "data.subset must be 1 .* or 2"):
        datamodule(compose_cfg, tmp_path, ["data=bandai_namco", "data.subset=3"])
    # an unknown style index, and a content index out of range
    stems = [p.stem for p in sorted((bandai / "data").glob("*.bvh"))][:4]
    root = copy_sample(bandai, tmp_path / "sample", stems)
    write_json(root / "data" / f"{stems[0]}.json", {"content": 7, "style": 99})
    write_json(root / "data" / f"{stems[1]}.json", {"content": 10, "style": 0})
    overrides = ["data=bandai_namco", f"data.root={root}", "data.min_frames=1"]
    bad = root / "data" / f"{stems[0]}.bvh"
    with raises_user_error(BadInputError, rf"^{bad}: sidecar {stems[0]}.json: unknown style 99"):
        prepared(compose_cfg, tmp_path, overrides)
    summary = prepared(compose_cfg, tmp_path, overrides, on_bad="skip")
    assert skipped(summary) == {"unknown style": 1, "unknown label": 1}
    (root / "cfg" / "style_label.txt").write_text("dataset-2_normal\n")
    with raises_user_error(BadInputError, r"style_label.txt: lists the styles \['normal'\]"):
        prepared(compose_cfg, tmp_path, overrides)


def test_bandai_namco_dataset_1_contents_and_mirror_pairs(compose_cfg, tmp_path, bandai):
    """Dataset-1's folder has the same rig and layout with 17 contents and 15 styles:
    here the sample's files relabelled as Dataset-1's walk-left and walk-right."""
    stems = [p.stem for p in sorted((bandai / "data").glob("*walk-turn-*.bvh"))]
    root = copy_sample(bandai, tmp_path / "d1", stems)
    (root / "cfg" / "content_label.txt").write_text(
        "\n".join(f"dataset-1_{c}" for c in CONTENTS[1])
    )
    (root / "cfg" / "style_label.txt").write_text("\n".join(f"dataset-1_{s}" for s in STYLES[1]))
    for stem in stems:
        content = "walk-left" if "left" in stem else "walk-right"
        write_json(
            root / "data" / f"{stem}.json", {"content": CONTENTS[1].index(content), "style": 2}
        )
    dm = datamodule(
        compose_cfg, tmp_path, ["data=bandai_namco", "data.subset=1", f"data.root={root}"]
    )
    assert dm.num_classes == 17 and dm.class_names == list(CONTENTS[1])
    left, right = CONTENTS[1].index("walk-left"), CONTENTS[1].index("walk-right")
    assert dm.mirror_labels[left] == right and dm.mirror_labels[right] == left
    dm.prepare_data()
    clips = [c for s in ("train", "val", "test") for c in dm.load_split(s)]
    assert Counter(c.label for c in clips) == {left: 3, right: 3}
    assert {c.tags["style"] for c in clips} == {"sad"}


@pytest.mark.parametrize("stage", ["classifier", "vq"])
def test_a_stage_trains_on_the_bandai_namco_sample(compose_cfg, bandai, stage):
    overrides = ["data=bandai_namco", f"data.root={bandai}", *STEPS]
    cfg = compose_cfg("train", [*overrides, *(VQ if stage == "vq" else [f"stage={stage}"])])
    metrics = train(cfg)
    assert np.isfinite(metrics["train/loss"])
    # the checkpoint keeps the rig calibration its clips were retargeted with
    ckpt = Path(cfg.paths.output_dir) / "checkpoints" / "last.ckpt"
    stored = RigCalibration.from_json(stored_calibration(ckpt), str(ckpt))
    library = build_datamodule(to_primitive(cfg.data)).library_calibration()
    assert stored.digest == library.digest and stored.clips == library.clips
