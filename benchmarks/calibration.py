"""One calibration per rig, measured on a BVH library (JSON).

    python benchmarks/calibration.py --root <folder of .bvh> [--rig bandai_namco] [--pairs 200]

Pools the rig's calibration over every file (as preparation does), calibrates each file
alone too, and reports per SMPL joint the spread of the per-clip constant rotations ``C``
around the pooled one (degrees: max, 95th percentile, mean). Then, for ``--pairs`` random
pairs of clips, inserts a frame of one into the other and retargets both, with the pooled
calibration and with each clip calibrated alone: the largest angle between that frame's
SMPL local rotations in the two (the same pose should map alike). Last, the fallback for a
twist no frame defines: per joint, how far each clip's fallback constant (the twist
closest to the parent's frame over the clip, the parent at its pooled constant) is from
the pooled one. Prints and writes JSON (benchmarks/results/calibration.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
from common import machine, write_result

from posegpt.body.rotations import axis_angle_to_matrix
from posegpt.data.bvh import read_bvh
from posegpt.data.retarget import CalibrationSums, Rig, retarget

ROOT = Path(__file__).resolve().parents[1]


def degrees(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle of the rotation between a and b (..., 3, 3), in degrees."""
    rel = np.einsum("...ji,...jk->...ik", a, b)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def local_rotations(poses: np.ndarray) -> np.ndarray:
    return axis_angle_to_matrix(torch.from_numpy(poses).double().view(-1, 24, 3)).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--root", type=Path, required=True)
    parser.add_argument("--rig", default="bandai_namco")
    parser.add_argument("--pairs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "calibration.json"
    )
    args = parser.parse_args()
    rig = Rig.from_file(ROOT / "conf" / "data" / "rig" / f"{args.rig}.yaml")
    files = sorted(args.root.rglob("*.bvh"))

    start = time.perf_counter()
    sums = CalibrationSums(rig)
    for path in files:
        sums.add(read_bvh(path))
    pooled = sums.calibration(str(args.root))
    pool_s = time.perf_counter() - start

    clips = []
    for path in files:
        clip = CalibrationSums(rig)
        clip.add(read_bvh(path))
        clips.append(clip)
    alone = [clip.calibration(str(path)) for clip, path in zip(clips, files, strict=True)]
    spread = {}
    for name, joint in pooled.joints.items():
        d = np.array([degrees(c.joints[name].rotation, joint.rotation) for c in alone])
        fallbacks = sum("closest" in c.joints[name].source for c in alone)
        spread[name] = {
            "max": round(float(d.max()), 2),
            "p95": round(float(np.percentile(d, 95)), 2),
            "mean": round(float(d.mean()), 2),
            "clips_without_twist": fallbacks,
            "pooled": joint.source,
        }

    fallback = {}
    for name, parent in sums.frame_parents.items():
        if parent is None or sums.joints[name].bone is None:
            continue
        d = np.array(
            [
                degrees(c.parent_twist(name, pooled.constants[parent]), pooled.constants[name])
                for c in clips
            ]
        )
        fallback[name] = {"max": round(float(d.max()), 1), "mean": round(float(d.mean()), 1)}

    rng = np.random.default_rng(args.seed)
    same_pose = {"pooled": 0.0, "per_clip": 0.0}
    for _ in range(args.pairs):
        a, b = rng.choice(len(files), size=2, replace=False)
        source, host = read_bvh(files[a]), read_bvh(files[b])
        frame, at = int(rng.integers(source.num_frames)), int(rng.integers(host.num_frames))
        values = np.concatenate(
            [host.values[:at], source.values[frame : frame + 1], host.values[at:]]
        )
        mixed = dataclasses.replace(host, values=values)
        for key, calibration in (("pooled", pooled), ("per_clip", None)):
            ours = local_rotations(retarget(source, rig, calibration)[0])[frame]
            theirs = local_rotations(retarget(mixed, rig, calibration)[0])[at]
            same_pose[key] = max(same_pose[key], float(degrees(ours, theirs).max()))

    result = {
        "root": str(args.root),
        "rig": args.rig,
        "files": len(files),
        "frames": sums.frames,
        "pool_s": round(pool_s, 1),
        "spread_of_per_clip_C_deg": spread,
        "same_pose_max_deg": {k: round(v, 4) for k, v in same_pose.items()},
        "fallback_twist_off_deg": fallback,
        "pairs": args.pairs,
        **machine(),
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
