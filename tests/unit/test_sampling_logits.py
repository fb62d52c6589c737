"""Logit filters and draws against straightforward references; the sampling settings'
one check."""

import math

import pytest
import torch

from posegpt.errors import ConfigError
from posegpt.sampling import SAMPLING_KEYS, Picker, SamplingSettings, draw, filter_logits
from posegpt.utils.compose import compose_config


def test_top_k_keeps_the_k_largest():
    logits = torch.tensor([[0.1, 2.0, -1.0, 3.0, 0.5], [5.0, 4.0, 3.0, 2.0, 1.0]])
    out = filter_logits(logits, top_k=2)
    assert torch.isfinite(out).sum(1).tolist() == [2, 2]
    assert torch.isfinite(out[0, [1, 3]]).all() and torch.isfinite(out[1, [0, 1]]).all()
    torch.testing.assert_close(filter_logits(logits, temperature=2.0), logits / 2)


def test_top_p_keeps_the_smallest_set_reaching_p():
    torch.manual_seed(0)
    logits = torch.randn(6, 11)
    for p in (0.05, 0.3, 0.9, 1.0):
        out = filter_logits(logits, top_p=p)
        for row, kept in zip(logits, torch.isfinite(out), strict=True):
            probs = row.softmax(-1)
            order = probs.argsort(descending=True).tolist()
            expected, total = set(), 0.0
            for i in order:  # the reference: take the most likely until p is reached
                if total >= p:
                    break
                expected.add(i)
                total += probs[i].item()
            assert set(kept.nonzero().flatten().tolist()) == expected


def test_draw_follows_the_distribution_and_never_picks_zero_probability():
    probs = torch.tensor([0.5, 0.0, 0.2, 0.3, 0.0])
    gen = torch.Generator().manual_seed(0)
    picks = draw(probs.expand(40000, -1), gen)
    freq = torch.bincount(picks, minlength=5).float() / len(picks)
    assert freq[1] == 0 and freq[4] == 0
    assert torch.allclose(freq, probs, atol=0.01)
    one_hot = torch.zeros(3, 7)
    one_hot[torch.arange(3), torch.tensor([0, 6, 3])] = 1
    assert draw(one_hot, gen).tolist() == [0, 6, 3]


def test_picker_guidance_mixes_each_pair_and_repeats_the_draw():
    cond = torch.tensor([[0.0, 1.0, 0.0]])
    null = torch.tensor([[0.0, 0.0, 1.0]])
    pick = Picker(SamplingSettings(guidance=30.0), torch.Generator().manual_seed(0))
    out = pick(torch.cat([cond, null]))
    # null + 30 (cond - null) = (0, 30, -29): index 1 all but surely
    assert out.tolist() == [1, 1]
    assert math.isclose(pick.sampling.guidance, 30.0)


@pytest.mark.parametrize(
    "kwargs,key",
    [
        ({"temperature": 0.0}, "temperature"),
        ({"top_k": 0}, "top_k"),
        ({"top_p": 1.5}, "top_p"),
        ({"guidance": -1.0}, "guidance"),
        ({"temperature": "hot"}, "temperature"),
        ({"top_k": 2.5}, "top_k"),
        ({"use_cache": "yes"}, "use_cache"),
    ],
)
def test_bad_settings_name_their_key(kwargs, key):
    with pytest.raises(ConfigError, match=f"^{key} "):
        SamplingSettings(**kwargs)
    with pytest.raises(ConfigError, match=rf"^stage\.module\.sampling\.{key} "):
        SamplingSettings.from_config(kwargs, "stage.module.sampling")


def test_a_sampling_block_fills_in_defaults_and_refuses_unknown_keys() -> None:
    assert SamplingSettings.from_config(None) == SamplingSettings()
    assert SamplingSettings.from_config({"top_k": 5}) == SamplingSettings(top_k=5)
    with pytest.raises(ConfigError, match="sampling: unknown key.* temprature; the sampling"):
        SamplingSettings.from_config({"temprature": 1.0})
    # the config block has exactly the type's keys, with its defaults
    block = compose_config("sample").sampling
    assert tuple(block) == SAMPLING_KEYS
    assert SamplingSettings.from_config(block) == SamplingSettings()


def test_precision_setting_accepts_hydras_int_and_refuses_others() -> None:
    assert SamplingSettings.from_config({"precision": 32}).precision == "32"  # precision=32
    assert SamplingSettings(precision="bf16").dtype == torch.bfloat16
    assert SamplingSettings().dtype is None
    with pytest.raises(ConfigError, match="precision"):
        SamplingSettings.from_config({"precision": "fp8"})
