"""The style label: clip tags to style ids through crops, transitions, batches and the
token cache; condition ids and the style embedding; guidance on each condition; request
parsing; the protocol's style figures."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from posegpt.data.batch import collate_motion
from posegpt.data.clips import Clip
from posegpt.data.datamodule import MotionDataset
from posegpt.data.synthetic import SyntheticDataModule
from posegpt.data.synthetic_motions import ACTIONS, make_motion
from posegpt.data.tokens import TokenDataset, collate_tokens, encode_dataset
from posegpt.errors import BadInputError, ConfigError
from posegpt.evaluation.styles import cell_table, style_scores
from posegpt.models.conditioning import Conditioning, condition_ids, split_condition_ids
from posegpt.models.gpt import MotionGPT
from posegpt.sampling.actions import (
    frame_styles,
    parse_action_sequence,
    resolve_style,
    segment_styles,
)
from posegpt.sampling.indices import sample_indices
from posegpt.sampling.logits import Picker, rescaled
from posegpt.sampling.settings import SamplingSettings


def synthetic_clip(action: str, frames: int, seed: int = 0) -> Clip:
    poses, trans = make_motion(action, frames, 20.0, np.random.default_rng(seed))
    return Clip(f"{action}_{seed}", poses, trans, ACTIONS.index(action), 20.0)


def synthetic(tmp_path, **kwargs) -> SyntheticDataModule:
    return SyntheticDataModule(
        cache_dir=str(tmp_path),
        num_clips=48,
        clip_frames=(30, 40),
        fps=20.0,
        seq_len=32,
        style_names=["slow", "fast"],
        **kwargs,
    )


def test_styles_come_from_the_tempo_tag_and_follow_every_crop(tmp_path):
    dm = synthetic(tmp_path, style_from="tempo")
    train = dm.dataset("train")
    tags = [clip.tags["tempo"] for clip in train.clips]
    assert train.styles == [["slow", "fast"].index(t) for t in tags]
    assert set(train.styles) == {0, 1}
    batch = collate_motion([train[(i, 7 + i)] for i in range(6)])
    assert batch.style.tolist() == train.styles[:6]
    assert torch.equal(batch.frame_style, batch.style[:, None].expand(-1, batch.num_frames))
    # the action stays the label; with data.target=style the style is
    target = synthetic(tmp_path, style_from="tempo", target="style")
    styled = collate_motion([target.dataset("train")[(i, 7 + i)] for i in range(6)])
    assert styled.action.tolist() == batch.style.tolist()
    assert target.label_names == ["slow", "fast"] and target.class_names == list(ACTIONS)
    # without style_from: no style
    assert collate_motion([synthetic(tmp_path).dataset("train")[0]]).style is None


def test_a_transition_switches_style_where_its_labels_switch():
    clips = [synthetic_clip("walk", 40, seed=1), synthetic_clip("wave", 40, seed=2)]
    dataset = MotionDataset(clips, 32, transition_prob=1.0, transition_frames=4, styles=[0, 1])
    item = dataset[(0, 3)]
    switch = int(np.flatnonzero(np.diff(item["frame_action"].numpy()))[0]) + 1
    assert item["style"] == 0
    assert item["frame_style"][:switch].tolist() == [0] * switch
    assert set(item["frame_style"][switch:].tolist()) == {1}
    with pytest.raises(ValueError, match="2 styles for 1 clips"):
        MotionDataset(clips[:1], 32, styles=[0, 1])


def test_bad_styles_are_refused_or_counted(tmp_path):
    dm = synthetic(tmp_path, style_from="tempo")
    dm.style_names = ["slow", "brisk"]  # a clip tagged "fast" is now unknown
    with pytest.raises(BadInputError, match="unknown style 'fast'"):
        dm.dataset("train")
    skip = synthetic(tmp_path, style_from="tempo", on_bad="skip")
    skip.style_names = ["slow", "brisk"]
    kept = skip.dataset("train")
    assert set(kept.styles) == {0}
    assert skip.skipped["train"].counts["unknown style"] > 0
    missing = synthetic(tmp_path, style_from="mood", on_bad="skip")
    assert len(missing.dataset("val")) == 0
    assert missing.skipped["val"].counts["no style tag"] > 0
    for kwargs, message in (
        ({"target": "style"}, "data.target=style needs data.style_from"),
        ({"target": "mood"}, "data.target must be one of action, style"),
        ({"style_from": "tempo", "style_names": []}, "needs data.style_names"),
        ({"style_from": "tempo", "style_names": ["a", "a"]}, "must be distinct names"),
    ):
        args = {"style_names": ["slow", "fast"], **kwargs}
        with pytest.raises(ConfigError, match=message):
            SyntheticDataModule(
                cache_dir=str(tmp_path), fps=20.0, seq_len=32, **{k: v for k, v in args.items()}
            )


def test_collate_refuses_a_batch_of_styled_and_unstyled_items():
    clip = synthetic_clip("walk", 20)
    styled = MotionDataset([clip], 16, styles=[1])[0]
    plain = MotionDataset([clip], 16)[0]
    with pytest.raises(ValueError, match="some items have a style"):
        collate_motion([styled, plain])


def test_the_token_cache_keeps_the_styles(tmp_path):
    clips = [synthetic_clip("walk", 24, seed=s) for s in range(4)]
    dataset = MotionDataset(clips, 16, styles=[0, 1, 1, 0])

    def encode(batch):
        steps = batch.num_frames // 2
        return torch.zeros(batch.batch_size, steps, 2, dtype=torch.long), torch.ones(
            batch.batch_size, steps, dtype=torch.bool
        )

    tokens = encode_dataset(dataset, encode, copies=2, seed=0)
    tokens.save(tmp_path / "t.npz", "key")
    loaded = TokenDataset.load(tmp_path / "t.npz", "key")
    batch = collate_tokens([loaded[(i, 5)] for i in range(4)])
    assert batch.style.tolist() == [0, 1, 1, 0]


def test_condition_ids_carry_the_style_and_plain_ids_mean_any_style():
    action, style = torch.tensor([0, 3, 5]), torch.tensor([-1, 0, 2])
    ids = condition_ids(action, style, num_actions=6)
    back, slots = split_condition_ids(ids, 6)
    assert back.tolist() == [0, 3, 5] and slots.tolist() == [0, 1, 3]
    assert torch.equal(condition_ids(action, None, 6), action)
    with pytest.raises(ValueError, match="single-label"):
        condition_ids(torch.zeros(2, 3), torch.zeros(2), 3)


def test_the_style_embedding_is_a_condition_of_its_own():
    torch.manual_seed(0)
    cond = Conditioning(16, num_actions=3, max_frames=32, num_styles=2)
    assert cond.num_conditions == 3
    length = torch.tensor([10, 10, 10])
    ids = condition_ids(torch.tensor([1, 1, 1]), torch.tensor([-1, 0, 1]), 3)
    emb = cond(ids, length, 3)
    assert torch.equal(emb[0, :2], emb[1, :2])  # the action and length are the same
    assert not torch.equal(emb[1, 2], emb[2, 2])  # the style is not
    assert torch.equal(emb[0, 2], cond.style_emb.weight[0])  # any style: the null row
    dropped = cond(ids, length, 3, drop_style=torch.tensor([False, True, True]))
    assert torch.equal(dropped[1, 2], cond.style_emb.weight[0])
    plain = Conditioning(16, num_actions=3, max_frames=32)
    with pytest.raises(ValueError, match="no style condition"):
        plain(ids, length, 3)
    with pytest.raises(ValueError, match="style ids must be below 2"):
        cond(condition_ids(torch.tensor([0]), torch.tensor([2]), 3), length[:1], 1)


def test_a_prior_without_styles_has_the_state_of_before():
    plain = MotionGPT(2, 8, 3, width=32, num_layers=1, heads=2, head_dim=16, ff_dim=32)
    assert not any("style" in key for key in plain.state_dict())
    off = MotionGPT(2, 8, 3, width=32, num_layers=1, heads=2, head_dim=16, ff_dim=32,
                    num_styles=4, style_cond=False, style_dropout=0.1)  # fmt: skip
    assert off.num_styles == 0 and off.style_dropout == 0
    with pytest.raises(ConfigError, match="style_dropout must be in"):
        MotionGPT(2, 8, 3, width=32, num_styles=2, style_dropout=1.0)


def test_guidance_on_both_conditions_composes_them():
    torch.manual_seed(0)
    cond, null_action, null_style = torch.randn(3, 2, 8).unbind(0)
    settings = SamplingSettings(guidance=2.0, guidance_style=3.0, temperature=1.0)
    seen = {}

    def capture(logits, generator=None):
        seen["probs"] = logits
        return logits.argmax(-1)

    import posegpt.sampling.logits as logits_module

    original = logits_module.draw
    logits_module.draw = capture
    try:
        idx = Picker(settings)(torch.cat([cond, null_action, null_style]))
    finally:
        logits_module.draw = original
    expected = cond + 1.0 * (cond - null_action) + 2.0 * (cond - null_style)
    assert torch.allclose(seen["probs"], expected.softmax(-1), atol=1e-6)
    assert idx.shape == (6,) and torch.equal(idx[:2], idx[2:4]) and torch.equal(idx[:2], idx[4:])
    assert settings.guidance_rows == 3
    style_only = SamplingSettings(guidance_style=2.0)
    assert style_only.guidance_rows == 2 and not style_only.guided
    with pytest.raises(ConfigError, match="guidance_style must be non-negative"):
        SamplingSettings.from_config({"guidance_style": -1})


def test_style_guidance_stops_after_its_steps():
    """guidance_style_steps: the style's term on the first steps, the conditioned logits
    (with the action's guidance) after them."""
    torch.manual_seed(0)
    cond, null_action, null_style = torch.randn(3, 2, 8).unbind(0)
    settings = SamplingSettings(guidance=2.0, guidance_style=3.0, guidance_style_steps=2)
    seen = []

    def capture(probs, generator=None):
        seen.append(probs)
        return probs.argmax(-1)

    import posegpt.sampling.logits as logits_module

    original = logits_module.draw
    logits_module.draw = capture
    try:
        pick = Picker(settings)
        for step in (0, 1, 2, 5):
            pick.step = step
            pick(torch.cat([cond, null_action, null_style]))
    finally:
        logits_module.draw = original
    both = cond + 1.0 * (cond - null_action) + 2.0 * (cond - null_style)
    action_only = cond + 1.0 * (cond - null_action)
    for probs, logits in zip(seen, [both, both, action_only, action_only], strict=True):
        assert torch.allclose(probs, logits.softmax(-1), atol=1e-6)
    for bad in (0, 1.5, True):
        with pytest.raises(ConfigError, match="sampling.guidance_style_steps must be at least 1"):
            SamplingSettings.from_config({"guidance_style_steps": bad})


def test_style_guidance_steps_count_from_the_grids_first_step():
    """Through the sampling loop: a limit at least the grid's steps is no limit, and a
    prefix as long as the limit leaves nothing guided (the draws of guidance_style=1)."""
    torch.manual_seed(0)
    gpt = MotionGPT(2, 8, 3, width=32, num_layers=1, heads=2, head_dim=16, ff_dim=32,
                    num_styles=2, style_dropout=0.1).eval()  # fmt: skip
    action = condition_ids(torch.tensor([0, 2]), torch.tensor([0, 1]), 3)
    length = torch.tensor([24, 24])

    def draw(prefix=None, **settings):
        generator = torch.Generator().manual_seed(3)
        sampling = SamplingSettings(**settings)
        return sample_indices(
            gpt, 6, action, length, prefix, sampling=sampling, generator=generator
        )

    with torch.no_grad():
        gpt.cond.style_emb.weight.mul_(50.0)  # a style that moves the logits
    styled = {"guidance_style": 4.0}
    assert torch.equal(draw(**styled, guidance_style_steps=6), draw(**styled))
    prefix = draw()[:, :2]
    unguided = draw(prefix, guidance_style=1.0)
    assert torch.equal(draw(prefix, **styled, guidance_style_steps=2), unguided)
    assert not torch.equal(draw(prefix, **styled), unguided)


def test_rescaled_guidance_keeps_the_conditioned_spread():
    torch.manual_seed(0)
    cond, null = torch.randn(2, 4, 16).unbind(0)
    guided = null + 3.0 * (cond - null)
    full = rescaled(guided, cond, 1.0)
    assert torch.allclose(full.std(-1), cond.std(-1), atol=1e-5)
    assert torch.equal(rescaled(guided, cond, 0.0), guided)
    half = rescaled(guided, cond, 0.5)
    assert torch.all(half.std(-1) < guided.std(-1)) and torch.all(half.std(-1) > full.std(-1))
    # the same order of codes: rescaling is a temperature per row
    assert torch.equal(full.argsort(-1), guided.argsort(-1))
    with pytest.raises(ConfigError, match="guidance_rescale must be in"):
        SamplingSettings.from_config({"guidance_rescale": 2})


def test_requests_name_styles_per_segment_or_in_a_list():
    styles = ["elderly", "active"]
    assert resolve_style("active", styles) == 1 and resolve_style(None, styles) is None
    with pytest.raises(ConfigError, match="not conditioned on a style"):
        resolve_style("active", [])
    segments = parse_action_sequence(
        ["walk/elderly:4", "run:2"], ["walk", "run"], 20.0, 100, styles
    )
    assert [s.style for s in segments] == [0, None]
    assert frame_styles(segment_styles(segments, None, 1, styles)).tolist() == [0] * 4 + [1] * 2
    plain = parse_action_sequence(["walk:2", "run:1"], ["walk", "run"], 20.0, 100, styles)
    listed = segment_styles(plain, ["active", None], None, styles)
    assert frame_styles(listed).tolist() == [1, 1, -1]
    with pytest.raises(ConfigError, match="'walk/tired:4'.*unknown; styles: elderly, active"):
        parse_action_sequence(["walk/tired:4"], ["walk"], 20.0, 100, styles)


def test_style_scores_see_recognised_styles_and_leave_any_style_out():
    torch.manual_seed(0)
    style = torch.tensor([0, 0, 1, 1, -1])
    action = torch.tensor([0, 1, 0, 1, 1])
    logits = torch.nn.functional.one_hot(torch.tensor([0, 1, 1, 1, 0]), 2).float()
    action_logits = torch.nn.functional.one_hot(torch.tensor([0, 1, 1, 1, 1]), 2).float()
    features = torch.randn(5, 3)
    scores, per_style, cells = style_scores(
        features, logits, style, features[:4], style[:4], action, action_logits, 2
    )
    assert scores["style_accuracy"] == pytest.approx(3 / 4)
    assert per_style == {}  # too few motions per style for an FID
    # cells: motions, action recognised, style recognised
    assert cells[0, 0].tolist() == [1, 1, 1] and cells[1, 0].tolist() == [1, 1, 0]
    assert cells[0, 1].tolist() == [1, 0, 1] and cells.sum(axis=(0, 1))[0] == 4
    table = cell_table(cells, ["walk", "run"], ["slow", "fast"])
    assert table["run"]["slow"] == {"motions": 1, "action_accuracy": 1.0, "style_accuracy": 0.0}
