"""Long motion: its speed on the CPU, and (``--ckpt``) its quality on real data (JSON).

    python benchmarks/long_motion.py [--threads 2] [--repeats 3]
    python benchmarks/long_motion.py --ckpt <prior ckpt> --evaluator <classifier ckpt> \
        [data=bandai_namco] [--samples 8] [--actions walk,run] [--context 32] \
        [--switch-context 16] [--out FILE]

Timing (no ``--ckpt``):

The paper-size prior and VQ (``model=paper``: its prior trained on 64-frame crops, so its
sliding windows are 64 frames with 32 of context; the VQ downsamples by 2), random weights
(the cost does not depend on them), float32, KV cache on:

1. ``minute``: 1200 frames at 20 fps of one action, batch 1;
2. ``sequences``: 32 motions of 200 frames (ten seconds), each three actions of about
   3.3 s, a new window at every switch.

Every timing is the best of ``--repeats`` runs, with the machine's matmul rate beside it.
The target: a minute of motion in at most 10 s on 2 cores. Prints and writes
benchmarks/results/long_motion.json.

Quality (``--ckpt``: a prior trained on real data, e.g. ``experiment=real_motion``'s; the
data config its checkpoint stores, or ``data=...``), per action, for the real test clips,
plain generations of the prior's crop length, one minute of each action
(``sample.py length=1200 action=<a>``, ``--samples`` each) and four-action sequences
(``--sequence``, default ``walk:80,wave-left-hand:60,run:80,raise-up-both-hands:60``):

- pelvis speed (horizontal, m/s): the median over frames; for a minute, the median of
  every 10 s block of every sample and the worst block's ratio to the real clips' median
  of that action; for a sequence, each segment's median against its action's;
- the largest joint step of each frame pair (m): p50 / p99 / max, and the fraction of
  pairs over the real clips' 99.9th percentile;
- the foot skating ratio and the mean joint acceleration (:mod:`posegpt.metrics`);
- for sequences, per-segment recognition by the ``--evaluator`` classifier (crops
  canonicalised, 5 frames left out at each switch: :class:`posegpt.metrics.sequence.SequenceScore`).

Writes benchmarks/results/long_motion_real.json (``--out``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import torch
from common import machine, matmul_gflops, timed, write_result
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from posegpt.body import forward_kinematics_matrix
from posegpt.data.batch import collate_motion
from posegpt.data.datamodule import MotionDataset, prepared_datamodule
from posegpt.data.segments import frame_segments
from posegpt.metrics.foot_skating import skating_ratios
from posegpt.metrics.jitter import jitter
from posegpt.metrics.sequence import SequenceScore
from posegpt.models.evaluator import load_classifier_evaluator
from posegpt.models.gpt import MotionGPT
from posegpt.models.vq import MotionVQ
from posegpt.sampling.long import DEFAULT_TAIL, generate_long, window_plan
from posegpt.sampling.settings import SamplingSettings
from posegpt.stages.generation import generate_motions
from posegpt.stages.loading import load_stage
from posegpt.utils.config import register_resolvers, to_primitive

ROOT = Path(__file__).resolve().parents[1]
FPS = 20.0


def models() -> tuple[MotionGPT, MotionVQ, int]:
    """The paper-size prior (12 actions) and VQ, eval mode, and the prior's crop length."""
    conf = OmegaConf.to_container(
        OmegaConf.load(ROOT / "conf" / "model" / "paper.yaml"), resolve=True
    )
    torch.manual_seed(0)
    vq_net = {k: v for k, v in conf["vq"].items() if k != "_target_"}
    vq = MotionVQ(**vq_net).eval()
    prior = {k: v for k, v in conf["prior"].items() if k != "_target_"}
    q = conf["vq"]["quantizer"]
    gpt = MotionGPT(q["num_codebooks"], q["codebook_size"], 12, **prior).eval()
    return gpt, vq, int(conf["prior_optim"]["seq_len"])


BLOCK_S = 10.0  # seconds per speed block of a minute
MINUTE = 1200  # frames: a minute at 20 fps
SEQUENCE = "walk:80,wave-left-hand:60,run:80,raise-up-both-hands:60"


def joint_steps(joints: torch.Tensor, length: torch.Tensor) -> np.ndarray:
    """The largest joint displacement (m) of every valid frame pair of motions (N, T, 24, 3)."""
    steps = (joints[:, 1:] - joints[:, :-1]).norm(dim=-1).amax(-1)  # (N, T - 1)
    valid = torch.arange(joints.shape[1] - 1)[None] < (length - 1)[:, None]
    return steps[valid].double().numpy()


def pelvis_speed(joints: torch.Tensor, fps: float) -> torch.Tensor:
    """(N, T - 1) horizontal speed of the pelvis (m/s) between consecutive frames."""
    return (joints[:, 1:, 0, [0, 2]] - joints[:, :-1, 0, [0, 2]]).norm(dim=-1) * fps


def quality(
    joints: torch.Tensor, length: torch.Tensor, fps: float, real_p999: float | None
) -> dict[str, Any]:
    """Pelvis speed, joint steps, skating ratio and acceleration of a set of motions."""
    mask = torch.arange(joints.shape[1])[None] < length[:, None]
    speed = pelvis_speed(joints, fps)[mask[:, 1:] & mask[:, :-1]]
    steps = joint_steps(joints, length)
    out = {
        "motions": len(joints),
        "pelvis_speed_median_m_s": float(speed.median()),
        "step_p50_m": float(np.percentile(steps, 50)),
        "step_p99_m": float(np.percentile(steps, 99)),
        "step_max_m": float(steps.max()),
        "skating_ratio": float(skating_ratios(joints, mask, fps).nanmean()),
        "acceleration_m_s2": jitter(joints, mask, fps)["acceleration_m_s2"],
    }
    if real_p999 is not None:
        out["pairs_over_real_p999"] = float((steps > real_p999).mean())
    return out


def block_speeds(joints: torch.Tensor, fps: float) -> np.ndarray:
    """(N, blocks) the median pelvis speed of every :data:`BLOCK_S` block of each motion."""
    speed = pelvis_speed(joints, fps)
    size = int(BLOCK_S * fps)
    blocks = speed.shape[1] // size
    return speed[:, : blocks * size].reshape(len(speed), blocks, size).median(-1).values.numpy()


def real_quality(module, stored: dict, overrides: list[str]) -> tuple[Any, dict]:
    """The prior's data (its stored config, or ``overrides`` composed as train.py would)
    and the quality of its real test clips, whole, per action and in all."""
    data_cfg = stored["data"]
    if overrides:
        register_resolvers()
        with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
            data_cfg = to_primitive(compose("train", overrides=overrides).data)
    datamodule = prepared_datamodule(data_cfg, "long_motion.py")
    test = datamodule.dataset("test")
    whole = MotionDataset(
        test.clips, max(c.num_frames for c in test.clips), canonical=test.canonical
    )
    batch = collate_motion([whole[i] for i in range(len(whole))])
    joints = batch.joints().float()
    steps = joint_steps(joints, batch.length)
    p999 = float(np.percentile(steps, 99.9))
    fps = datamodule.fps
    per_action = {}
    for a, name in enumerate(datamodule.class_names):
        chosen = batch.action == a
        if chosen.any():
            per_action[name] = quality(joints[chosen], batch.length[chosen], fps, p999)
    return datamodule, {
        "all": quality(joints, batch.length, fps, p999),
        "per_action": per_action,
        "step_p999_m": p999,
    }


def generated(
    module, stored: dict, request: dict, windows: dict | None = None
) -> tuple[torch.Tensor, torch.Tensor, Any]:
    """Joints (N, T, 24, 3), lengths and the motions of one sample.py request
    (``windows``: its context and switch_context, if not the defaults)."""
    base = {
        "num_samples": 8,
        "seed": 0,
        "max_length": 12000,
        "window": None,
        "context": None,
        "switch_context": None,
        "blend": 8,
        "tail": DEFAULT_TAIL,
        "device": "cpu",
        "action": None,
        "length": None,
        "actions": None,
        "foot_lock": False,
        **(windows or {}),
    }
    motions = generate_motions(module, stored, {**base, **request}, SamplingSettings())
    joints = forward_kinematics_matrix(motions.rotmat, motions.trans)
    return joints, motions.length, motions


def quality_report(args: argparse.Namespace) -> dict[str, Any]:
    """Every figure of the module docstring's quality part, per action."""
    module, stored = load_stage(args.ckpt)
    datamodule, real = real_quality(module, stored, args.overrides)
    fps, names, p999 = datamodule.fps, datamodule.class_names, real["step_p999_m"]
    crop = int(stored["data"]["seq_len"])
    windows = {
        "context": args.context,
        "switch_context": args.switch_context,
        "tail": DEFAULT_TAIL if args.tail is None else args.tail,
    }
    chosen = args.actions.split(",") if args.actions else names
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        raise SystemExit(f"--actions: unknown {unknown} (the prior's: {', '.join(names)})")
    plain, minute = {}, {}
    for name in chosen:
        joints, length, _ = generated(
            module, stored, {"action": name, "length": crop, "num_samples": args.samples}
        )
        plain[name] = quality(joints, length, fps, p999)
        joints, length, _ = generated(
            module,
            stored,
            {"action": name, "length": MINUTE, "num_samples": args.samples},
            windows,
        )
        figures = quality(joints, length, fps, p999)
        blocks = block_speeds(joints, fps)
        real_speed = real["per_action"].get(name, {}).get("pelvis_speed_median_m_s")
        figures["block_speed_m_s"] = blocks.round(3).tolist()
        if real_speed:
            ratio = blocks / real_speed
            figures["block_speed_vs_real_min"] = float(ratio.min())
            figures["block_speed_vs_real_max"] = float(ratio.max())
        minute[name] = figures
    actions = [f"{part}" for part in args.sequence.split(",")]
    joints, length, motions = generated(
        module, stored, {"actions": actions, "num_samples": args.samples}, windows
    )
    sequence = quality(joints, length, fps, p999)
    segments = [
        [(s.start, s.end, int(s.label)) for s in frame_segments(labels.numpy(), int(n))]
        for labels, n in zip(motions.frame_action, motions.length, strict=True)
    ]
    segment_speed = []
    for row, parts in zip(pelvis_speed(joints, fps), segments, strict=True):
        for start, end, action in parts:
            real_speed = real["per_action"].get(names[action], {}).get("pelvis_speed_median_m_s")
            median = float(row[start : end - 1].median())
            segment_speed.append(
                {
                    "action": names[action],
                    "speed_m_s": median,
                    "vs_real": median / real_speed if real_speed else None,
                }
            )
    sequence["segments"] = segment_speed
    if args.evaluator:
        score = SequenceScore(load_classifier_evaluator(str(args.evaluator), "zeros"), fps)
        score.update(joints, length, segments)
        sequence["segment_accuracy"] = float(score.compute()["segment_accuracy"])
    return {
        "benchmark": "long_motion_real",
        "ckpt": str(args.ckpt),
        "samples_per_request": args.samples,
        "context": args.context,
        "switch_context": args.switch_context,
        "tail": windows["tail"],
        "fps": fps,
        "real_test_clips": real,
        "plain": plain,
        "minute": minute,
        "sequence": {"actions": actions, **sequence},
        "machine": machine(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--ckpt", type=Path, help="a prior checkpoint: measure quality")
    parser.add_argument("--evaluator", type=Path, help="a classifier checkpoint (sequences)")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--sequence", default=SEQUENCE)
    parser.add_argument("--actions", help="only these actions' minutes (a,b,...; default all)")
    parser.add_argument("--context", type=int, help="context frames (default: half a window)")
    parser.add_argument("--switch-context", type=int, help="context frames at a switch")
    parser.add_argument("--tail", type=int, help="frames each window makes and drops (default 4)")
    parser.add_argument("overrides", nargs="*", help="data=<name> and its keys")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.ckpt is not None:
        result = quality_report(args)
        out = args.out or ROOT / "benchmarks" / "results" / "long_motion_real.json"
        write_result(result, out)
        return
    args.out = args.out or ROOT / "benchmarks" / "results" / "long_motion.json"
    gpt, vq, window = models()
    context = window // 2

    def run(labels: torch.Tensor) -> None:
        generate_long(
            gpt,
            vq,
            labels,
            labels.shape[1],
            window=window,
            context=context,
            generator=torch.Generator().manual_seed(0),
        )

    minute = torch.zeros(1, 1200, dtype=torch.long)
    thirds = torch.tensor([0] * 67 + [3] * 67 + [7] * 66)
    sequences = torch.stack([(thirds + i) % 12 for i in range(32)])
    minute_s = timed(lambda: run(minute), args.repeats, warmup=1, reduce=min)
    sequences_s = timed(lambda: run(sequences), args.repeats, warmup=1, reduce=min)
    result = {
        "benchmark": "long_motion",
        "model": "paper",
        "threads": args.threads,
        "dtype": "float32",
        "window_frames": window,
        "context_frames": context,
        "tail_frames": DEFAULT_TAIL,
        "minute": {
            "frames": 1200,
            "fps": FPS,
            "batch": 1,
            "windows": len(window_plan(1200, window, context, [], tail=DEFAULT_TAIL)),
            "seconds": round(minute_s, 3),
            "realtime_factor": round(60.0 / minute_s, 2),
            "target_s": 10.0,
        },
        "sequences": {
            "batch": 32,
            "frames": 200,
            "actions_per_sequence": 3,
            "windows": len(window_plan(200, window, context, [67, 134], tail=DEFAULT_TAIL)),
            "seconds": round(sequences_s, 3),
            "motion_seconds_per_s": round(32 * 10.0 / sequences_s, 1),
        },
        "machine": machine(),
        "matmul_2048_gflops_per_s": matmul_gflops(),
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
