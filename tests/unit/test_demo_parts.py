"""The demo's parts without a server: request checks, upload parsing, the job queue,
which checkpoint it serves, and which requests the app answers."""

from __future__ import annotations

import io
import json
import math
import os
import socket
import struct
import threading
import time
import tracemalloc
import urllib.error
import urllib.request
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch
import uvicorn

from posegpt.body.rotations import axis_angle_to_matrix, axis_angle_to_rot6d
from posegpt.data.bvh import read_bvh
from posegpt.data.retarget import CalibrationSums, Rig, retarget
from posegpt.demo.jobs import Busy, JobQueue
from posegpt.demo.prior_choice import demo_checkpoint
from posegpt.demo.server import check_allowed_hosts, create_app
from posegpt.demo.state import Settings
from posegpt.demo.uploads import parse_upload
from posegpt.demo.validation import Limits, Model, RequestError, parse_request
from posegpt.errors import BadInputError, CheckpointError, ConfigError
from posegpt.export.bvh import write_bvh
from posegpt.sampling.settings import SamplingSettings
from tests.demo_uploads import bvh_bomb

CONF = Path(__file__).resolve().parents[2] / "conf"
MODEL = Model(["walk", "jump", "wave"], 20.0, guidance=False)
LIMITS = Limits(max_frames=200, max_samples=4, max_actions=3)
RIGS = {
    name: Rig.from_file(CONF / "data" / "rig" / f"{name}.yaml") for name in ("smpl", "bandai_namco")
}


def body(*actions: tuple[str, float], **extra) -> dict:
    return {"actions": [{"action": a, "seconds": s} for a, s in actions], **extra}


def test_one_action_is_an_action_and_a_length():
    request = parse_request(body(("jump", 2.5), num_samples=3, seed=7), MODEL, LIMITS, None)
    assert request["action"] == 1 and request["length"] == 50 and request["actions"] is None
    assert request["num_samples"] == 3 and request["seed"] == 7
    assert request["sampling"] == SamplingSettings()
    hot = parse_request(body(("jump", 1), temperature=2, top_k=5), MODEL, LIMITS, None)
    assert hot["sampling"] == SamplingSettings(temperature=2, top_k=5)
    assert request["foot_lock"] is False
    locked = parse_request(body(("jump", 1), foot_lock=True), MODEL, LIMITS, None)
    assert locked["foot_lock"] is True


def test_a_sequence_is_a_list_of_ids_and_frames_after_the_observed_ones():
    request = parse_request(
        body(("walk", 1), ("wave", 0.5), observed_frames=12), MODEL, LIMITS, observed_frames=30
    )
    assert request["actions"] == ["0:20", "2:10"] and request["action"] is None
    assert request["observed_frames"] == 12
    one = parse_request(body(("walk", 1)), MODEL, LIMITS, observed_frames=30)
    assert one["length"] == 30 + 20 and one["observed_frames"] == 30


STYLED = Model(["walk", "jump", "wave"], 20.0, guidance=True, style_names=("elderly", "active"),
               style_guidance=True)  # fmt: skip


def test_each_action_may_name_a_style():
    one = {"actions": [{"action": "walk", "seconds": 1, "style": "active"}], "guidance_style": 2}
    request = parse_request(one, STYLED, LIMITS, None)
    assert request["style"] == 1 and request["sampling"].guidance_style == 2
    items = [
        {"action": "walk", "seconds": 1, "style": "elderly"},
        {"action": "wave", "seconds": 0.5, "style": None},
    ]
    sequence = parse_request({"actions": items}, STYLED, LIMITS, None)
    assert sequence["actions"] == ["0/0:20", "2:10"] and sequence["style"] is None
    for payload, model, message in (
        ({"actions": [{"action": "walk", "seconds": 1, "style": "tired"}]}, STYLED, "unknown style 'tired'; styles: elderly, active"),
        ({"actions": [{"action": "walk", "seconds": 1, "style": "active"}]}, MODEL, "this prior has no styles"),
        (body(("walk", 1), guidance_style=2), MODEL, "guidance_style: this prior has no styles"),
    ):  # fmt: skip
        with pytest.raises(RequestError, match=message):
            parse_request(payload, model, LIMITS, None)


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (body(("run", 1)), "action 1: unknown action 'run'; actions: walk, jump, wave"),
        (
            body(("walk", 6), ("jump", 5)),
            "220 frames in all (11.0 s at 20 fps) exceed the limit of 200",
        ),
        (body(("walk", 0.01)), "under one frame"),
        (body(("walk", -2)), "seconds must be between"),
        (body(("walk", float("nan"))), "seconds must be a finite number"),
        ({"actions": [{"action": "walk"}]}, "seconds is missing"),
        (body(*[("walk", 1)] * 4), "at most 3 in a sequence"),
        ({"actions": "walk:2"}, "actions must be a list"),
        ({"actions": ["walk"]}, "expected {action, seconds}"),
        (body(("walk", 1), num_samples=5), "num_samples must be between 1 and 4"),
        (body(("walk", 1), num_samples=1.5), "num_samples must be a whole number"),
        (body(("walk", 1), num_samples=True), "num_samples must be a number"),
        (body(("walk", 1), top_k=0), "top_k must be between"),
        (body(("walk", 1), guidance=3), "trained without cond_dropout"),
        (body(("walk", 1), foot_lock="yes"), "foot_lock: true or false"),
        ("walk", "a JSON object"),
    ],
)
def test_bad_requests_name_the_problem(payload, message):
    with pytest.raises(RequestError) as refused:
        parse_request(payload, MODEL, LIMITS, None)
    assert message in str(refused.value)


def test_observed_frames_must_fit_the_upload():
    with pytest.raises(RequestError, match="observed_frames must be between 1 and 30"):
        parse_request(body(("walk", 1), observed_frames=31), MODEL, LIMITS, 30)


def test_limits_refuse_bad_config_values():
    with pytest.raises(ConfigError, match="demo.max_frames must be a positive whole number"):
        Limits(max_frames=0)
    with pytest.raises(ConfigError, match="demo.keep_results must be a positive whole number"):
        Settings(LIMITS, 4, 0, 8, RIGS, "cpu", 60)
    for bad in (0, -1.0, float("inf"), "60", True):
        with pytest.raises(ConfigError, match="demo.body_timeout_s must be a positive number"):
            Settings(LIMITS, 4, 8, 8, RIGS, "cpu", bad)


def test_demo_settings_refuse_bad_upload_sizes(compose_cfg):
    from posegpt.cli.demo import demo_settings

    assert demo_settings(compose_cfg("demo")).limits.max_upload_bytes == 8 * 2**20
    with pytest.raises(ConfigError, match="demo.max_upload_mb must be a positive number, got 'x'"):
        demo_settings(compose_cfg("demo", ["demo.max_upload_mb=x"]))


def npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def motion_npz(frames: int = 30, **extra) -> bytes:
    rng = np.random.default_rng(0)
    return npz_bytes(poses=rng.normal(0, 0.2, (frames, 72)), trans=np.zeros((frames, 3)), **extra)


def test_an_npz_upload_reads_poses_and_fps():
    upload = parse_upload(motion_npz(30, fps=np.float32(30)), RIGS, 2**24)
    assert upload.kind == "npz" and upload.rot6d.shape[0] == 30 and upload.fps == 30
    assert upload.rot6d.shape == (30, 24, 6) and upload.trans.shape == (30, 3)


def test_a_bvh_upload_of_the_smpl_rig_is_retargeted(tmp_path):
    aa = torch.zeros(25, 24, 3)
    aa[:, 18, 2] = torch.linspace(0, 1.2, 25)  # the left elbow bends
    trans = torch.zeros(25, 3)
    trans[:, 2] = torch.linspace(0, 1, 25)
    path = write_bvh(tmp_path / "m.bvh", axis_angle_to_matrix(aa), trans, fps=25)
    upload = parse_upload(path.read_bytes(), RIGS, 2**24)
    assert (
        upload.kind == "bvh (smpl)"
        and upload.rot6d.shape[0] == 25
        and upload.fps == pytest.approx(25)
    )
    travelled = upload.trans[-1] - upload.trans[0]
    assert travelled[2] == pytest.approx(1.0, abs=1e-3)


def test_a_real_bandai_namco_bvh_upload_is_retargeted(shared_data):
    path = sorted((shared_data / "bandai_namco_2").rglob("*.bvh"))[0]
    upload = parse_upload(path.read_bytes(), RIGS, 2**24)
    assert upload.kind == "bvh (bandai_namco)" and upload.rot6d.shape[0] > 10
    assert torch.isfinite(upload.rot6d).all()


def test_a_bvh_upload_takes_its_rigs_library_calibration(shared_data, tmp_path):
    """With its rig's library calibration, a BVH upload is retargeted with it (its poses
    map as the library's clips do, not as the upload alone would calibrate them);
    demo.calibrations reads the file, passes over an absent one, refuses one of another rig."""
    from posegpt.cli.demo import demo_calibrations

    clips = sorted((shared_data / "bandai_namco_2").rglob("*.bvh"))
    rig = RIGS["bandai_namco"]
    sums = CalibrationSums(rig)
    for clip in clips[:3]:
        sums.add(read_bvh(clip))
    library = sums.calibration("three clips")
    data = clips[20].read_bytes()
    poses, _ = retarget(read_bvh(clips[20]), rig, library)
    expected = axis_angle_to_rot6d(torch.from_numpy(poses).view(-1, 24, 3))
    upload = parse_upload(data, RIGS, 2**24, calibrations={"bandai_namco": library})
    assert torch.allclose(upload.rot6d, expected, atol=1e-6)
    assert not torch.allclose(parse_upload(data, RIGS, 2**24).rot6d, expected, atol=1e-3)
    path = str(library.write(tmp_path / "calibration-bandai_namco.json"))
    read = demo_calibrations({"bandai_namco": path, "smpl": None}, RIGS)
    assert list(read) == ["bandai_namco"] and read["bandai_namco"].digest == library.digest
    assert demo_calibrations({"bandai_namco": str(tmp_path / "absent.json")}, RIGS) == {}
    with pytest.raises(ConfigError, match=r"demo\.calibrations\.smpl=.*made for rig 'bandai"):
        demo_calibrations({"smpl": path}, RIGS)
    with pytest.raises(ConfigError, match=r"demo\.calibrations\.cmu: no such rig"):
        demo_calibrations({"cmu": path}, RIGS)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "the file is empty"),
        (b"plain text, not motion", "not a motion file"),
        (b"\x89PNG\r\n\x1a\n" + bytes(64), "not a motion file"),
        (b"PK\x03\x04 broken zip", "not a readable npz"),
        (motion_npz(10)[:-40], "not a readable npz|cannot be read"),
        (b"HIERARCHY\nROOT Hips\n{\n", "upload"),
    ],
)
def test_bad_uploads_are_refused(data, message):
    with pytest.raises(RequestError, match=message):
        parse_upload(data, RIGS, 2**24)


def test_npz_uploads_are_checked_without_pickle_or_unpacking_bombs():
    pickled = npz_bytes(poses=np.array([{"a": 1}], dtype=object), trans=np.zeros((1, 3)))
    with pytest.raises(RequestError, match="allow_pickle=False"):
        parse_upload(pickled, RIGS, 2**24)
    bomb = io.BytesIO()
    np.savez_compressed(bomb, poses=np.zeros((40 * 2**20 // 8 // 72, 72)), trans=np.zeros((1, 3)))
    assert len(bomb.getvalue()) < 2**20
    with pytest.raises(RequestError, match="unpacks to 40 MiB, over the limit of 16 MiB"):
        parse_upload(bomb.getvalue(), RIGS, 2**24)
    header = io.BytesIO()  # an .npy header declaring 10^13 x 3 floats, and no data
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f4", "fortran_order": False, "shape": (10**13, 3)}
    )
    declared = io.BytesIO()
    with zipfile.ZipFile(declared, "w") as z:
        z.writestr("poses.npy", header.getvalue())
    with pytest.raises(RequestError, match="unpacks to 114440918 MiB"):
        parse_upload(declared.getvalue(), RIGS, 2**24)
    with pytest.raises(RequestError, match="needs 'trans'"):
        parse_upload(npz_bytes(rot=np.zeros(3)), RIGS, 2**24)
    with pytest.raises(RequestError, match="NaN or inf"):
        parse_upload(npz_bytes(poses=np.full((2, 72), np.nan), trans=np.zeros((2, 3))), RIGS, 2**24)


@pytest.mark.parametrize("method", [zipfile.ZIP_DEFLATED, zipfile.ZIP_LZMA])
def test_corrupt_compressed_members_are_refused(method):
    packed = io.BytesIO()
    with zipfile.ZipFile(packed, "w", method) as z:
        z.writestr("poses.npy", npz_member(np.zeros((30, 72))))
        z.writestr("trans.npy", npz_member(np.zeros((30, 3))))
    data = bytearray(packed.getvalue())
    start = data.index(b"poses.npy") + len("poses.npy")
    data[start + 5 : start + 60] = bytes(55)  # the compressed stream, zeroed
    with pytest.raises(RequestError, match="upload: not a readable npz"):
        parse_upload(bytes(data), RIGS, 2**24)


def npz_member(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


CAP = Limits().max_upload_bytes  # the demo's upload cap (8 MiB)


def peak_bytes(call) -> int:
    """The most memory Python and numpy held at once during ``call()`` (tracemalloc)."""
    tracemalloc.start()
    try:
        call()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak


def header_bomb() -> bytes:
    """An npz member whose .npy header (format 2.0) declares 48 MiB of padding: deflated,
    a few KiB; its unpacked size is within the demo's default limit (64 MiB)."""
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (2, 72), }"
    header += b" " * (48 * 2**20) + b"\n"
    npy = b"\x93NUMPY\x02\x00" + struct.pack("<I", len(header)) + header + bytes(2 * 72 * 8)
    packed = io.BytesIO()
    with zipfile.ZipFile(packed, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("poses.npy", npy)
    return packed.getvalue()


def bzip2_bomb() -> bytes:
    """A bzip2 member of 64 MiB of zeros (112 bytes packed) whose zip entry says 1 KiB."""
    packed = io.BytesIO()
    with zipfile.ZipFile(packed, "w", zipfile.ZIP_BZIP2) as z:
        z.writestr("poses.npy", bytes(64 * 2**20))
    data = bytearray(packed.getvalue())
    entry = data.index(b"PK\x01\x02")
    data[entry + 24 : entry + 28] = struct.pack("<I", 1024)  # the declared unpacked size
    return bytes(data)


def members_bomb() -> bytes:
    """95,000 empty members (7.7 MiB): listing them takes ~50 MiB."""
    packed = io.BytesIO()
    with zipfile.ZipFile(packed, "w") as z:
        for i in range(95_000):
            z.writestr(f"{i:x}", b"")
    return packed.getvalue()


@pytest.mark.parametrize(
    ("bomb", "message"),
    [
        (header_bomb, r"an \.npy header of 50331709 bytes, over numpy's limit of 10000"),
        (bzip2_bomb, "compressed in a way numpy never writes"),
        (members_bomb, "an npz of 95000 members, over the limit of 64"),
    ],
)
def test_npz_bombs_are_refused_within_twice_the_upload_cap(bomb, message):
    data = bomb()
    assert len(data) <= CAP

    def upload() -> None:
        with pytest.raises(RequestError, match=message):
            parse_upload(data, RIGS, Limits().max_unpacked_bytes)

    assert peak_bytes(upload) < 2 * CAP


@pytest.mark.parametrize(("frames", "extra_joints"), [(2_000, 970), (20_000, 0)])
def test_a_bvh_upload_is_retargeted_only_as_far_as_a_request_can_use(frames, extra_joints):
    data = bvh_bomb(frames, extra_joints)
    assert len(data) <= CAP
    keep = 301  # 200 frames at 20 fps of this 30 fps file, and one more
    kept = []

    def upload() -> None:
        kept.append(parse_upload(data, RIGS, 2**24, lambda fps: math.ceil(200 * fps / 20) + 1))

    assert peak_bytes(upload) < 2 * CAP
    assert kept[0].kind == "bvh (smpl)" and kept[0].rot6d.shape[0] == keep


def test_a_bvh_upload_of_a_few_frames_is_read_whole():
    upload = parse_upload(bvh_bomb(40, 2), RIGS, 2**24, lambda fps: 301)
    assert upload.rot6d.shape[0] == 40
    with pytest.raises(RequestError, match="truncated: 'Frames: 500'"):
        parse_upload(
            bvh_bomb(40, 2).replace(b"Frames: 40", b"Frames: 500"), RIGS, 2**24, lambda fps: 301
        )


def test_a_bvh_of_an_unknown_rig_names_the_rigs_tried():
    text = "HIERARCHY\nROOT Root\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
    text += " End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.05\n0 0 0\n"
    with pytest.raises(RequestError, match=r"match no supported rig \(smpl, bandai_namco\)"):
        parse_upload(text.encode(), RIGS, 2**24)


def test_the_queue_runs_jobs_refuses_when_full_and_keeps_the_newest(tmp_path):
    gate = threading.Event()

    def run(job):
        gate.wait(10)
        if job.request["n"] == 2:
            raise BadInputError("a refused request")
        if job.request["n"] == 3:
            raise RuntimeError("a bug")
        job.folder.mkdir(parents=True)
        return job.request["n"]

    jobs = JobQueue(run, tmp_path, size=2, keep=2)
    first = jobs.submit({"n": 1})
    while first.state != "running":
        time.sleep(0.01)
    queued = [jobs.submit({"n": n}) for n in (2, 3)]
    assert [jobs.position(j) for j in queued] == [0, 1]
    with pytest.raises(Busy, match="busy: 2 requests are already waiting"):
        jobs.submit({"n": 4})
    gate.set()
    while queued[-1].state not in ("done", "failed"):
        time.sleep(0.01)
    assert first.result == 1 and first.state == "done"
    assert queued[0].error == "a refused request"
    assert queued[1].error == "internal error: RuntimeError: a bug"
    assert jobs.get(first.id) is None and not first.folder.exists()  # dropped: keep=2
    later = jobs.submit({"n": 5})
    while later.state != "done":
        time.sleep(0.01)
    assert later.result == 5  # the worker survived the bug
    jobs.close()
    with pytest.raises(Busy, match="the server is stopping"):
        jobs.submit({"n": 6})


def fake_run(folder: Path, stage: str = "prior", age: float = 0.0) -> Path:
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.yaml").write_text(json.dumps({"stage": {"name": stage}}))
    ckpt = folder / "checkpoints" / "last.ckpt"
    ckpt.write_bytes(b"")
    stamp = time.time() - age
    os.utime(ckpt, (stamp, stamp))
    return ckpt


def test_the_demo_serves_ckpt_run_or_the_newest_quickstart_prior(tmp_path):
    logs = tmp_path / "logs"
    with pytest.raises(ConfigError, match="run `make quickstart` first"):
        demo_checkpoint(None, None, logs)
    quickstart = logs / "train" / "quickstart"
    old = fake_run(quickstart / "2026-01-01" / "prior", age=100)
    new = fake_run(quickstart / "2026-01-02" / "prior", age=10)
    fake_run(quickstart / "2026-01-02" / "vq", stage="vq")
    assert demo_checkpoint(None, None, logs) == new
    assert demo_checkpoint(None, str(quickstart / "2026-01-01"), logs) == old
    assert demo_checkpoint(None, str(quickstart / "2026-01-01" / "prior"), logs) == old
    assert demo_checkpoint(str(new), None, logs) == new
    with pytest.raises(CheckpointError, match="no such file"):
        demo_checkpoint(str(tmp_path / "none.ckpt"), None, logs)
    with pytest.raises(ConfigError, match="not both"):
        demo_checkpoint(str(new), str(quickstart), logs)
    with pytest.raises(CheckpointError, match="no prior checkpoint"):
        demo_checkpoint(None, str(tmp_path), logs)


class InfoOnly:
    """What the app needs of a demo to answer /api/info."""

    def info(self) -> dict:
        return {"actions": ["walk"]}


@contextmanager
def serving(app) -> Iterator[str]:
    """``app`` served by uvicorn on a thread, at a free port of 127.0.0.1: its address."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.01)
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(10)


def get(url: str, headers: dict[str, str] | None = None) -> tuple[int, dict, bytes]:
    """(status, headers, body) of a GET."""
    request = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return response.status, dict(response.headers), response.read()
    except urllib.error.HTTPError as err:
        return err.code, dict(err.headers), err.read()


def test_a_network_bind_answers_only_requests_with_its_token():
    app = create_app(InfoOnly(), "0.0.0.0", token="s3cret-token")
    with serving(app) as url:
        refused = {
            "none": get(url + "/api/info"),
            "rebound": get(url + "/api/info", {"Host": "evil.example:7860"}),
            "wrong": get(url + "/api/info?token=guess"),
            "bearer": get(url + "/api/info", {"Authorization": "Bearer guess"}),
        }
        page = get(url + "/?token=s3cret-token")  # the printed address
        cookie = page[1]["set-cookie"].split(";")[0]
        by_cookie = get(url + "/static/app.js", {"Cookie": cookie})
        by_header = get(url + "/api/info", {"Authorization": "Bearer s3cret-token"})
    for status, _, body in refused.values():
        assert status == 403 and b"open the address the demo printed at start" in body
    assert page[0] == 200 and b"<html" in page[2].lower()
    assert "HttpOnly" in page[1]["set-cookie"] and "SameSite=strict" in page[1]["set-cookie"]
    assert by_cookie[0] == 200 and by_header[0] == 200
    assert json.loads(by_header[2]) == {"actions": ["walk"]}
    tokens = {create_app(InfoOnly(), "0.0.0.0").state.token for _ in range(2)}
    assert len(tokens) == 2 and min(map(len, tokens)) >= 32  # random, a new one each start
    assert create_app(InfoOnly()).state.token is None  # loopback: the Host check only


def test_allowed_hosts_refuse_other_names_even_with_the_token():
    bearer = {"Authorization": "Bearer s3cret-token"}
    network = create_app(InfoOnly(), "0.0.0.0", ["Demo.lan"], token="s3cret-token")
    loopback = create_app(InfoOnly(), "127.0.0.1", ["demo.lan"])
    with serving(network) as url:
        named = get(url + "/api/info", {**bearer, "Host": "demo.lan:7860"})
        rebound = get(url + "/api/info", {**bearer, "Host": "evil.example:7860"})
    with serving(loopback) as url:
        proxied = get(url + "/api/info", {"Host": "demo.lan"})
        other = get(url + "/api/info", {"Host": "evil.example"})
    assert named[0] == 200 and proxied[0] == 200
    assert rebound[0] == 403 and other[0] == 403
    assert b"loopback host names and demo.allowed_hosts only" in rebound[2]
    for bad in ("demo.lan:7860", "", "http://x", 7):
        with pytest.raises(ConfigError, match="demo.allowed_hosts: .* is not a host name"):
            check_allowed_hosts([bad])
    with pytest.raises(ConfigError, match="demo.allowed_hosts must be a list"):
        check_allowed_hosts("demo.lan")
    assert check_allowed_hosts(["[::1]", "Demo.LAN"]) == ("::1", "demo.lan")
