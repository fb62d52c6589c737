"""Action x style on real data: what a prior conditioned on content and style makes (JSON).

    python benchmarks/styles.py --prior <style prior ckpt> --evaluator <classifier ckpt> \
        --style-evaluator <style classifier ckpt> [--ablation <action-only prior ckpt>] \
        [--action walk] [--styles active,elderly,exhausted] [--samples 16] [--out FILE]

With the priors of ``experiment=real_motion_style`` (or a style prior trained over the VQ
of ``experiment=real_motion``), on the data the style prior's checkpoint stores:

1. guidance on the style: ``eval.py``'s protocol (``--protocol-samples`` motions x
   ``--repetitions``) at each ``sampling.guidance_style`` of ``--guidance`` (1, 1.5, 2,
   3): style accuracy, action
   accuracy and FID (the ``--ablation`` prior, without a style condition, beside it), and
   a plot of the accuracies against the guidance (``--guidance-figure``);
2. one sequence of three (action, style) segments (``--sequence``, ``sample.py
   actions=[walk/elderly:80,...]``, ``--samples`` motions), each segment scored for its
   action and its style (crops canonicalised, the switches' frames left out:
   :class:`posegpt.metrics.sequence.SequenceScore`);
3. one action in each style (``--action``, ``--samples`` motions of the prior's crop
   length per style): the median pelvis speed (m/s) and the trunk's lean (degrees from
   vertical, pelvis to neck), beside the same figures of the real clips of that action
   and style (every split: a cell has a handful of test clips); and a picture of one
   motion per style in ``--styles`` (``--figure``, side view, frames spread over the
   motion).

Prints and writes benchmarks/results/styles.json (``--out``).
"""

from __future__ import annotations

import argparse
import copy
import json
import tempfile
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from common import machine, write_result
from hydra import compose, initialize_config_dir

from posegpt.body import forward_kinematics_matrix
from posegpt.body.skeleton import smpl_skeleton
from posegpt.cli.eval import evaluate
from posegpt.data.batch import collate_motion
from posegpt.data.datamodule import MotionDataset, prepared_datamodule
from posegpt.data.segments import frame_segments
from posegpt.metrics.sequence import SequenceScore
from posegpt.models.evaluator import load_classifier_evaluator
from posegpt.sampling.settings import SamplingSettings
from posegpt.stages.generation import generate_motions
from posegpt.stages.loading import load_stage
from posegpt.utils.config import register_resolvers

ROOT = Path(__file__).resolve().parents[1]
PELVIS, NECK = 0, 12


def pelvis_speed(joints: torch.Tensor, length: torch.Tensor, fps: float) -> float:
    """The median horizontal pelvis speed (m/s) over the valid frame pairs of motions."""
    speed = (joints[:, 1:, PELVIS, [0, 2]] - joints[:, :-1, PELVIS, [0, 2]]).norm(dim=-1) * fps
    valid = torch.arange(joints.shape[1] - 1)[None] < (length - 1)[:, None]
    return float(speed[valid].median())


def trunk_lean(joints: torch.Tensor, length: torch.Tensor) -> float:
    """The median angle (degrees) between the pelvis-to-neck vector and the vertical."""
    trunk = joints[:, :, NECK] - joints[:, :, PELVIS]
    cos = trunk[..., 1] / trunk.norm(dim=-1).clamp_min(1e-9)
    angle = torch.rad2deg(torch.acos(cos.clamp(-1, 1)))
    valid = torch.arange(joints.shape[1])[None] < length[:, None]
    return float(angle[valid].median())


def request(**keys: Any) -> dict[str, Any]:
    """A sample.py request (conf/sample.yaml's defaults) with ``keys``."""
    base = {
        "num_samples": 1,
        "seed": 0,
        "max_length": 12000,
        "device": "cpu",
        "window": None,
        "context": None,
        "switch_context": None,
        "blend": 8,
        "action": None,
        "actions": None,
        "length": None,
        "style": None,
        "styles": None,
    }
    return {**base, **keys}


def joints_of(motions) -> torch.Tensor:
    with torch.no_grad():
        return forward_kinematics_matrix(motions.rotmat, motions.trans)


def protocol(args: argparse.Namespace, ckpt: Path, guidance_style: float) -> dict[str, Any]:
    """eval.py's protocol on ``ckpt`` with the style evaluator, at ``guidance_style``."""
    out = Path(tempfile.mkdtemp(prefix="styles_eval_"))
    overrides = [
        f"ckpt={ckpt}",
        "evaluator=classifier",
        f"evaluator.ckpt={args.evaluator}",
        f"style_evaluator.ckpt={args.style_evaluator}",
        "data=bandai_namco",
        "data.style_from=style",
        f"eval.num_samples={args.protocol_samples}",
        f"eval.repetitions={args.repetitions}",
        "eval.foot_lock_row=false",
        "eval.novelty=false",
        f"sampling.guidance_style={guidance_style}",
        f"out={out}",
        f"paths.output_dir={out}",
        "logger=none",
        *args.overrides,
    ]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("eval", overrides)
    evaluate(cfg)
    results = json.loads((out / "metrics.json").read_text())
    keys = ("style_accuracy", "accuracy", "fid", "style_fid")
    return {
        "guidance_style": guidance_style,
        "generated": {k: results["metrics"][k]["mean"] for k in keys},
        "real": {k: results["real"][k]["mean"] for k in keys},
        "cells": results["styles"]["generated"]["cells"],
        "real_cells": results["styles"]["real"]["cells"],
    }


def sequence_scores(
    args: argparse.Namespace, module, stored: dict, evaluators: dict
) -> dict[str, Any]:
    """The ``--sequence`` request's segments, each scored for its action and style."""
    items = args.sequence.split(",")
    motions = generate_motions(
        module, stored, request(actions=items, num_samples=args.samples), SamplingSettings()
    )
    joints, fps = joints_of(motions), motions.fps
    out: dict[str, Any] = {"actions": items, "motions": len(joints), "segments": []}
    for kind, labels in (("action", motions.frame_action), ("style", motions.frame_style)):
        segments = [frame_segments(row.numpy()) for row in labels]
        score = SequenceScore(evaluators[kind], fps)
        score.update(joints, motions.length, segments)
        out[f"{kind}_segment_accuracy"] = float(score.compute()["segment_accuracy"])
        per_segment = []
        for s in range(len(segments[0])):
            one = SequenceScore(evaluators[kind], fps)
            one.update(joints, motions.length, [[row[s]] for row in segments])
            per_segment.append(float(one.compute()["segment_accuracy"]))
        out[f"{kind}_accuracy_per_segment"] = per_segment
    return out


def real_cell(datamodule, action: int, style: int) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The joints and lengths of every clip of one (action, style) cell, all splits."""
    clips = []
    for split in ("train", "val", "test"):
        dataset = datamodule.dataset(split)
        clips += [
            c
            for c, s in zip(dataset.clips, dataset.styles, strict=True)
            if int(c.label) == action and s == style
        ]
    if not clips:
        return None
    whole = MotionDataset(clips, max(c.num_frames for c in clips))
    batch = collate_motion([whole[i] for i in range(len(clips))])
    with torch.no_grad():
        return batch.joints().float(), batch.length


def per_style(args: argparse.Namespace, module, stored: dict) -> tuple[dict[str, Any], dict]:
    """``--action`` in every style: generated and real speed and trunk lean."""
    names, styles = module.class_names, module.style_names
    action = names.index(args.action)
    data_cfg = copy.deepcopy(stored["data"])
    datamodule = prepared_datamodule(data_cfg, "benchmarks/styles.py")
    rows, shown = {}, {}
    for s, style in enumerate(styles):
        motions = generate_motions(
            module,
            stored,
            request(action=args.action, style=style, num_samples=args.samples, seed=s),
            SamplingSettings(),
        )
        joints = joints_of(motions)
        row = {
            "generated_speed_m_s": pelvis_speed(joints, motions.length, motions.fps),
            "generated_trunk_deg": trunk_lean(joints, motions.length),
        }
        real = real_cell(datamodule, action, s)
        if real is not None:
            row["real_clips"] = len(real[0])
            row["real_speed_m_s"] = pelvis_speed(*real, motions.fps)
            row["real_trunk_deg"] = trunk_lean(*real)
        rows[style] = row
        shown[style] = joints[0, : int(motions.length[0])]
    return rows, shown


def draw(shown: dict[str, torch.Tensor], styles: list[str], action: str, path: Path) -> None:
    """One motion per style, side view (z forward, y up), five frames spread over it, on
    the same scale."""
    plt.switch_backend("Agg")
    parents = smpl_skeleton().parents
    fig, axes = plt.subplots(
        1, len(styles), figsize=(4.5 * len(styles), 3.2), squeeze=False, sharey=True
    )
    reach = max(float(shown[s][..., 2].max()) for s in styles) + 0.3
    for ax, style in zip(axes[0], styles, strict=True):
        joints = shown[style].numpy()
        frames = np.linspace(0, len(joints) - 1, 5).round().astype(int)
        for k, f in enumerate(frames):
            pose = joints[f]
            shade = 0.25 + 0.75 * k / (len(frames) - 1)
            for j, p in enumerate(parents):
                if p >= 0:
                    ax.plot(pose[[p, j], 2], pose[[p, j], 1], color=(0, 0, 0, shade), lw=1.2)
        ax.set_title(f"{action}, {style}")
        ax.set_aspect("equal")
        ax.set_xlabel("forward (m)")
        ax.set_xlim(-0.5, reach)
        ax.set_ylim(-0.05, 1.9)
    axes[0][0].set_ylabel("up (m)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_guidance(guidance: list[dict[str, Any]], path: Path) -> None:
    """Style and action accuracy of the generated motions against ``guidance_style``,
    the real clips' as dashed lines."""
    plt.switch_backend("Agg")
    scales = [g["guidance_style"] for g in guidance]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for i, (key, name) in enumerate((("style_accuracy", "style"), ("accuracy", "action"))):
        ax.plot(scales, [g["generated"][key] for g in guidance], "o-", color=f"C{i}", label=name)
        ax.axhline(guidance[0]["real"][key], ls="--", lw=0.8, color=f"C{i}", label=f"real, {name}")
    ax.set_xlabel("sampling.guidance_style")
    ax.set_ylabel("accuracy")
    ax.set_xticks(scales)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--prior", type=Path, required=True)
    parser.add_argument("--ablation", type=Path, default=None)
    parser.add_argument("--evaluator", type=Path, required=True)
    parser.add_argument("--style-evaluator", type=Path, required=True)
    parser.add_argument("--protocol-samples", type=int, default=500)
    parser.add_argument("--repetitions", type=int, default=5)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--guidance", default="1,1.5,2,3", help="guidance_style values")
    parser.add_argument("--action", default="walk")
    parser.add_argument("--styles", default="active,elderly,exhausted")
    parser.add_argument(
        "--sequence", default="walk/elderly:80,wave-right-hand/active:60,run/exhausted:80"
    )
    parser.add_argument("--figure", type=Path, default=ROOT / "docs" / "style_walks.png")
    parser.add_argument(
        "--guidance-figure", type=Path, default=ROOT / "docs" / "style_guidance.png"
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--skip-protocol", action="store_true")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/styles.json")
    parser.add_argument("overrides", nargs="*", help="eval.py overrides for the protocol")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    register_resolvers()
    module, stored = load_stage(args.prior)
    module.eval()
    evaluators = {
        "action": load_classifier_evaluator(str(args.evaluator), "zeros"),
        "style": load_classifier_evaluator(str(args.style_evaluator), "zeros"),
    }
    result: dict[str, Any] = {"benchmark": "styles", "prior": str(args.prior)}
    if not args.skip_protocol:
        scales = [float(g) for g in args.guidance.split(",")]
        result["guidance"] = [protocol(args, args.prior, g) for g in scales]
        plot_guidance(result["guidance"], args.guidance_figure)
        if args.ablation is not None:
            result["ablation"] = protocol(args, args.ablation, 1.0)
    result["sequence"] = sequence_scores(args, module, stored, evaluators)
    rows, shown = per_style(args, module, stored)
    result["per_style"] = {"action": args.action, "styles": rows}
    draw(shown, args.styles.split(","), args.action, args.figure)
    result["figure"] = str(args.figure)
    result["machine"] = machine()
    print(json.dumps({k: v for k, v in result.items() if k != "guidance"}, indent=2)[:4000])
    write_result(result, args.out)


if __name__ == "__main__":
    main()
