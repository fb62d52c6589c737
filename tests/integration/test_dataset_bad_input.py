"""Every bad input datasets.md lists, for each real dataset: a one-line error naming the
file and the problem, or with data.on_bad=skip a counted skip in summary.json."""

from __future__ import annotations

import json
import os
import pickle
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from posegpt.data.datamodule import build_datamodule
from posegpt.errors import BadInputError
from posegpt.utils.config import to_primitive
from tests.fixtures.datasets import (
    a2m_name,
    babel_label,
    babel_record,
    motion,
    upside_down,
    write_amass_smplh,
    write_grab_npz,
    write_json,
)
from tests.helpers import raises_user_error

GOOD = [motion("walk", 40, 20.0, 1), motion("jump", 36, 20.0, 2), motion("run", 44, 20.0, 3)]


# --- HumanAct12Poses --------------------------------------------------------------------


def pkl_fixture(root: Path, bad: dict | None = None, drop: str | None = None) -> Path:
    """humanact12poses.pkl with three good clips and, optionally, a bad fourth one."""
    poses, joints = (list(x) for x in zip(*(upside_down(m) for m in GOOD), strict=True))
    labels = [1, 3, 2]
    if bad is not None:
        poses.append(bad.get("poses", poses[0]))
        joints.append(bad.get("joints3D", joints[0]))
        labels.append(bad.get("y", 0))
    data = {"poses": poses, "joints3D": joints, "y": labels}
    if drop:
        del data[drop]
    root.mkdir(parents=True, exist_ok=True)
    with open(root / "humanact12poses.pkl", "wb") as f:
        pickle.dump(data, f)
    return root / "humanact12poses.pkl"


def nan_poses() -> np.ndarray:
    poses = upside_down(GOOD[0])[0].copy()
    poses[5, 7] = np.nan
    return poses


PKL_CLIP_CASES = {
    "wrong shape": (
        {"poses": np.zeros((30, 69), np.float32)},
        r"poses shape \(30, 69\), expected \(T, 72\)",
    ),
    "NaN/inf": ({"poses": nan_poses()}, "NaN or inf values"),
    "zero-length": (
        {"poses": np.zeros((0, 72), np.float32), "joints3D": np.zeros((0, 24, 3), np.float32)},
        "zero-length clip",
    ),
    "too short": (
        {"poses": upside_down(GOOD[0])[0][:5], "joints3D": upside_down(GOOD[0])[1][:5]},
        r"too short \(5 < 8 frames\)",
    ),
    "unknown label": ({"y": 12}, r"unknown label 12 \(expected 0..11\)"),
}


def prepared(compose_cfg, tmp_path: Path, overrides: list[str], on_bad: str = "error") -> dict:
    """Prepare with ``overrides`` into a fresh cache; the summary.json it writes."""
    cache = tmp_path / f"cache-{on_bad}"
    cfg = compose_cfg("train", [*overrides, f"data.cache_dir={cache}", f"data.on_bad={on_bad}"])
    datamodule = build_datamodule(to_primitive(cfg.data))
    datamodule.prepare_data()
    return json.loads((cache / "summary.json").read_text())


def skipped(summary: dict) -> dict:
    """{reason: count} over all splits."""
    out: dict[str, int] = {}
    for info in summary["splits"].values():
        for reason, n in info["skipped"].items():
            out[reason] = out.get(reason, 0) + n
    return out


@pytest.mark.parametrize("reason", sorted(PKL_CLIP_CASES))
def test_humanact12_bad_clip_is_named_or_counted(compose_cfg, tmp_path, reason):
    bad, message = PKL_CLIP_CASES[reason]
    path = pkl_fixture(tmp_path / "h", bad)
    overrides = ["data=humanact12", f"data.root={tmp_path / 'h'}"]
    with raises_user_error(BadInputError, rf"{path}\[3\]'?: {message}"):
        prepared(compose_cfg, tmp_path, overrides)
    summary = prepared(compose_cfg, tmp_path, overrides, on_bad="skip")
    assert skipped(summary) == {reason: 1}
    assert sum(info["kept"] for info in summary["splits"].values()) == 3


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing root", r"data.root=.*/nowhere: no such folder"),
        ("missing file", r"data.root=.*/h: no humanact12poses.pkl"),
        ("truncated file", r"humanact12poses.pkl: truncated or corrupt pickle"),
        ("missing key", r"humanact12poses.pkl: no key 'joints3D'"),
    ],
)
def test_humanact12_bad_file_is_named(compose_cfg, tmp_path, case, message):
    root = tmp_path / "h"
    if case == "missing file":
        root.mkdir()
    elif case == "truncated file":
        path = pkl_fixture(root)
        path.write_bytes(path.read_bytes()[:2000])
    elif case == "missing key":
        pkl_fixture(root, drop="joints3D")
    overrides = [
        "data=humanact12",
        f"data.root={tmp_path / 'nowhere' if case == 'missing root' else root}",
    ]
    for on_bad in ("error", "skip"):  # a whole-dataset file cannot be skipped
        with raises_user_error(BadInputError, message):
            prepared(compose_cfg, tmp_path, overrides, on_bad)


# --- Action2Motion joints ---------------------------------------------------------------


def a2m_fixture(root: Path) -> Path:
    folder = root / "HumanAct12"
    folder.mkdir(parents=True)
    for i, (m, code) in enumerate(zip(GOOD, ["0201", "0401", "0301"], strict=True)):
        np.save(folder / a2m_name(i, code, len(m.poses)), upside_down(m)[1])
    return folder


def _write_npy(folder: Path, name: str, array: np.ndarray) -> Path:
    np.save(folder / name, array)
    return folder / name


def _truncated_npy(folder: Path) -> Path:
    path = _write_npy(folder, a2m_name(9, "0101", 40), upside_down(GOOD[0])[1])
    path.write_bytes(path.read_bytes()[:300])
    return path


def _nan_joints(folder: Path) -> Path:
    joints = upside_down(GOOD[0])[1].copy()
    joints[3, 4, 1] = np.inf
    return _write_npy(folder, a2m_name(9, "0101", 40), joints)


A2M_CASES: dict[str, tuple[Callable[[Path], Path], str]] = {
    "unreadable file": (_truncated_npy, "truncated or not an npy"),
    "wrong shape": (
        lambda f: _write_npy(f, a2m_name(9, "0101", 40), np.zeros((40, 72), np.float32)),
        r"joints shape \(40, 72\), expected \(T, 24, 3\)",
    ),
    "NaN/inf": (_nan_joints, "NaN or inf values"),
    "zero-length": (
        lambda f: _write_npy(f, a2m_name(9, "0101", 0), np.zeros((0, 24, 3), np.float32)),
        "zero-length clip",
    ),
    "unknown label": (
        lambda f: _write_npy(f, a2m_name(9, "1399", 40), upside_down(GOOD[0])[1]),
        "unknown action code A1399",
    ),
    "too short": (
        lambda f: _write_npy(f, a2m_name(9, "0101", 5), upside_down(GOOD[0])[1][:5]),
        r"too short \(5 < 8 frames\)",
    ),
}


@pytest.mark.parametrize("reason", sorted(A2M_CASES))
def test_a2m_bad_file_is_named_or_counted(compose_cfg, tmp_path, reason):
    write_bad, message = A2M_CASES[reason]
    path = write_bad(a2m_fixture(tmp_path / "h"))
    overrides = ["data=humanact12", "data.format=a2m_joints", f"data.root={tmp_path / 'h'}"]
    with raises_user_error(BadInputError, rf"{path}'?: {message}"):
        prepared(compose_cfg, tmp_path, overrides)
    assert skipped(prepared(compose_cfg, tmp_path, overrides, on_bad="skip")) == {reason: 1}


def test_a2m_file_name_without_action_code_and_empty_folder(compose_cfg, tmp_path):
    folder = a2m_fixture(tmp_path / "h")
    path = _write_npy(folder, "clip.npy", upside_down(GOOD[0])[1])
    overrides = ["data=humanact12", "data.format=a2m_joints", f"data.root={tmp_path / 'h'}"]
    with raises_user_error(BadInputError, rf"{path}: file name is not P<n>G<n>.* no action code"):
        prepared(compose_cfg, tmp_path, overrides)
    empty = tmp_path / "empty"
    empty.mkdir()
    with raises_user_error(BadInputError, r"data.root=.*/empty: no .npy files"):
        prepared(
            compose_cfg,
            tmp_path,
            ["data=humanact12", "data.format=a2m_joints", f"data.root={empty}"],
        )


# --- BABEL on AMASS ---------------------------------------------------------------------

FEAT_P = "CMU/CMU/11/11_01_poses.npz"
OTHER = "CMU/CMU/12/12_01_poses.npz"


def babel_fixture(base: Path, record: dict | None = None) -> tuple[Path, Path]:
    """train.json with a good record (and optionally ``record`` as 1002), val.json with one."""
    root, amass = base / "babel", base / "amass"
    write_amass_smplh(amass / FEAT_P, motion("walk", 240, 120.0, 1))
    write_amass_smplh(amass / OTHER, motion("kick", 240, 120.0, 2))
    train = {"1001": babel_record(1001, FEAT_P, 2.0, [["walk"]], [babel_label(["walk"], 0.0, 2.0)])}
    if record is not None:
        train["1002"] = record
    write_json(root / "train.json", train)
    write_json(root / "val.json", {"2001": babel_record(2001, OTHER, 2.0, [["kick"]], None)})
    return root, amass


def babel_overrides(root: Path, amass: Path, *extra: str) -> list[str]:
    return ["data=babel", f"data.root={root}", f"data.amass_root={amass}", *extra]


def _amass(amass: Path, name: str, **arrays) -> None:
    """An SMPL-H-like npz at feat_p ``name`` with the given arrays."""
    path = amass / name
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)


def _poses(n: int, width: int = 156) -> dict:
    return {
        "poses": np.zeros((n, width)),
        "trans": np.zeros((n, 3)),
        "mocap_framerate": np.array(120.0),
    }


def _nan_poses(n: int) -> dict:
    arrays = _poses(n)
    arrays["poses"][10:13, 5] = np.nan
    return arrays


AMASS_CASES = {
    "missing AMASS file": (
        None,
        r"its AMASS file CMU/CMU/13/13_01_poses.npz is not under data.amass_root=",
    ),
    "unreadable file": ("truncated", r"13_01_poses.npz: truncated or not an npz file"),
    "missing key": (
        {k: v for k, v in _poses(60).items() if k != "trans"},
        r"13_01_poses.npz: no key 'trans'",
    ),
    "wrong shape": (
        _poses(60, 100),
        r"poses shape \(60, 100\), expected \(T, 156\) SMPL-H or \(T, 165\) SMPL-X",
    ),
    "NaN/inf": (_nan_poses(60), r"NaN or inf in poses at 3 frames \(first: frame 10\)"),
    "zero-length": (_poses(0), r"zero-length motion"),
    "too short": (_poses(40), r"too short \(10 < 16 frames at 30 fps\)"),
}


@pytest.mark.parametrize("reason", sorted(AMASS_CASES))
def test_babel_record_with_a_bad_or_missing_amass_file(compose_cfg, tmp_path, reason):
    arrays, message = AMASS_CASES[reason]
    feat_p = "CMU/CMU/13/13_01_poses.npz"
    root, amass = babel_fixture(tmp_path, babel_record(1002, feat_p, 2.0, [["run"]], None))
    if arrays == "truncated":
        _amass(amass, feat_p, **_poses(60))
        (amass / feat_p).write_bytes((amass / feat_p).read_bytes()[:500])
    elif arrays is not None:
        _amass(amass, feat_p, **arrays)
    overrides = babel_overrides(root, amass)
    with raises_user_error(BadInputError, rf"{root / 'train.json'} record 1002: .*{message}"):
        prepared(compose_cfg, tmp_path, overrides)
    summary = prepared(compose_cfg, tmp_path, overrides, on_bad="skip")
    assert summary["splits"]["train"]["skipped"] == {reason: 1}
    assert summary["splits"]["train"]["kept"] == 1  # the good record's 60 frames


@pytest.mark.parametrize(
    ("record", "reason", "message"),
    [
        ({"babel_sid": 1002, "dur": 2.0}, "missing key", "record has no feat_p"),
        (
            babel_record(
                1002, OTHER, 2.0, [["walk"]], [{"act_cat": [3], "start_t": 0, "end_t": 1}]
            ),
            "unknown label",
            r"act_cat \[3\] is not a list of category names",
        ),
        (
            babel_record(
                1002, OTHER, 2.0, [["walk"]], [{"act_cat": ["walk"], "start_t": "x", "end_t": 1}]
            ),
            "bad record",
            "segment times start_t='x'",
        ),
    ],
)
def test_babel_bad_record_is_named_or_counted(compose_cfg, tmp_path, record, reason, message):
    root, amass = babel_fixture(tmp_path, record)
    overrides = babel_overrides(root, amass)
    with raises_user_error(BadInputError, rf"train.json record 1002: {message}"):
        prepared(compose_cfg, tmp_path, overrides)
    assert prepared(compose_cfg, tmp_path, overrides, on_bad="skip")["splits"]["train"][
        "skipped"
    ] == {reason: 1}


def test_babel_bad_files_and_folders_are_named(compose_cfg, tmp_path):
    root, amass = babel_fixture(tmp_path)
    text = (root / "train.json").read_text()
    (root / "train.json").write_text(text[: len(text) // 2])
    for on_bad in ("error", "skip"):
        with raises_user_error(BadInputError, r"train.json: invalid JSON \(line 1, column \d+"):
            prepared(compose_cfg, tmp_path, babel_overrides(root, amass), on_bad)
    with raises_user_error(BadInputError, r"nope.json: no such file"):
        prepared(
            compose_cfg, tmp_path, babel_overrides(root, amass, "data.files.train=[nope.json]")
        )
    with raises_user_error(BadInputError, r"data.root=.*/nowhere: no such folder"):
        prepared(compose_cfg, tmp_path, babel_overrides(tmp_path / "nowhere", amass))
    with raises_user_error(BadInputError, r"data.amass_root=.*/nowhere: no such folder"):
        prepared(compose_cfg, tmp_path, babel_overrides(root, tmp_path / "nowhere"))


# --- GRAB -------------------------------------------------------------------------------


def grab_fixture(root: Path) -> Path:
    write_grab_npz(root / "grab" / "s1" / "cubesmall_lift_1.npz", motion("walk", 120, 120.0, 1))
    return root / "grab" / "s1"


def _grab_with(
    folder: Path, name: str, edit: Callable[[dict], None] | None = None, frames: int = 120
) -> Path:
    path = write_grab_npz(folder / name, motion("walk", frames, 120.0, 2))
    if edit is not None:
        with np.load(path, allow_pickle=True) as data:  # our own fixture: safe to unpickle
            arrays = {k: data[k] for k in data.files}
        edit(arrays)
        np.savez(path, **arrays)
    return path


def _set_body_param(key: str, value: np.ndarray) -> Callable[[dict], None]:
    def edit(arrays: dict) -> None:
        arrays["body"].item()["params"][key] = value

    return edit


def _nan_fullpose(arrays: dict) -> None:
    arrays["body"].item()["params"]["fullpose"][7, 3] = np.nan


def _no_frames(arrays: dict) -> None:
    arrays["body"].item()["params"].update(fullpose=np.zeros((0, 165)), transl=np.zeros((0, 3)))


def _truncated_grab(folder: Path) -> Path:
    path = _grab_with(folder, "mug_pass_1.npz")
    path.write_bytes(path.read_bytes()[:1000])
    return path


GRAB_CASES = {
    "missing key": (
        lambda f: _grab_with(f, "mug_pass_1.npz", lambda a: a.pop("body")),
        "no key 'body'",
    ),
    "wrong shape": (
        lambda f: _grab_with(f, "mug_pass_1.npz", _set_body_param("fullpose", np.zeros((120, 99)))),
        r"body.params.fullpose shape \(120, 99\), expected \(T, 156\) SMPL-H or \(T, 165\) SMPL-X",
    ),
    "NaN/inf": (
        lambda f: _grab_with(f, "mug_pass_1.npz", _nan_fullpose),
        "NaN or inf in body.params.fullpose",
    ),
    "zero-length": (
        lambda f: _grab_with(f, "mug_pass_1.npz", _no_frames),
        "zero-length motion",
    ),
    "too short": (
        lambda f: _grab_with(f, "mug_pass_1.npz", frames=40),
        r"too short \(10 < 16 frames\)",
    ),
    "unknown label": (
        lambda f: _grab_with(f, "scan.npz"),
        "cannot read object and intent from the file name",
    ),
    "unreadable file": (_truncated_grab, "truncated or not an npz file"),
}


@pytest.mark.parametrize("reason", sorted(GRAB_CASES))
def test_grab_bad_file_is_named_or_counted(compose_cfg, tmp_path, reason):
    write_bad, message = GRAB_CASES[reason]
    path = write_bad(grab_fixture(tmp_path / "GRAB"))
    overrides = ["data=grab", f"data.root={tmp_path / 'GRAB'}"]
    with raises_user_error(BadInputError, rf"{path}'?: .*{message}"):
        prepared(compose_cfg, tmp_path, overrides)
    summary = prepared(compose_cfg, tmp_path, overrides, on_bad="skip")
    assert skipped(summary) == {reason: 1} and summary["splits"]["train"]["kept"] == 1


def test_grab_without_subject_folders_is_named(compose_cfg, tmp_path):
    (tmp_path / "GRAB" / "grab").mkdir(parents=True)
    with raises_user_error(BadInputError, r"data.root=.*/GRAB: no subject folders grab/s1"):
        prepared(compose_cfg, tmp_path, ["data=grab", f"data.root={tmp_path / 'GRAB'}"])
    with raises_user_error(BadInputError, r"data.root=.*/nowhere: no such folder"):
        prepared(compose_cfg, tmp_path, ["data=grab", f"data.root={tmp_path / 'nowhere'}"])


# --- crafted pickles --------------------------------------------------------------------


class Payload:
    """What a crafted "mirror" would carry: unpickling it with pickle.load runs a command."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self):
        return (os.system, (f"touch {self.target}",))


def test_crafted_humanact12_pickle_is_refused_and_runs_nothing(compose_cfg, tmp_path):
    target = tmp_path / "pwned"
    root = tmp_path / "h"
    root.mkdir()
    poses, joints = upside_down(GOOD[0])
    with open(root / "humanact12poses.pkl", "wb") as f:
        pickle.dump({"poses": [poses], "joints3D": [joints], "y": [Payload(target)]}, f)
    for on_bad in ("error", "skip"):
        with raises_user_error(
            BadInputError, r"humanact12poses.pkl: refused to unpickle posix.system"
        ):
            prepared(compose_cfg, tmp_path, ["data=humanact12", f"data.root={root}"], on_bad)
    assert not target.exists()


def test_crafted_grab_npz_is_refused_and_runs_nothing(compose_cfg, tmp_path):
    target = tmp_path / "pwned"
    folder = grab_fixture(tmp_path / "GRAB")
    body = np.empty((), dtype=object)
    body[()] = {"params": {"transl": Payload(target)}}
    np.savez(folder / "mug_pass_1.npz", body=body, framerate=np.array(120.0))
    for on_bad in ("error", "skip"):
        with raises_user_error(
            BadInputError, r"mug_pass_1.npz \[body\]: refused to unpickle posix.system"
        ):
            prepared(compose_cfg, tmp_path, ["data=grab", f"data.root={tmp_path / 'GRAB'}"], on_bad)
    assert not target.exists()


def test_humanact12_poses_in_another_frame_than_their_joints_are_flagged(
    compose_cfg, tmp_path, caplog
):
    root = tmp_path / "h"
    root.mkdir()
    poses = [upside_down(m)[0] for m in GOOD]
    joints = [m.joints() for m in GOOD]  # upright joints beside upside-down poses
    with open(root / "humanact12poses.pkl", "wb") as f:
        pickle.dump({"poses": poses, "joints3D": joints, "y": [1, 3, 2]}, f)
    with caplog.at_level("INFO", logger="posegpt.data.humanact12"):
        prepared(compose_cfg, tmp_path, ["data=humanact12", f"data.root={root}"])
    assert "is this HumanAct12Poses?" in caplog.text
