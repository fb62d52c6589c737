"""Sliding-window generation (posegpt.sampling.long): the window plan, the fade at a
shift, and a long motion from tiny random models, window by window."""

from __future__ import annotations

import pytest
import torch
from hydra.utils import instantiate

from posegpt.body.rotations import matrix_to_rot6d
from posegpt.errors import ConfigError
from posegpt.models.gpt import MotionGPT
from posegpt.sampling import long as long_motion
from posegpt.sampling.long import _fade, check_windows, generate_long, switch_frames, window_plan
from posegpt.sampling.motion import Generated
from posegpt.sampling.settings import SamplingSettings
from tests.unit.test_generate import NET


def test_windows_cover_the_motion_within_their_length_and_begin_at_every_switch():
    assert window_plan(100, 64, 32, []) == [(0, 64), (64, 96), (96, 100)]
    assert window_plan(100, 64, 32, [40, 41]) == [(0, 40), (40, 41), (41, 73), (73, 100)]
    assert window_plan(50, 64, 32, [], start=10) == [(10, 42), (42, 50)]
    for begin, end in window_plan(1200, 64, 16, [300, 333]):
        assert end - begin <= (64 if begin == 0 else 48)
    with pytest.raises(ConfigError, match="within the window"):
        window_plan(100, 64, 64, [])
    labels = torch.tensor([[0, 0, 1, 1, 1], [2, 2, 2, 0, 0]])
    assert switch_frames(labels) == [2, 3]
    hot = torch.nn.functional.one_hot(labels, 3)
    assert switch_frames(hot) == [2, 3]


def test_a_switch_context_must_fit_the_window():
    """A window at a switch adds up to window - context frames after its switch_context:
    more than the context would pass the window (24 + 24 = 48 of 32), none would start
    the new action at the origin."""
    check_windows(32, 8)
    check_windows(32, 8, None)
    check_windows(32, 8, 1)
    check_windows(32, 8, 8)
    for bad in (24, 9, 0, -1):
        with pytest.raises(
            ConfigError, match=f"switch_context={bad} must be from 1 to the context"
        ):
            check_windows(32, 8, bad)


def test_a_bad_switch_context_is_refused_before_any_window(monkeypatch):
    vq = instantiate(NET).eval()
    gpt = MotionGPT(2, 16, 3, width=32, num_layers=1, heads=2, head_dim=8, ff_dim=64).eval()
    monkeypatch.setattr(long_motion, "generate", None)  # never reached
    labels = torch.tensor([[0] * 30 + [2] * 34])
    for bad in (24, 0):
        with pytest.raises(ConfigError, match=f"switch_context={bad}"):
            generate_long(gpt, vq, labels, 64, window=32, context=8, switch_context=bad)


def test_the_fade_moves_from_the_old_frames_to_the_new_ones():
    eye = torch.eye(3).expand(1, 4, 24, 3, 3)
    turn = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).expand_as(eye)
    old_t, new_t = torch.zeros(1, 4, 3), torch.ones(1, 4, 3)
    rot, trans = _fade(eye, old_t, turn, new_t)
    assert torch.allclose(trans[0, :, 0], torch.tensor([0.2, 0.4, 0.6, 0.8]))
    assert torch.allclose(rot @ rot.transpose(-1, -2), torch.eye(3).expand_as(rot), atol=1e-5)
    # the rotation moves monotonically from the old one towards the new one
    angle = torch.atan2(rot[0, :, 0, 1, 0], rot[0, :, 0, 0, 0])
    assert (angle.diff() > 0).all() and 0 < angle[0] < angle[-1] < torch.pi / 2


def test_a_long_sequence_is_generated_window_by_window(monkeypatch):
    torch.manual_seed(0)
    vq = instantiate(NET).eval()
    gpt = MotionGPT(2, 16, 3, width=32, num_layers=1, heads=2, head_dim=8, ff_dim=64).eval()
    calls, outputs = [], []
    generate = long_motion.generate

    def spying(gpt, vq, action, length, observed=None, **kwargs):
        calls.append((action.tolist(), length.tolist(), None if observed is None else observed))
        outputs.append(generate(gpt, vq, action, length, observed=observed, **kwargs))
        return outputs[-1]

    monkeypatch.setattr(long_motion, "generate", spying)
    labels = torch.tensor([0] * 30 + [2] * 50 + [1] * 20).expand(2, -1)

    def seeded_run() -> Generated:
        return generate_long(
            gpt,
            vq,
            labels,
            100,
            window=32,
            context=8,
            tail=0,
            generator=torch.Generator().manual_seed(0),
        )

    motion = seeded_run()
    assert motion.rotmat.shape == (2, 100, 24, 3, 3) and motion.trans.shape == (2, 100, 3)
    assert motion.length.tolist() == [100, 100]
    # windows: 0-30 (walk to the switch), 30-54, 54-78, 78-80 (to the switch), 80-100
    assert [c[1][0] for c in calls] == [30, 32, 32, 10, 28]
    assert [c[0][0] for c in calls] == [0, 2, 2, 2, 1]
    assert calls[0][2] is None and all(c[2][0].shape[1] == 8 for c in calls[1:])
    # the second window starts from the first one's last 8 frames, in the world frame
    rot6d, trans = calls[1][2]
    assert torch.allclose(rot6d, matrix_to_rot6d(outputs[0].rotmat[:, 22:30]), atol=1e-6)
    assert torch.allclose(trans, outputs[0].trans[:, 22:30])
    # past the faded context, the motion is each window's own decoding
    assert torch.allclose(motion.trans[:, 30:46], outputs[1].trans[:, 8:24])
    assert torch.isfinite(motion.rotmat).all() and torch.isfinite(motion.trans).all()
    again = seeded_run()
    assert torch.equal(again.rotmat, motion.rotmat)  # seeded
    with pytest.raises(ConfigError, match="covers 100 frames, not 90"):
        generate_long(gpt, vq, labels, 90, window=32, context=8)


def test_within_one_window_it_is_the_plain_generation_and_the_cache_changes_nothing():
    torch.manual_seed(0)
    vq = instantiate(NET).eval()
    gpt = MotionGPT(2, 16, 3, width=32, num_layers=2, heads=2, head_dim=8, ff_dim=64).eval()
    labels = torch.tensor([[1] * 24, [2] * 24])
    seeded = {"generator": torch.Generator().manual_seed(3)}
    fits = generate_long(gpt, vq, labels, 24, window=32, context=8, **seeded)
    plain = long_motion.generate(
        gpt, vq, labels[:, 0], torch.tensor([24, 24]), generator=torch.Generator().manual_seed(3)
    )
    assert torch.equal(fits.rotmat, plain.rotmat) and torch.equal(fits.trans, plain.trans)
    # past the window, cached and recomputed decoding draw the same indices, every shift
    labels = torch.tensor([[1] * 50 + [2] * 50])
    cached = generate_long(
        gpt, vq, labels, 100, window=32, context=8, generator=torch.Generator().manual_seed(5)
    )
    recomputed = generate_long(
        gpt,
        vq,
        labels,
        100,
        window=32,
        context=8,
        sampling=SamplingSettings(use_cache=False),
        generator=torch.Generator().manual_seed(5),
    )
    assert torch.equal(cached.indices, recomputed.indices)
    torch.testing.assert_close(cached.rotmat, recomputed.rotmat, atol=1e-5, rtol=0)


def test_per_step_windows_get_a_label_per_latent_step_of_their_context_too(monkeypatch):
    torch.manual_seed(0)
    vq = instantiate(NET).eval()  # downsample 4
    gpt = MotionGPT(2, 16, 3, width=32, num_layers=1, heads=2, head_dim=8, ff_dim=64).eval()
    seen = []
    generate = long_motion.generate

    def spying(gpt, vq, action, length, **kwargs):
        seen.append((action.clone(), int(length[0])))
        return generate(gpt, vq, action, length, **kwargs)

    monkeypatch.setattr(long_motion, "generate", spying)
    labels = torch.tensor([[0] * 30 + [2] * 34])
    generate_long(gpt, vq, labels, 64, window=32, context=8, per_step=True, tail=0)
    (first, n0), (second, n1) = seen[:2]
    assert n0 == 30 and first.tolist() == [[0] * 8]  # frames 0, 4, ..., 28
    assert n1 == 32 and second.tolist() == [[0, 0] + [2] * 6]  # context 22-29, then the switch


def test_windows_make_and_drop_a_tail_unless_they_reach_the_end(monkeypatch):
    torch.manual_seed(0)
    vq = instantiate(NET).eval()  # downsample 4
    gpt = MotionGPT(2, 16, 3, width=32, num_layers=1, heads=2, head_dim=8, ff_dim=64).eval()
    calls, outputs = [], []
    generate = long_motion.generate

    def spying(gpt, vq, action, length, observed=None, **kwargs):
        calls.append((action.clone(), int(length[0])))
        outputs.append(generate(gpt, vq, action, length, observed=observed, **kwargs))
        return outputs[-1]

    monkeypatch.setattr(long_motion, "generate", spying)
    assert window_plan(100, 32, 8, [], tail=4) == [(0, 28), (28, 48), (48, 68), (68, 88), (88, 100)]
    labels = torch.tensor([[0] * 60 + [2] * 40])
    motion = generate_long(gpt, vq, labels, 100, window=32, context=8, tail=4, per_step=True)
    assert motion.rotmat.shape == (1, 100, 24, 3, 3)
    # windows 0-28, 28-48, 48-60 (to the switch), 60-80, 80-100: each makes 4 frames more
    # than it keeps, but the last
    assert [n for _, n in calls] == [28 + 4, 8 + 20 + 4, 8 + 12 + 4, 8 + 20 + 4, 8 + 20]
    # the labels cover the dropped frames too: the third window's are 40-63, then the switch
    assert calls[2][0].tolist() == [[0, 0, 0, 0, 0, 2]]
    # the motion keeps a window's frames up to its tail (the last 8 faded into the next
    # window's context), and the next window remakes the dropped ones
    assert torch.allclose(motion.trans[0, 28:40], outputs[1].trans[0, 8:20])
    assert not torch.allclose(motion.trans[0, 48:52], outputs[1].trans[0, 28:32])
    with pytest.raises(ConfigError, match="tail=24 must be from 0"):
        generate_long(gpt, vq, labels, 100, window=32, context=8, tail=24)
    with pytest.raises(ConfigError, match="tail=-1"):
        window_plan(100, 32, 8, [], tail=-1)
