"""The demo page in a real headless Chromium (Debian's chromium, driven by Playwright):
generate, play, orbit, download, and the errors shown on the page.

Skipped where chromium or playwright is absent, unless POSEGPT_REQUIRE_BROWSER=1 (set by
.ci/run, which installs both), where that is a failure."""

from __future__ import annotations

import io
import os
import re
import shutil
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from posegpt.data.bvh import read_bvh
from tests.clients import require_client
from tests.demo_server import Server


def _chromium() -> str:
    found = os.environ.get("POSEGPT_CHROMIUM") or shutil.which("chromium")
    missing = None
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing = "the playwright package"
    if not found:
        missing = "chromium (apt-get install chromium)"
    require_client(missing, "POSEGPT_REQUIRE_BROWSER")
    return found


@pytest.fixture(scope="module")
def browser():
    executable = _chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=["--no-sandbox"])
        yield browser
        browser.close()


@pytest.fixture
def page(browser, demo: Server):
    page = browser.new_page(viewport={"width": 1200, "height": 800}, accept_downloads=True)
    errors: list[str] = []
    page.on("pageerror", lambda err: errors.append(str(err)))
    page.goto(demo.url + "/")
    page.wait_for_selector("body[data-state=ready]", state="attached", timeout=15000)
    yield page
    page.close()
    assert not errors, errors


def set_actions(page, actions: list[tuple[str, float]]) -> None:
    """Fill the action rows of the form with (action, seconds)."""
    while page.locator(".action-row").count() < len(actions):
        page.click("#add-action")
    while page.locator(".action-row").count() > len(actions):
        page.locator(".action-row button").last.click()
    for row, (action, seconds) in zip(page.locator(".action-row").all(), actions, strict=True):
        row.locator("select.action").select_option(action)
        assert row.locator("select.style").is_hidden()  # the demo's prior has no styles
        row.locator("input.seconds").fill(str(seconds))


def press_generate(page, expect: str = "done") -> None:
    page.click("#generate")
    page.wait_for_selector(
        "body[data-state=done], body[data-state=error]", state="attached", timeout=30000
    )
    state = page.evaluate("document.body.dataset.state")
    error = page.inner_text("#error") if page.is_visible("#error") else ""
    assert state == expect, error


def seek(page, frame: int) -> None:
    page.eval_on_selector(
        "#scrubber", "(el, f) => { el.value = f; el.dispatchEvent(new Event('input')); }", frame
    )


def view_image(page, index: int = 0) -> np.ndarray:
    png = page.locator(".view canvas").nth(index).screenshot()
    return iio.imread(io.BytesIO(png))[..., :3].astype(int)


def changed_fraction(a: np.ndarray, b: np.ndarray) -> float:
    return float((np.abs(a - b).sum(-1) > 30).mean())


def test_generate_plays_in_3d_and_downloads_a_bvh(page, tmp_path: Path):
    set_actions(page, [("jump", 2)])
    page.fill("#num-samples", "2")
    press_generate(page)
    assert page.locator(".view canvas").count() == 2
    assert page.locator(".view .current-action").first.inner_text() == "jump"
    page.click("#play")  # pause
    seek(page, 0)
    start = view_image(page)
    seek(page, 30)
    later = view_image(page)
    assert changed_fraction(start, later) > 0.002, "the view did not change between frames"
    box = page.locator(".view canvas").first.bounding_box()
    page.mouse.move(box["x"] + 100, box["y"] + 100)
    page.mouse.down()
    page.mouse.move(box["x"] + 220, box["y"] + 140, steps=5)
    page.mouse.up()
    assert changed_fraction(later, view_image(page)) > 0.01, "orbiting did not move the view"
    with page.expect_download() as download:
        page.locator("#downloads a.bvh").first.click()
    path = tmp_path / "sample.bvh"
    download.value.save_as(path)
    motion = read_bvh(path)
    assert motion.num_frames == 40 and motion.fps == pytest.approx(20)
    with page.expect_download() as download:
        page.locator("#downloads a.glb").first.click()
    assert download.value.suggested_filename == "sample_000_jump.glb"


def frame_after(page, seconds: float) -> int:
    page.wait_for_timeout(seconds * 1000)
    return int(page.evaluate("document.body.dataset.frame"))


def test_a_sequence_plays_pauses_and_shows_the_action_in_force(page):
    set_actions(page, [("walk", 1), ("wave", 2)])
    page.fill("#num-samples", "1")
    for _ in range(2):  # the second time too: one click of the button toggles once
        press_generate(page)
        assert frame_after(page, 0) != frame_after(page, 0.5), "playback does not advance"
        page.click("#play")
        assert page.inner_text("#play") == "Play"
        paused = frame_after(page, 0.1)
        assert frame_after(page, 0.5) == paused, "pause does not stop playback"
    seek(page, 5)
    assert page.inner_text(".view .current-action") == "walk"
    seek(page, 45)
    assert page.inner_text(".view .current-action") == "wave"
    assert page.inner_text("#time").startswith("2.25 s / 3.00 s")


def test_errors_show_on_the_page_and_a_normal_request_still_works(page):
    page.eval_on_selector(".action-row select", "el => el.add(new Option('fly', 'fly'))")
    set_actions(page, [("fly", 2)])
    press_generate(page, expect="error")
    assert "unknown action 'fly'" in page.inner_text("#error")
    set_actions(page, [("walk", 100)])
    press_generate(page, expect="error")
    assert "exceed the limit of 400" in page.inner_text("#error")
    page.set_input_files(
        "#observed-file",
        files=[{"name": "../notes.txt", "mimeType": "text/plain", "buffer": b"hi"}],
    )
    page.wait_for_selector("#error:not([hidden])")
    assert "not a motion file" in page.inner_text("#error")
    set_actions(page, [("walk", 1.5)])
    press_generate(page)
    assert not page.is_visible("#error")
    assert page.locator(".view canvas").count() == 2


def test_an_uploaded_bvh_is_continued(page, demo: Server, tmp_path: Path):
    _, job = demo.request(
        "/api/generate", {"actions": [{"action": "run", "seconds": 2}], "num_samples": 1}
    )
    assert demo.wait(job["id"])["state"] == "done"
    bvh = tmp_path / "observed.bvh"
    bvh.write_bytes(demo.download(f"/api/jobs/{job['id']}/0.bvh"))
    page.set_input_files("#observed-file", str(bvh))
    page.wait_for_selector("#observed-frames:not([disabled])")
    assert page.inner_text("#observed-info").startswith("bvh (smpl): 40 frames")
    page.fill("#observed-frames", "12")
    set_actions(page, [("run", 1)])
    page.fill("#num-samples", "1")
    press_generate(page)
    assert page.inner_text("#time").endswith("/ 1.60 s")
    page.click("#play")
    seek(page, 5)
    assert page.inner_text(".view .current-action") == "observed"
    seek(page, 20)
    assert page.inner_text(".view .current-action") == "run"


@pytest.fixture(scope="module")
def network_demo(tmp_path_factory: pytest.TempPathFactory, scored_prior: tuple[Path, dict]):
    """``python demo.py`` bound to a non-loopback address (127.0.0.2, still this machine
    only): every request needs the token it prints."""
    from tests.demo_server import demo_server

    ckpt = scored_prior[0] / "checkpoints" / "last.ckpt"
    overrides = ["demo.host=127.0.0.2", "demo.max_samples=4"]
    with demo_server(ckpt, tmp_path_factory.mktemp("network_demo"), overrides) as server:
        yield server


def test_on_a_network_bind_the_printed_address_opens_a_working_page(
    browser, network_demo: Server, tmp_path: Path
):
    printed = re.search(r"open (http://\S+/\?token=\S+)", "".join(network_demo.output))
    assert printed, network_demo.output
    token = printed.group(1).rpartition("=")[2]
    page = browser.new_page(accept_downloads=True)
    try:
        page.goto(network_demo.url + "/")
        assert "open the address the demo printed at start" in page.content()
        page.goto(f"{network_demo.url}/?token={token}")
        page.wait_for_selector("body[data-state=ready]", state="attached", timeout=15000)
        set_actions(page, [("walk", 1)])
        page.fill("#num-samples", "1")
        press_generate(page)
        with page.expect_download() as download:  # a link: the cookie carries the token
            page.locator("#downloads a.bvh").first.click()
        download.value.save_as(tmp_path / "sample.bvh")
        assert read_bvh(tmp_path / "sample.bvh").num_frames == 20
    finally:
        page.close()
