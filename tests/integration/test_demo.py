"""python demo.py over HTTP: generation, downloads, refusals, a burst of 20 requests, and
the entry point's own errors."""

from __future__ import annotations

import gc
import http.client
import io
import json
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from urllib.parse import urlsplit

import numpy as np
import pygltflib
import pytest

from posegpt.data.bvh import parse_bvh
from tests.demo_server import Server
from tests.demo_uploads import bvh_bomb

REQUEST = {"actions": [{"action": "walk", "seconds": 2}], "num_samples": 2, "seed": 3}


def generate(server: Server, body: dict) -> dict:
    status, job = server.request("/api/generate", body)
    assert status == 202, job
    job = server.wait(job["id"])
    assert job["state"] == "done", job
    return job


def test_info_names_the_actions_and_limits(demo: Server):
    status, info = demo.request("/api/info")
    assert status == 200
    assert "walk" in info["actions"] and info["fps"] == 20
    assert info["limits"]["max_frames"] == 400 and info["limits"]["max_samples"] == 4
    assert info["rigs"] == ["smpl", "bandai_namco"]
    assert info["rig_download"] == "cmu"


def test_a_sequence_generates_its_frames_and_downloads(demo: Server):
    body = {
        "actions": [{"action": "walk", "seconds": 0.75}, {"action": "jump", "seconds": 1.25}],
        "num_samples": 2,
        "seed": 1,
    }
    job = generate(demo, body)
    _, motion = demo.request(f"/api/jobs/{job['id']}/motion")
    assert [s["frames"] for s in motion["samples"]] == [40, 40]
    sample = motion["samples"][0]
    assert len(sample["joints"]) == 40 * 24 * 3
    per_frame = [sample["labels"][i] for i in sample["frame_label"]]
    assert per_frame == ["walk"] * 15 + ["jump"] * 25
    bvh = parse_bvh(demo.download(f"/api/jobs/{job['id']}/1.bvh").decode())
    assert bvh.num_frames == 40 and bvh.fps == pytest.approx(20)
    on_rig = parse_bvh(demo.download(f"/api/jobs/{job['id']}/1.cmu.bvh").decode())
    assert on_rig.num_frames == 40 and on_rig.joint_names[:3] == ("Hips", "LHipJoint", "LeftUpLeg")
    with np.load(io.BytesIO(demo.download(f"/api/jobs/{job['id']}/samples.npz"))) as npz:
        assert npz["joints"].shape == (2, 40, 24, 3)
        assert npz["frame_action"].shape == (2, 40)
    gif = demo.download(f"/api/jobs/{job['id']}/0.gif")
    assert gif[:6] in (b"GIF87a", b"GIF89a")
    gltf = pygltflib.GLTF2.load_from_bytes(demo.download(f"/api/jobs/{job['id']}/1.glb"))
    (animation,) = gltf.animations
    assert animation.name == "sample_001_walk"
    assert gltf.accessors[animation.samplers[0].input].count == 40


def test_a_motion_continues_an_uploaded_npz(demo: Server, tmp_path):
    first = generate(demo, REQUEST)
    with np.load(io.BytesIO(demo.download(f"/api/jobs/{first['id']}/samples.npz"))) as npz:
        buffer = io.BytesIO()
        np.savez(buffer, poses=npz["poses"][0], trans=npz["trans"][0], fps=npz["fps"])
        observed = npz["joints"][0, :10]
    status, upload = demo.request("/api/upload", buffer.getvalue())
    assert status == 200, upload
    assert upload["frames"] == 40 and upload["kind"] == "npz"
    body = {**REQUEST, "observed": upload["id"], "observed_frames": 10, "num_samples": 1}
    job = generate(demo, body)
    _, motion = demo.request(f"/api/jobs/{job['id']}/motion")
    joints = np.array(motion["samples"][0]["joints"]).reshape(-1, 24, 3)
    assert joints.shape[0] == 10 + 40
    np.testing.assert_allclose(joints[:10], observed, atol=2e-3)


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ({"actions": [{"action": "fly", "seconds": 2}]}, "unknown action 'fly'"),
        ({"actions": [{"action": "walk", "seconds": 30}]}, "exceed the limit of 400"),
        ({"actions": [{"action": "walk", "seconds": 0}]}, "under one frame"),
        ({"actions": [{"action": "walk", "seconds": -1}]}, "seconds must be between"),
        ({"actions": []}, "actions must be a list"),
        ({**REQUEST, "num_samples": 50}, "num_samples must be between 1 and 4"),
        ({**REQUEST, "temperature": "hot"}, "temperature must be a number"),
        ({**REQUEST, "top_p": 2}, "top_p must be between"),
        ({**REQUEST, "observed": "0" * 32}, "no such upload"),
        ([1, 2], "a JSON object"),
    ],
)
def test_bad_requests_are_refused_naming_the_problem(demo: Server, body, message):
    status, answer = demo.request("/api/generate", body)
    assert status == 400
    assert message in answer["error"]


def test_bad_uploads_and_unknown_paths_are_refused(demo: Server):
    status, answer = demo.request("/api/upload", b"just some text")
    assert status == 400 and "not a motion file" in answer["error"]
    status, answer = demo.request("/api/upload", b"\0" * (9 * 2**20))
    assert status == 413 and "upload: over the limit of 8 MiB" in answer["error"]
    for bad in (b"{not json", b"[" * 100000 + b"]" * 100000, b'{"seed": ' + b"9" * 5000 + b"}"):
        status, answer = demo.request("/api/generate", bad)
        assert status == 400 and "not JSON" in answer["error"]
    status, answer = demo.request("/api/generate", {**REQUEST, "seed": 10**400})
    assert status == 400 and "seed must be between 0 and" in answer["error"]
    huge_fps = io.BytesIO()
    np.savez(huge_fps, poses=np.zeros((2, 72)), trans=np.zeros((2, 3)), fps=1e-4)
    status, answer = demo.request("/api/upload", huge_fps.getvalue())
    assert status == 400 and "'fps' must be between 1 and 1000" in answer["error"]
    for path in ("/api/jobs/../../etc/passwd", "/api/jobs/" + "f" * 32, "/static/../demo.py"):
        status, _ = demo.request(path)
        assert status == 404
    job = generate(demo, REQUEST)
    status, answer = demo.request(f"/api/jobs/{job['id']}/7.bvh")
    assert status == 404 and "this job has 2" in answer["error"]
    for name in ("0.exe", "abc.bvh", "..%2F..%2Fdemo.py", "-1.bvh"):
        status, answer = demo.request(f"/api/jobs/{job['id']}/{name}")
        assert status == 404 and "error" in answer
    assert demo.request("/api/info")[0] == 200  # still serving


def test_other_sites_and_host_names_are_refused(demo: Server):
    port = demo.url.rsplit(":", 1)[1]
    evil = {"Origin": "http://evil.example"}
    status, answer = demo.request("/api/generate", REQUEST, headers=evil)
    assert status == 403 and "another site" in answer["error"]
    for host in (f"evil.example:{port}", "[::1", f"127.0.0.1.nip.io:{port}"):
        status, answer = demo.request("/api/info", headers={"Host": host})
        assert status == 403 and "loopback" in answer["error"]
    status, _ = demo.request("/api/info", headers={"Host": f"localhost:{port}"})
    assert status == 200
    status, _ = demo.request("/api/generate", REQUEST, headers={"Origin": demo.url})
    assert status == 202
    plain = {"Content-Type": "text/plain"}
    status, answer = demo.request("/api/generate", json.dumps(REQUEST).encode(), headers=plain)
    assert status == 400 and "application/json" in answer["error"]


def slow_upload(demo: Server) -> socket.socket:
    """An upload whose client sends its headers and 4 bytes of a 1 MiB body, then waits."""
    address = urlsplit(demo.url)
    sock = socket.create_connection((address.hostname, address.port), timeout=20)
    head = f"POST /api/upload HTTP/1.1\r\nHost: {address.netloc}\r\nContent-Length: {2**20}\r\n"
    sock.sendall(head.encode() + b"\r\nPK\x03\x04")
    return sock


def test_a_slow_body_is_cut_off_and_frees_its_upload_place(demo: Server):
    buffer = io.BytesIO()
    np.savez(buffer, poses=np.zeros((20, 72)), trans=np.zeros((20, 3)))
    slow = [slow_upload(demo) for _ in range(2)]  # the two places uploads are read in
    end = time.monotonic() + 10
    status, answer = 200, {}
    while status == 200 and time.monotonic() < end:  # until both slow ones hold a place
        status, answer = demo.request("/api/upload", buffer.getvalue())
    assert status == 503 and "busy" in answer["error"]
    for sock in slow:  # demo.body_timeout_s=2 later, each is answered
        with sock:
            reply = http.client.HTTPResponse(sock)
            reply.begin()
            assert reply.status == 408
            answer = json.loads(reply.read())
        assert answer["error"] == "upload: the body took over 2 s to arrive (demo.body_timeout_s)"
    status, upload = demo.request("/api/upload", buffer.getvalue())
    assert status == 200 and upload["frames"] == 20


def test_a_small_bvh_upload_takes_little_memory(demo: Server):
    """2,000 frames of an SMPL-rig BVH with 970 more joints of no channels (0.05 MiB):
    retargeted whole it took 364 MiB; only the frames a request can use, of the rig's
    joints, are."""
    bomb = bvh_bomb(2_000, 970)
    before = demo.rss_bytes(peak=True)
    status, upload = demo.request("/api/upload", bomb)
    assert status == 200 and upload["frames"] == 400 and upload["kind"] == "bvh (smpl)"
    grown = demo.rss_bytes(peak=True) - before
    assert grown < 64 * 2**20, f"peak RSS grew by {grown / 2**20:.0f} MiB"


def test_uploads_are_resampled_and_nulls_take_the_defaults(demo: Server):
    buffer = io.BytesIO()
    np.savez(buffer, poses=np.zeros((60, 72)), trans=np.zeros((60, 3)), fps=40.0)
    status, upload = demo.request("/api/upload", buffer.getvalue())
    assert status == 200 and upload["frames"] == 30 and upload["fps"] == 20
    body = {**REQUEST, "observed": upload["id"], "observed_frames": None, "top_k": None}
    job = generate(demo, {**body, "guidance": None, "seed": None})
    _, motion = demo.request(f"/api/jobs/{job['id']}/motion")
    assert motion["observed"] == 30
    assert motion["samples"][0]["frames"] == 30 + 40


def test_a_burst_of_20_requests_is_answered_or_refused_and_memory_returns(demo: Server):
    generate(demo, REQUEST)  # warm: the allocator's pools and the first-call costs
    gc.collect()
    before = demo.rss_bytes()
    with ThreadPoolExecutor(20) as pool:
        answers = list(pool.map(lambda _: demo.request("/api/generate", REQUEST), range(20)))
    accepted = [job for status, job in answers if status == 202]
    refused = [job for status, job in answers if status != 202]
    assert accepted, answers
    assert refused, "a queue of 2 refused none of 20 simultaneous requests"
    for job in refused:
        assert "busy" in job["error"]
    assert {status for status, _ in answers} <= {202, 503}
    for job in accepted:
        assert demo.wait(job["id"])["state"] == "done"
    time.sleep(0.5)
    after = demo.rss_bytes()
    assert after <= 1.1 * before, f"RSS {before / 2**20:.0f} -> {after / 2**20:.0f} MiB"
    assert demo.process.poll() is None
    generate(demo, REQUEST)


def test_demo_without_a_trained_prior_says_to_run_quickstart(compose_cfg, tmp_path, capsys):
    from posegpt.cli.demo import demo

    cfg = compose_cfg("demo", [f"paths.log_dir={tmp_path / 'logs'}"])
    with pytest.raises(SystemExit) as exit_status:
        demo(cfg)
    assert exit_status.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "run `make quickstart` first" in lines[0], lines
