"""The cheap CPU dropout and the attention that uses it, against torch's own, and the
conversion that puts them in a model."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from posegpt.models.fast_cpu import (
    LEVELS,
    CheapDropout,
    CheapDropoutAttention,
    cheap_dropout,
    dropout,
    keep_mask,
)
from posegpt.models.transformer import Attention, TransformerBlock


@pytest.mark.parametrize("p", [0.1, 0.2, 0.5])
def test_keep_mask_rate_and_scale(p: float) -> None:
    torch.manual_seed(0)
    keep, scale = keep_mask((400, 1000), p)
    dropped = round(p * LEVELS)
    assert scale == pytest.approx(LEVELS / (LEVELS - dropped))
    # 400k Bernoulli draws: the kept fraction within 5 standard errors of 1 - p
    rate = keep.float().mean().item()
    assert abs(rate - (1 - p)) < 5 * (p * (1 - p) / keep.numel()) ** 0.5
    # rows and columns are not correlated (every 16-bit lane of a draw is used)
    assert keep.float().mean(0).std() < 0.05 and keep.float().mean(1).std() < 0.05


def test_dropout_keeps_the_expectation_and_zeroes_the_rest() -> None:
    torch.manual_seed(0)
    x = torch.rand(64, 513) + 1.0  # odd size: the last 64-bit draw is partly used
    y = dropout(x, 0.2)
    kept = y != 0
    torch.testing.assert_close(y[kept], x[kept] * LEVELS / (LEVELS - round(0.2 * LEVELS)))
    assert abs(y.mean().item() / x.mean().item() - 1) < 0.02
    assert dropout(x, 0.2, training=False) is x and dropout(x, 0.0) is x
    assert torch.equal(dropout(x, 1.0), torch.zeros_like(x))
    assert dropout(x, 1 - 1e-7).count_nonzero() < 10  # no division by zero near 1


def test_dropout_gradient_is_zero_at_p_one() -> None:
    x = torch.randn(4, 4, requires_grad=True)
    dropout(x, 1.0).sum().backward()
    assert torch.equal(x.grad, torch.zeros_like(x))


def test_dropout_gradient_is_the_mask() -> None:
    torch.manual_seed(0)
    x = torch.randn(32, 100, requires_grad=True)
    y = dropout(x, 0.3)
    y.sum().backward()
    torch.testing.assert_close(x.grad, (y / x).detach())


def test_dropout_is_seeded_and_the_module_has_no_state() -> None:
    x = torch.randn(10, 10)
    torch.manual_seed(3)
    a = dropout(x, 0.5)
    torch.manual_seed(3)
    assert torch.equal(a, dropout(x, 0.5))
    module = CheapDropout(0.5)
    assert module.state_dict() == {} and module.p == 0.5
    assert torch.equal(module.eval()(x), x)


@pytest.mark.parametrize("causal", [False, True])
def test_attention_matches_sdpa(causal: bool) -> None:
    torch.manual_seed(0)
    q, k, v = (torch.randn(2, 3, 7, 16) for _ in range(3))
    mask = None if causal else torch.rand(2, 1, 7, 7) > 0.3
    if mask is not None:
        mask |= torch.eye(7, dtype=torch.bool)
    ref = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=causal)
    # dropout 1e-9 takes the unfused path and drops nothing (below 1 / 65536)
    attention = CheapDropoutAttention(1e-9)
    torch.testing.assert_close(attention(q, k, v, mask, causal), ref)
    grads = []
    for fn in (F.scaled_dot_product_attention, None):
        inputs = [t.clone().requires_grad_() for t in (q, k, v)]
        if fn is None:
            out = attention(*inputs, mask, causal)
        else:
            out = fn(*inputs, attn_mask=mask, is_causal=causal)
        out.square().sum().backward()
        grads.append([t.grad for t in inputs])
    for sdpa_grad, our_grad in zip(*grads, strict=True):
        torch.testing.assert_close(our_grad, sdpa_grad)
    out = CheapDropoutAttention(0.5)(q, k, v, mask, causal)
    assert out.shape == ref.shape and not torch.allclose(out, ref)
    assert torch.equal(CheapDropoutAttention(0.5).eval()(q, k, v, mask, causal), ref)


def test_cheap_dropout_converts_every_dropout_and_keeps_the_state_and_outputs() -> None:
    torch.manual_seed(0)
    block = TransformerBlock(2, 16, 2, 8, 32, 0.3, causal=True)
    model = nn.ModuleList([nn.Dropout(0.3), block])
    state = {k: v.clone() for k, v in model.state_dict().items()}
    x = torch.randn(2, 5, 16)

    def run() -> torch.Tensor:
        return model[1](model[0](x), None)

    model.eval()
    with torch.no_grad():
        plain = run()
        assert cheap_dropout(model) is model
        torch.testing.assert_close(run(), plain)  # eval mode: no dropout either way
    kinds = {type(m) for m in model.modules()}
    assert {CheapDropout, CheapDropoutAttention} <= kinds
    assert nn.Dropout not in kinds and Attention not in kinds
    assert not model.training and not model[0].training
    assert model.state_dict().keys() == state.keys()
    assert all(torch.equal(model.state_dict()[k], v) for k, v in state.items())
    model.train()
    assert not torch.equal(run(), plain)  # dropout on
    assert type(cheap_dropout(nn.Dropout(0.1))) is CheapDropout  # a bare module is replaced
