"""Seconds per training step of a VQ or prior config on CPU (JSON).

    python benchmarks/train_step.py [--model official] [--batch 64] [--frames 64] [--threads 2]
        [--precision 32|bf16-mixed]
    python benchmarks/train_step.py --stage prior [--model official] [--batch 32] [--frames 64]

VQ (the default): builds ``model.vq`` of the chosen size from conf/model/<model>.yaml,
times a full training step (forward, the stage's losses, backward, the stage's own
optimizer: fused Adam), an encode and a decode of a batch of real-looking motion, in fp32
(or under bf16 autocast, as ``trainer.precision=bf16-mixed`` runs it). Writes
benchmarks/results/train_step_<model>.json (``..._<model>_bf16.json``).

Prior (``--stage prior``): builds ``model.prior`` with the K and V of that size's VQ and
times its training step on cached indices (what ``data.tokens=cache`` feeds it): the
teacher-forced forward over the frames / f latent steps, the masked cross-entropy,
backward and the optimizer step the stage configures (weight-decay groups), in train mode
(dropout on), in fp32 or bf16-mixed. Writes benchmarks/results/train_step_prior_<model>.json
(``..._bf16.json``).

Both time 2048x2048 matmuls (fp32, and bf16 for the VQ) in the same run for scale, and
print the medians and the achieved GFLOP/s of the step (from the forward FLOPs counted by
torch, times three). On a CPU that only emulates bfloat16 (AVX2 only), the bf16 timings
are skipped (``--precision bf16-mixed`` writes no step time) and the JSON's ``bf16`` says
so; elsewhere it reads ``native``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from common import bf16_matmul_gflops, bf16_skipped, machine, matmul_gflops, timed, write_result
from omegaconf import OmegaConf
from torch.utils.flop_counter import FlopCounterMode

from posegpt.body.rotations import axis_angle_to_rot6d
from posegpt.data.batch import MotionBatch
from posegpt.metrics.tokens import masked_nll
from posegpt.models.fast_cpu import cheap_dropout
from posegpt.models.gpt import MotionGPT
from posegpt.stages.vq import VQStage
from posegpt.utils.optim import adam_with_schedule, parameter_groups

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def prior_step(args: argparse.Namespace, conf: dict) -> dict:
    """The prior's training step on cached indices (see the module docstring)."""
    net = {**conf["prior"]}
    net.pop("_target_")
    quantizer = conf["vq"]["quantizer"]
    k, v = quantizer["num_codebooks"], quantizer["codebook_size"]
    gpt = cheap_dropout(MotionGPT(k, v, 12, **net)).train()  # as the stage builds it
    optim = conf["prior_optim"]
    optimizer = adam_with_schedule(  # as the stage builds it (fused Adam)
        parameter_groups(gpt, optim["weight_decay"]),
        None,
        lr=optim["lr"],
        betas=tuple(optim["betas"]),
        weight_decay=optim["weight_decay"],
        warmup_steps=0,
        schedule="constant",
    )["optimizer"]
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.precision != "32")
    b = args.batch or optim["batch_size"]
    steps = -(-args.frames // conf["vq"]["downsample"])
    indices = torch.randint(0, v, (b, steps, k))
    mask = torch.ones(b, steps, dtype=torch.bool)
    action, length = torch.arange(b) % 12, torch.full((b,), args.frames)

    def step() -> None:
        with autocast:
            loss = masked_nll(gpt(indices, action, length), indices, mask).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    with FlopCounterMode(display=False) as counter:
        gpt(indices, action, length)
    forward_flops = counter.get_total_flops()
    step_s = timed(step, args.repeats)
    return {
        "benchmark": "prior_train_step",
        "model": args.model,
        "batch": b,
        "frames": args.frames,
        "latent_steps": steps,
        "codebooks": k,
        "codebook_size": v,
        "head": net["head"],
        "tokens": "cached indices (no VQ encode in the step)",
        "threads": args.threads,
        "precision": args.precision,
        "parameters": sum(p.numel() for p in gpt.parameters()),
        "machine": machine(),
        "train_step_s": round(step_s, 4),
        "forward_gflop": round(forward_flops / 1e9, 2),
        "train_step_gflops_per_s": round(3 * forward_flops / step_s / 1e9, 1),
        "matmul_2048_gflops_per_s": matmul_gflops(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--stage", choices=("vq", "prior"), default="vq")
    parser.add_argument("--model", default="official")
    parser.add_argument("--batch", type=int, default=None, help="vq: 64; prior: the config's")
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--precision", choices=["32", "bf16-mixed"], default="32")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    suffix = "" if args.precision == "32" else "_bf16"
    name = f"train_step_prior_{args.model}" if args.stage == "prior" else f"train_step_{args.model}"
    out = args.out or RESULTS / f"{name}{suffix}.json"
    skipped = bf16_skipped()
    if args.precision != "32" and skipped:
        write(
            {
                "benchmark": f"{args.stage}_train_step",
                "model": args.model,
                "precision": args.precision,
                "bf16": skipped,
                "machine": machine(),
            },
            out,
        )
        return
    conf = OmegaConf.to_container(
        OmegaConf.load(ROOT / "conf" / "model" / f"{args.model}.yaml"), resolve=True
    )
    if args.stage == "prior":
        write({**prior_step(args, conf), "bf16": skipped or "native"}, out)
        return
    args.batch = args.batch or 64
    net = conf["vq"]
    stage = VQStage(net, optim={"lr": 5e-5})
    stage.log = stage.log_dict = lambda *a, **k: None  # no trainer in a micro-benchmark
    optimizer = stage.configure_optimizers()["optimizer"]
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.precision != "32")
    b, t = args.batch, args.frames
    aa = 0.3 * torch.randn(b, t, 24, 3)
    batch = MotionBatch(
        axis_angle_to_rot6d(aa),
        0.1 * torch.randn(b, t, 3).cumsum(1),
        torch.ones(b, t, dtype=torch.bool),
        torch.zeros(b, dtype=torch.long),
        torch.full((b,), t),
        torch.arange(b),
        20.0,
    )
    stage.train()

    def step() -> None:
        with autocast:
            loss = stage.losses(batch, stage(batch))["loss"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def encode() -> None:
        with autocast:
            stage.encode(batch)

    indices, mask = stage.encode(batch)

    def decode() -> None:
        with autocast:
            stage.decode(indices, mask, t)

    with FlopCounterMode(display=False) as counter:
        stage(batch)
    forward_flops = counter.get_total_flops()
    step_s = timed(step, args.repeats)
    stage.eval()
    encode_s = timed(encode, args.repeats)
    decode_s = timed(decode, args.repeats)
    result = {
        "benchmark": "vq_train_step",
        "model": args.model,
        "batch": b,
        "frames": t,
        "threads": args.threads,
        "precision": args.precision,
        "optimizer": "Adam (fused)" if optimizer.defaults.get("fused") else "Adam (foreach)",
        "parameters": sum(p.numel() for p in stage.parameters()),
        "machine": machine(),
        "train_step_s": round(step_s, 4),
        "encode_s": round(encode_s, 4),
        "decode_s": round(decode_s, 4),
        "forward_gflop": round(forward_flops / 1e9, 2),
        "train_step_gflops_per_s": round(3 * forward_flops / step_s / 1e9, 1),
        "matmul_2048_gflops_per_s": matmul_gflops(),
        "matmul_2048_bf16_gflops_per_s": bf16_matmul_gflops(),
        "bf16": skipped or "native",
    }
    write(result, out)


def write(result: dict, out: Path) -> None:
    """Print ``result`` and write it to ``out`` as JSON."""
    write_result(result, out)


if __name__ == "__main__":
    main()
