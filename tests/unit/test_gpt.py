"""The GPT prior: KV cache against full recompute, the fast decoding path against the plain
one, heads, conditioning, training, init."""

from functools import partial

import pytest
import torch
from torch import nn

from posegpt.errors import ConfigError
from posegpt.metrics.tokens import TokenMetrics, masked_nll
from posegpt.models.fast_cpu import (
    MKL_ROWS,
    DecodingBlock,
    DecodingLinear,
    fast_decoding,
    layer_norm,
)
from posegpt.models.gpt import HEADS, MotionGPT
from posegpt.models.transformer import TransformerBlock
from posegpt.sampling import SamplingSettings, sample_indices
from posegpt.utils.optim import parameter_groups

K, V, ACTIONS = 2, 16, 5
STRATEGIES = ("token", "sum", "concat")


def tiny_gpt(head="autoregressive", conditioning="concat", **kwargs) -> MotionGPT:
    torch.manual_seed(0)
    kwargs = {
        "width": 32,
        "num_layers": 2,
        "heads": 2,
        "head_dim": 8,
        "ff_dim": 64,
        "dropout": 0.0,
        "max_steps": 24,
        "max_frames": 64,
        **kwargs,
    }
    return MotionGPT(K, V, ACTIONS, conditioning=conditioning, head=head, **kwargs)


def grid(b=3, t=7, seed=1) -> torch.Tensor:
    return torch.randint(0, V, (b, t, K), generator=torch.Generator().manual_seed(seed))


class TeacherForcing:
    """A picker that records the logits it sees and answers with the known indices."""

    def __init__(self, target: torch.Tensor, independent: bool) -> None:
        self.target, self.independent = target, independent
        self.logits: list[torch.Tensor] = []
        self.t = self.k = 0

    def __call__(self, logits: torch.Tensor) -> torch.Tensor:
        self.logits.append(logits.clone())
        if self.independent:
            return self.target[:, self.t]
        out = self.target[:, self.t, self.k]
        self.k = (self.k + 1) % K
        return out

    def per_step(self) -> torch.Tensor:
        """(B, T, K, V) from what was recorded."""
        if self.independent:
            return torch.stack(self.logits, 1)
        return torch.stack(self.logits, 1).unflatten(1, (-1, K))


def decode_teacher_forced(gpt: MotionGPT, target: torch.Tensor, cond, use_cache: bool):
    gpt.eval()
    pick = TeacherForcing(target, gpt.head.__class__.__name__ == "IndependentHeads")
    cache = gpt.new_cache(target.shape[1]) if use_cache else None
    with torch.inference_mode():
        for t in range(target.shape[1]):
            pick.t = t
            out = gpt.next_indices(target[:, :t], cond, cache, pick)
            assert torch.equal(out, target[:, t])
    return pick.per_step()


@pytest.mark.parametrize("fast", [False, True], ids=["plain", "fast"])
@pytest.mark.parametrize("head", HEADS)
@pytest.mark.parametrize("conditioning", STRATEGIES)
def test_cached_decoding_matches_full_recompute_and_the_training_pass(head, conditioning, fast):
    gpt = fast_decoding(tiny_gpt(head, conditioning)) if fast else tiny_gpt(head, conditioning)
    assert isinstance(gpt.blocks, DecodingBlock) == fast
    target = grid()
    action, length = torch.tensor([0, 3, 4]), torch.tensor([14, 9, 13])
    cond = gpt.condition(action, length, 3)
    cached = decode_teacher_forced(gpt, target, cond, use_cache=True)
    full = decode_teacher_forced(gpt, target, cond, use_cache=False)
    assert cached.shape == (3, 7, K, V)
    torch.testing.assert_close(cached, full, atol=1e-5, rtol=0)
    # the teacher-forced training pass gives the logits that step-by-step sampling sees
    with torch.no_grad():
        trained = gpt.eval()(target, action, length)
    torch.testing.assert_close(cached, trained, atol=1e-5, rtol=0)


@pytest.mark.parametrize("head", HEADS)
def test_same_samples_with_and_without_the_cache_for_a_seed(head):
    gpt = tiny_gpt(head)
    action, length = torch.tensor([1, 2]), torch.tensor([20, 40])
    settings = {"temperature": 1.3, "top_k": 10, "top_p": 0.95}
    draw = partial(sample_indices, gpt, 12, action, length)
    runs = [
        draw(
            sampling=SamplingSettings(**settings, use_cache=use_cache),
            generator=torch.Generator().manual_seed(7),
        )
        for use_cache in (True, False)
    ]
    assert runs[0].shape == (2, 12, K) and runs[0].max() < V
    assert torch.equal(runs[0], runs[1])
    again = draw(sampling=SamplingSettings(**settings), generator=torch.Generator().manual_seed(7))
    assert torch.equal(again, runs[0])
    other = sample_indices(gpt, 12, action, length, generator=torch.Generator().manual_seed(8))
    assert not torch.equal(other, runs[0])


def test_a_prefix_is_kept_and_continued():
    gpt = tiny_gpt()
    prefix = grid(2, 4)
    out = sample_indices(
        gpt,
        9,
        torch.tensor([0, 1]),
        torch.tensor([18, 18]),
        prefix,
        generator=torch.Generator().manual_seed(0),
    )
    assert out.shape == (2, 9, K) and torch.equal(out[:, :4], prefix)


@pytest.mark.parametrize("fast", [False, True], ids=["plain", "fast"])
def test_chunks_fed_to_a_cached_block_equal_one_full_pass(fast):
    torch.manual_seed(0)
    block = TransformerBlock(2, 16, 2, 8, 32, 0.0, causal=True).eval()
    block = fast_decoding(block) if fast else block
    assert isinstance(block, DecodingBlock) == fast
    x = torch.randn(2, 9, 16)
    with torch.no_grad():
        full = block(x, None)
        cache = block.new_cache(9)
        parts = [block(x[:, a:b], None, cache) for a, b in ((0, 3), (3, 4), (4, 8), (8, 9))]
    torch.testing.assert_close(torch.cat(parts, 1), full, atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="exceed"):
        block(x[:, :1], None, cache)
    with pytest.raises(ValueError, match="causal"):
        TransformerBlock(1, 16, 2, 8, 32, 0.0, causal=False).new_cache(4)


def test_fast_decoding_shares_the_parameters_and_converts_once():
    gpt = tiny_gpt()
    params = {name: p for name, p in gpt.named_parameters()}
    state = gpt.state_dict().keys()
    assert fast_decoding(gpt) is gpt and isinstance(gpt.blocks, DecodingBlock)
    assert {name: p for name, p in gpt.named_parameters()} == params  # the same objects
    assert gpt.state_dict().keys() == state
    linears = [m for m in gpt.blocks.modules() if isinstance(m, nn.Linear)]
    assert linears and all(type(m) is DecodingLinear for m in linears)
    assert type(gpt.head.proj) is nn.Linear  # only the transformer's maps
    blocks = gpt.blocks
    assert fast_decoding(gpt).blocks is blocks  # already converted: kept
    non_causal = TransformerBlock(1, 16, 2, 8, 32, 0.0, causal=False)
    assert fast_decoding(non_causal) is non_causal  # never decodes incrementally
    sampled = tiny_gpt()
    sample_indices(sampled, 3, torch.tensor([0]), torch.tensor([9]))
    assert isinstance(sampled.blocks, DecodingBlock)  # sampling converts its prior


def linear_reference(layer: nn.Linear, x, gelu=False, residual=None):
    out = nn.functional.linear(x, layer.weight, layer.bias)
    out = nn.functional.gelu(out) if gelu else out
    return out if residual is None else out + residual


@pytest.mark.parametrize("fused", [True, False], ids=["onednn", "plain"])
@pytest.mark.parametrize("bias", [True, False])
def test_decoding_linear_step_and_its_fusions_follow_weight_updates(bias, fused, monkeypatch):
    if not fused:  # a build without oneDNN: the plain product, activation and sum
        monkeypatch.setattr(torch.backends.mkldnn, "is_available", lambda: False)
    torch.manual_seed(0)
    fast = DecodingLinear.from_linear(nn.Linear(8, 5, bias=bias))
    with torch.no_grad():
        fast.step(torch.randn(MKL_ROWS + 1, 8))
        assert (fast._packed is not None) == (fused and torch.backends.mkldnn.is_available())
        # one row and a few (float32: the plain product), many (packed for its row count)
        if fused:  # float32 rows up to MKL_ROWS never reach oneDNN (an instance override)
            packed = fast._packed_weight
            fast._packed_weight = lambda dtype, rows: (
                pytest.fail(f"{rows} float32 rows packed")
                if rows <= MKL_ROWS
                else packed(dtype, rows)
            )
        for rows in (1, 3, 70):
            x, res = torch.randn(rows, 8), torch.randn(rows, 5)
            for gelu, residual in ((False, None), (True, None), (False, res), (True, res)):
                torch.testing.assert_close(
                    fast.step(x, gelu, residual),
                    linear_reference(fast, x, gelu, residual),
                    atol=1e-6,
                    rtol=1e-5,
                )
        fast.weight.add_(1.0)  # an in-place change: a new version, a new copy
        torch.testing.assert_close(fast.step(x), linear_reference(fast, x), atol=1e-6, rtol=1e-5)
        if bias:  # the bias too
            fast.bias.add_(5.0)
            torch.testing.assert_close(
                fast.step(x), linear_reference(fast, x), atol=1e-6, rtol=1e-5
            )
        fast.__dict__.pop("_packed_weight", None)
        # bfloat16 rows (many, and few: oneDNN either way), within bfloat16's resolution
        for rows_in, res_in in ((x, res), (x[:2], res[:2])):
            out = fast.step(rows_in.bfloat16(), residual=res_in.bfloat16())
            assert out.dtype == torch.bfloat16
            torch.testing.assert_close(
                out.float(), linear_reference(fast, rows_in, residual=res_in), atol=0.1, rtol=0.02
            )
    assert fast(x).requires_grad  # forward is nn.Linear's
    assert set(fast.state_dict()) == set(nn.Linear(8, 5, bias=bias).state_dict())


@pytest.mark.parametrize("fused", [True, False])
def test_decoding_linear_follows_optimizer_steps(fused):
    """The fused Adam kernel changes weights without bumping their version: decoding
    after a training step must still use the new weights (it used the old ones)."""
    torch.manual_seed(0)
    fast = DecodingLinear(8, 5)
    opt = torch.optim.AdamW(fast.parameters(), lr=0.1, fused=fused)
    x = torch.randn(6, 8)
    for _ in range(3):
        torch.testing.assert_close(fast.step(x), linear_reference(fast, x).detach())
        opt.zero_grad()
        fast(x).square().sum().backward()
        opt.step()
    fast.eval()
    torch.testing.assert_close(fast.step(x), linear_reference(fast, x).detach())
    with torch.no_grad():  # a step under no_grad between two decoding calls: the mode switch
        fast.weight.grad = torch.ones_like(fast.weight)
        before = fast.step(x)
        opt.step()
        fast.train().eval()
        after = fast.step(x)
    assert not torch.equal(before, after)
    torch.testing.assert_close(after, linear_reference(fast, x).detach())


def test_bfloat16_decoding_stays_close_to_float32():
    gpt = fast_decoding(tiny_gpt("independent")).eval()
    target = grid()
    action, length = torch.tensor([0, 3, 4]), torch.tensor([14, 9, 13])
    with torch.inference_mode():
        cond = gpt.condition(action, length, 3)
        full = gpt.head.base(gpt.hidden(target[:, :-1], cond))
        cache = gpt.new_cache(7, torch.bfloat16)
        steps = [
            gpt.head.base(gpt.hidden(target[:, :t], cond, cache.length, cache)[:, -1])
            for t in range(7)
        ]
        assert cache.layers[0].keys.dtype == torch.bfloat16  # stored and attended in bf16
        # a first chunk of several positions (a prefix) runs in float32 and is stored in
        # the cache's bfloat16; the steps after it attend it
        chunked = gpt.new_cache(7, torch.bfloat16)
        first = gpt.head.base(gpt.hidden(target[:, :3], cond, 0, chunked))
        rest = [
            gpt.head.base(gpt.hidden(target[:, :t], cond, chunked.length, chunked)[:, -1])
            for t in range(4, 7)
        ]
        assert chunked.layers[0].keys.dtype == torch.bfloat16
    cached = torch.stack(steps, 1)
    assert cached.dtype == torch.float32  # the logits are float32 whatever the products
    torch.testing.assert_close(cached, full, atol=0.05, rtol=0)
    assert not torch.allclose(cached, full, atol=1e-6, rtol=0)  # bfloat16 did the products
    torch.testing.assert_close(torch.cat([first, torch.stack(rest, 1)], 1), full, atol=0.05, rtol=0)
    bf16 = SamplingSettings(precision="bf16")
    out = sample_indices(
        gpt, 7, action, length, sampling=bf16, generator=torch.Generator().manual_seed(0)
    )
    assert out.shape == (3, 7, K)
    with pytest.raises(ConfigError, match="precision"):
        SamplingSettings(precision="16")
    # "32" is the model's own precision, whatever it is; Hydra's int 32 is accepted
    double = sample_indices(
        gpt.double(), 7, action, length, sampling=SamplingSettings(precision=32)
    )
    assert double.shape == (3, 7, K)


@pytest.mark.parametrize("batch", [1, 12])
def test_sampling_under_autocast_draws_what_it_draws_without(batch):
    """A bf16-mixed validation step samples inside autocast: precision= decides, not it."""
    gpt = tiny_gpt("independent", "sum", cond_dropout=0.1).eval()
    action, length = torch.arange(batch) % 5, torch.full((batch,), 12)
    for precision in ("32", "bf16"):
        draws = []
        for autocast in (False, True):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
                draws.append(
                    sample_indices(
                        gpt,
                        6,
                        action,
                        length,
                        sampling=SamplingSettings(guidance=2.0, precision=precision),
                        generator=torch.Generator().manual_seed(0),
                    )
                )
        assert torch.equal(*draws), precision


def test_layer_norm_casts_its_parameters_off_the_cpu_only():
    norm = nn.LayerNorm(8)
    x = torch.randn(3, 8).bfloat16()
    assert layer_norm(norm, x).dtype == torch.bfloat16  # the CPU kernel takes mixed dtypes
    torch.testing.assert_close(layer_norm(norm, x), norm(x))
    meta = layer_norm(norm.to("meta"), x.to("meta"))  # a non-CPU device: parameters cast
    assert meta.dtype == torch.bfloat16 and meta.shape == (3, 8)


@pytest.mark.parametrize(
    "head,conditioning",
    [
        ("autoregressive", "concat"),
        ("independent", "concat"),
        ("flattened", "concat"),
        ("autoregressive", "token"),
        ("autoregressive", "sum"),
    ],
)
def test_each_head_and_strategy_learns_a_batch(head, conditioning):
    gpt = tiny_gpt(head, conditioning, cond_dropout=0.1).train()
    # two actions with their own deterministic index patterns
    target = torch.stack([torch.arange(8) % V, (3 * torch.arange(8) + 5) % V], 0)
    target = torch.stack([target, target.flip(-1)], -1).repeat(4, 1, 1)  # (8, 8, K)
    action = torch.tensor([0, 1]).repeat(4)
    length = torch.full((8,), 16)
    mask = torch.ones(8, 8, dtype=torch.bool)
    mask[0, 6:] = False
    optimizer = torch.optim.AdamW(parameter_groups(gpt, 0.01), lr=3e-3)
    losses = []
    for _ in range(40):
        loss = masked_nll(gpt(target, action, length), target, mask).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses[::10]


def test_condition_embeddings_multi_hot_null_and_dropout():
    gpt = tiny_gpt(cond_dropout=0.5)
    table = gpt.cond.action_emb.weight
    hot = torch.tensor([[1.0, 0, 1.0, 0, 0]])
    cond = gpt.condition(hot, torch.tensor([10]), 1)
    torch.testing.assert_close(cond[0, 0], table[0] + table[2])
    torch.testing.assert_close(cond[0, 1], gpt.cond.length_emb.weight[10])
    dropped = gpt.condition(torch.tensor([3]), torch.tensor([10]), 1, torch.tensor([True]))
    torch.testing.assert_close(dropped[0, 0], table[ACTIONS])
    torch.manual_seed(0)
    gpt.train()
    target, action, length = grid(64, 3), torch.zeros(64, dtype=torch.long), torch.full((64,), 6)
    a = gpt(target, action, length)
    gpt.eval()
    b = gpt(target, action, length)
    changed = (a - b).abs().flatten(1).amax(1) > 1e-6  # rows whose action was dropped
    assert 10 < int(changed.sum()) < 54
    none = tiny_gpt(action_cond=False, length_cond=False, conditioning="sum")
    assert none.condition(None, None, 4).shape == (4, 0, 32)
    assert sample_indices(none, 3, batch=2).shape == (2, 3, K)


def test_guidance_mixes_conditioned_and_null_logits():
    gpt = tiny_gpt(cond_dropout=0.2)
    out = sample_indices(
        gpt,
        5,
        torch.tensor([1, 2]),
        torch.tensor([9, 9]),
        sampling=SamplingSettings(guidance=3.0),
        generator=torch.Generator().manual_seed(0),
    )
    assert out.shape == (2, 5, K)
    with pytest.raises(ValueError, match="cond_dropout"):
        guided = SamplingSettings(guidance=2.0)
        sample_indices(tiny_gpt(), 5, torch.tensor([1]), torch.tensor([9]), sampling=guided)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="model.prior.head"):
        tiny_gpt(head="mlp")
    with pytest.raises(ValueError, match="model.prior.conditioning"):
        tiny_gpt(conditioning="film")
    with pytest.raises(ValueError, match="divisible"):
        tiny_gpt(width=33)
    with pytest.raises(ValueError, match="max_steps"):
        sample_indices(tiny_gpt(), 25, torch.tensor([0]), torch.tensor([9]))
    with pytest.raises(ValueError, match="max_steps"):
        tiny_gpt()(grid(1, 26), torch.tensor([0]), torch.tensor([9]))


def test_init_and_weight_parameter_groups():
    gpt = tiny_gpt(num_layers=4)
    proj = gpt.blocks.layers[0].attn.proj.weight
    qkv = gpt.blocks.layers[0].attn.qkv.weight
    assert proj.std() < 0.6 * qkv.std()  # residual projections scaled by 1/sqrt(2 layers)
    assert gpt.blocks.layers[0].attn.qkv.bias.abs().max() == 0
    extra = gpt.head.extra[0].weight  # starts as the independent head for codebook 1
    first = gpt.head.emb_dim
    assert torch.equal(extra[:, first : first + V], torch.eye(V))
    decay, keep = parameter_groups(gpt, 0.1)
    decayed = {id(p) for p in decay["params"]}
    assert id(qkv) in decayed and id(gpt.head.proj.weight) in decayed
    for p in (
        gpt.tok_emb.weight,
        gpt.pos_emb,
        gpt.start,
        gpt.ln_f.weight,
        gpt.cond.action_emb.weight,
    ):
        assert id(p) not in decayed
    assert keep["weight_decay"] == 0.0
    assert len(decay["params"]) + len(keep["params"]) == len(list(gpt.parameters()))


def test_token_metrics_against_a_direct_computation():
    torch.manual_seed(0)
    logits, target = torch.randn(2, 4, K, V), grid(2, 4)
    mask = torch.tensor([[1, 1, 1, 0], [1, 1, 0, 0]], dtype=torch.bool)
    metric = TokenMetrics()
    metric.update(logits[:1], target[:1], mask[:1])
    metric.update(logits[1:], target[1:], mask[1:])
    out = metric.compute()
    nll, hits = [], []
    for b in range(2):
        for t in range(4):
            if mask[b, t]:
                for k in range(K):
                    nll.append(-logits[b, t, k].log_softmax(-1)[target[b, t, k]])
                    hits.append(float(logits[b, t, k].argmax() == target[b, t, k]))
    torch.testing.assert_close(out["loss"], torch.stack(nll).mean())
    torch.testing.assert_close(out["perplexity"], torch.stack(nll).mean().exp())
    assert out["token_accuracy"].item() == pytest.approx(sum(hits) / len(hits))
