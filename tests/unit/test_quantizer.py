import os
import socket

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from posegpt.metrics.codebook import CodebookUsage, count_codes
from posegpt.models.quantizer import (
    ProductQuantizer,
    code_counts,
    codebook_perplexity,
    codebook_stats,
)


def make(**kwargs):
    kwargs.setdefault("init_from_data", False)
    kwargs.setdefault("reset_dead", False)
    return ProductQuantizer(**kwargs)


def test_nearest_code_assignment_matches_brute_force():
    torch.manual_seed(0)
    q = make(dim=12, num_codebooks=3, codebook_size=7).eval()
    z = torch.randn(2, 5, 12)
    out = q(z)
    chunks = z.view(2, 5, 3, 4)
    for k in range(3):
        brute = torch.cdist(chunks[:, :, k].reshape(-1, 4), q.codebook[k]).argmin(-1).view(2, 5)
        assert torch.equal(out.indices[..., k], brute)
    assert torch.allclose(out.quantized, q.decode(out.indices))
    assert out.indices.shape == (2, 5, 3)
    assert torch.equal(q.encode(z), out.indices)  # forward's search is encode's


def test_encode_under_autocast_masks_padding_and_decode_inverts_it():
    torch.manual_seed(0)
    q = make(dim=8, num_codebooks=2, codebook_size=5).eval()
    z = torch.randn(3, 4, 8)
    valid = torch.ones(3, 4, dtype=torch.bool)
    valid[2, 1:] = False
    with torch.autocast("cpu", dtype=torch.bfloat16):
        masked = q.encode(z, valid)
    plain = q.encode(z)
    assert torch.equal(masked[valid], plain[valid]) and (masked[~valid] == 0).all()
    assert torch.equal(q.encode(q.decode(plain)), plain)  # a code's nearest code is itself
    assert q.decode(plain).shape == (3, 4, 8) and q.decode(plain).dtype == torch.float32
    assert torch.equal(q.code_vectors()[0, plain[0, 0, 0]], q.decode(plain)[0, 0, :4])
    with pytest.raises(ValueError, match="indices"):
        q.decode(torch.full((1, 2), 5))


def test_straight_through_gradient_and_commitment_loss():
    q = make(dim=4, num_codebooks=2, codebook_size=3, beta=0.5).eval()
    z = torch.randn(1, 3, 4, requires_grad=True)
    out = q(z)
    expected = 0.5 * (z - q.decode(out.indices)).pow(2).mean()
    assert torch.allclose(out.loss, expected)
    out.quantized.sum().backward()
    assert torch.allclose(z.grad, torch.ones_like(z))


def test_ema_update_on_a_hand_made_case():
    q = make(dim=1, num_codebooks=1, codebook_size=2, decay=0.5, eps=1e-9)
    q.codebook.copy_(torch.tensor([[[0.0], [10.0]]]))
    q.ema_sum.copy_(q.codebook)
    q.ema_count.fill_(1.0)
    q.train()(torch.tensor([[[1.0], [2.0], [9.0]]]))
    # counts (2, 1), sums (3, 9): ema_count (1.5, 1.0), ema_sum (1.5, 9.5)
    assert torch.allclose(q.ema_count, torch.tensor([[1.5, 1.0]]))
    assert torch.allclose(q.ema_sum, torch.tensor([[[1.5], [9.5]]]))
    assert torch.allclose(q.codebook, torch.tensor([[[1.0], [9.5]]]), atol=1e-6)
    assert torch.allclose(q.usage, torch.tensor([[1.5, 1.0]]))
    q.dead_threshold = 1.2
    assert q.dead_codes().tolist() == [[False, True]]


def test_bypass_passes_the_latent_on_and_still_counts_and_updates():
    torch.manual_seed(1)
    plain, bypass = (
        make(dim=4, num_codebooks=2, codebook_size=3),
        make(dim=4, num_codebooks=2, codebook_size=3, bypass=True),
    )
    bypass.load_state_dict(plain.state_dict())
    z = torch.randn(2, 5, 4, requires_grad=True)
    valid = torch.ones(2, 5, dtype=torch.bool)
    valid[1, 3:] = False
    ref, out = plain.train()(z, valid), bypass.train()(z, valid)
    assert out.quantized is z and out.loss.item() == 0.0
    assert torch.equal(out.indices, ref.indices) and torch.equal(out.counts, ref.counts)
    assert torch.equal(bypass.codebook, plain.codebook) and torch.equal(bypass.usage, plain.usage)


def test_bypass_keeps_the_codebook_term_of_a_loss_updated_codebook():
    torch.manual_seed(2)
    q = make(dim=4, num_codebooks=2, codebook_size=3, update="loss", bypass=True).train()
    z = torch.randn(2, 5, 4, requires_grad=True)
    out = q(z)
    codes = q.decode(out.indices).detach()
    expected = (z.detach() - codes).pow(2).mean()  # the codebook term alone, no commitment
    assert out.quantized is z and out.loss.item() == pytest.approx(expected.item(), rel=1e-6)
    out.loss.backward()
    assert q.codebook.grad is not None and q.codebook.grad.abs().sum() > 0
    assert z.grad is None  # the encoder is not pulled toward the codes


def test_laplace_smoothing_keeps_unused_codes_finite():
    q = make(dim=2, num_codebooks=1, codebook_size=3, decay=0.0, eps=1e-5)
    q.codebook.copy_(torch.tensor([[[0.0, 0.0], [5.0, 5.0], [9.0, 9.0]]]))
    q.train()(torch.zeros(1, 4, 2))
    assert torch.isfinite(q.codebook).all()


def test_padded_positions_neither_count_nor_update():
    torch.manual_seed(1)
    a, b = (
        make(dim=4, num_codebooks=2, codebook_size=5),
        make(dim=4, num_codebooks=2, codebook_size=5),
    )
    b.load_state_dict(a.state_dict())
    z = torch.randn(2, 6, 4)
    valid = torch.ones(2, 6, dtype=torch.bool)
    valid[1, 3:] = False
    padded = z.clone()
    padded[1, 3:] = 1e3  # garbage where the mask is off
    out_a = a.train()(z, valid)
    out_b = b.train()(padded, valid)
    assert torch.equal(out_a.counts, out_b.counts) and out_a.counts.sum() == 9 * 2
    assert torch.allclose(a.codebook, b.codebook) and torch.allclose(a.usage, b.usage)
    assert torch.allclose(out_a.loss, out_b.loss)


def test_initialisation_from_data_and_dead_code_reset():
    torch.manual_seed(2)
    q = ProductQuantizer(
        dim=2, num_codebooks=1, codebook_size=8, decay=1.0, reset_dead=True, dead_threshold=0.5
    )
    assert not q.initialized
    data = torch.randn(1, 50, 2)
    q.train()(data)  # decay 1: the update keeps the initial codes
    assert q.initialized
    # every code was set from an encoder output
    assert (torch.cdist(q.codebook[0], data[0]).min(-1).values < 1e-5).all()
    q.decay = 0.5
    # now feed a single point: the other codes die and are reset to recent outputs
    point = torch.full((1, 20, 2), 3.0)
    for _ in range(6):
        q(point)
    assert (q.codebook[0] == 3.0).all(-1).sum() >= 2
    assert (q.usage >= 0.5).any()


def test_dead_code_reset_off_leaves_codes_alone():
    torch.manual_seed(3)
    q = ProductQuantizer(dim=2, num_codebooks=1, codebook_size=8, decay=0.5, reset_dead=False)
    q.train()(torch.randn(1, 50, 2))
    for _ in range(6):
        q(torch.full((1, 20, 2), 3.0))
    at_point = ((q.codebook[0] - 3.0).abs().amax(-1) < 1e-3).sum()
    assert at_point <= 1  # only the code the point maps to goes there; none is reset


def test_state_dict_round_trip_keeps_codebooks_and_statistics():
    torch.manual_seed(4)
    q = ProductQuantizer(dim=6, num_codebooks=2, codebook_size=4)
    q.train()(torch.randn(3, 7, 6))
    state = q.state_dict()
    assert {"codebook", "ema_count", "ema_sum", "usage", "initialized"} <= set(state)
    fresh = ProductQuantizer(dim=6, num_codebooks=2, codebook_size=4)
    fresh.load_state_dict(state)
    for key, value in q.state_dict().items():
        assert torch.equal(fresh.state_dict()[key], value), key
    z = torch.randn(2, 3, 6)
    assert torch.equal(q.eval()(z).indices, fresh.eval()(z).indices)


def test_loss_updated_codebooks_learn_by_gradient():
    q = make(dim=4, num_codebooks=2, codebook_size=3, update="loss")
    assert isinstance(q.codebook, torch.nn.Parameter) and "ema_sum" not in q.state_dict()
    out = q.train()(torch.randn(2, 5, 4))
    out.loss.backward()
    assert q.codebook.grad is not None and q.codebook.grad.abs().sum() > 0


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="divisible"):
        ProductQuantizer(dim=10, num_codebooks=3)
    with pytest.raises(ValueError, match="update"):
        ProductQuantizer(dim=4, num_codebooks=2, update="kmeans")


def test_codebook_usage_metric():
    metric = CodebookUsage(num_codebooks=2, codebook_size=4)
    indices = torch.tensor([[[0, 1], [1, 1], [3, 2]]])
    valid = torch.tensor([[True, True, False]])
    metric.update(indices, valid)
    stats = metric.compute()
    assert stats.usage == pytest.approx((2 / 4 + 1 / 4) / 2)
    assert stats.perplexity == pytest.approx((2.0 + 1.0) / 2)
    # the quantizer's batch statistics are the same pair, in the same order
    direct = codebook_stats(metric.counts)
    assert type(direct) is type(stats) and tuple(map(float, direct)) == tuple(map(float, stats))
    out = ProductQuantizer(dim=4, num_codebooks=2, codebook_size=4).eval()(torch.randn(1, 5, 4))
    from_counts = codebook_stats(out.counts)
    assert (out.usage, out.perplexity) == (from_counts.usage, from_counts.perplexity)


def test_code_counts_and_per_codebook_stats():
    indices = torch.tensor([[[0, 1], [1, 1], [3, 2]]])
    valid = torch.tensor([[True, True, False]])
    counts = code_counts(indices, 4, valid)
    assert counts.dtype == torch.float32
    assert counts.tolist() == [[1, 1, 0, 0], [0, 2, 0, 0]]
    assert code_counts(indices, 4).tolist() == [[1, 1, 0, 1], [0, 2, 1, 0]]
    per = codebook_stats(counts, per_codebook=True)
    assert per.usage.tolist() == [0.5, 0.25] and per.perplexity.tolist() == [2.0, 1.0]
    mean = codebook_stats(counts)
    assert (float(mean.usage), float(mean.perplexity)) == (0.375, 1.5)


def test_codebook_perplexity_per_codebook():
    counts = torch.tensor([[5.0, 5.0, 5.0, 5.0], [7.0, 0.0, 0.0, 0.0], [3.0, 1.0, 0.0, 0.0]])
    p = torch.tensor([0.75, 0.25])
    reference = torch.tensor([4.0, 1.0, float(torch.exp(-(p * p.log()).sum()))])
    torch.testing.assert_close(codebook_perplexity(counts), reference)
    assert codebook_perplexity(torch.zeros(2, 3)).tolist() == [1.0, 1.0]  # nothing counted


def test_count_codes_counts_valid_steps_of_the_first_batches():
    grids = [torch.tensor([[[0, 1], [1, 1], [3, 2]]]), torch.tensor([[[2, 0], [2, 0], [2, 0]]])]
    valid = [torch.tensor([[True, True, False]]), torch.ones(1, 3, dtype=torch.bool)]
    batches = [0, 1]  # the encoder below stands in for VQStage.encode and takes their ids

    def encode(batch):
        return grids[batch], valid[batch]

    counts = count_codes(encode, batches, num_codebooks=2, codebook_size=4)
    assert counts.tolist() == [[1, 1, 3, 0], [3, 2, 0, 0]]
    first = count_codes(encode, batches, num_codebooks=2, codebook_size=4, max_batches=1)
    assert first.tolist() == [[1, 1, 0, 0], [0, 2, 0, 0]]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    torch.manual_seed(100 + rank)  # each rank sees different data and draws different randoms
    q = ProductQuantizer(
        dim=8, num_codebooks=2, codebook_size=16, decay=0.8, dead_threshold=0.2
    ).train()
    for _ in range(5):
        q(torch.randn(4, 10, 8) + rank)
    torch.save({k: v.clone() for k, v in q.state_dict().items()}, f"{out}/rank{rank}.pt")
    dist.destroy_process_group()


def test_ddp_ranks_hold_identical_codebooks(tmp_path):
    mp.spawn(_ddp_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    a, b = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert a["initialized"]
