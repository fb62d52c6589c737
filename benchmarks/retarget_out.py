"""Retargeting out (posegpt.export.rig_bvh): BVH -> SMPL -> the same rig's BVH (JSON).

    python benchmarks/retarget_out.py [--bandai <folder of Bandai-Namco .bvh>]
        [--ckpt <prior ckpt trained on data=bandai_namco> --num-samples 10]

Round trip: every clip of ``--bandai`` (default: the 30 shared clips, the rig's calibration
pooled over them, as preparing a library does) and the CMU-style fixture rig
(tests/fixtures/cmu.py, calibrated on itself) go to SMPL and back onto their rig, each
clip its own reference (and for Bandai also every clip onto the first clip's skeleton,
the library's one rig); from the written files, re-read: every mapped joint's world
position error (cm: max and mean over all joints and frames) and every mapped bone's
direction error (degrees: max).

With ``--ckpt``: ``sample.py format=bvh rig=bandai_namco`` (its library's calibration, the
first clip of its library as the reference), one motion per action in turn; every rig
BVH is re-read with our reader and its forward kinematics, and compared with the SMPL
motion: knee and elbow flexion (the angle between the upper and the lower bone; degrees:
max and mean absolute difference over all frames) and the lowest toe height (cm: the
rig's toe joints, and SMPL's foot joints for comparison); and where Blender is installed
(tests/clients/blender.py), the same flexion figures from the joints Blender plays the
files to, and the lowest toe per frame over the floor. Prints and writes JSON
(benchmarks/results/retarget_out.json).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from common import machine, write_result

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # tests.fixtures: the CMU-style rig

from tests.clients.blender import Import, blender_joint_positions, missing_blender  # noqa: E402
from tests.fixtures.cmu import write_cmu_bvh  # noqa: E402

from posegpt.body import axis_angle_to_matrix, smpl_skeleton  # noqa: E402
from posegpt.data.bvh import BvhMotion, read_bvh  # noqa: E402
from posegpt.data.calibration import RigCalibration  # noqa: E402
from posegpt.data.retarget import CalibrationSums, Rig, calibrate, retarget  # noqa: E402
from posegpt.export.rig_bvh import RigTarget, mapped_agreement  # noqa: E402
from posegpt.export.rig_choice import rig_keys  # noqa: E402

SHARED_BANDAI = ROOT.parent / "shared" / "data" / "bandai_namco_2" / "data"
# (upper joint, hinge, lower joint) per hinge, as SMPL joints
HINGES = {
    f"{side}_{hinge}": tuple(f"{side}_{j}" for j in joints)
    for side in ("left", "right")
    for hinge, joints in (
        ("knee", ("hip", "knee", "ankle")),
        ("elbow", ("shoulder", "elbow", "wrist")),
    )
}


def round_trip(
    clips: list[tuple[BvhMotion, RigCalibration]],
    rig: Rig,
    folder: Path,
    reference: BvhMotion | None = None,
) -> dict:
    """Position (cm) and bone direction (degrees) errors of BVH -> SMPL -> BVH, each clip
    with its calibration, onto ``reference``'s skeleton (None: the clip's own)."""
    positions, bones = [], []
    for k, (clip, calibration) in enumerate(clips):
        poses, trans = retarget(clip, rig, calibration)
        rotmat = axis_angle_to_matrix(torch.from_numpy(poses).double().view(-1, 24, 3))
        target = RigTarget(rig, clip if reference is None else reference, calibration)
        path = target.write(folder / f"{k}.bvh", rotmat, torch.from_numpy(trans), clip.fps)
        error, angle = mapped_agreement(clip, read_bvh(path), rig)
        positions.append(error.reshape(-1))
        bones.append(angle.reshape(-1))
    positions, bones = np.concatenate(positions) * 100, np.concatenate(bones)
    return {
        "clips": len(clips),
        "frames": sum(c.num_frames for c, _ in clips),
        "position_cm_max": float(positions.max()),
        "position_cm_mean": float(positions.mean()),
        "bone_degrees_max": float(bones.max()),
    }


def flexion(upper: np.ndarray, hinge: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """Degrees between the bones upper -> hinge and hinge -> lower (0: straight)."""
    a, b = hinge - upper, lower - hinge
    cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def sampled_on_rig(ckpt: Path, num_samples: int, folder: Path) -> dict:
    """sample.py onto the Bandai rig, and how its BVH files agree with the SMPL motion."""
    from posegpt.cli.sample import sample
    from posegpt.utils.compose import compose_config

    overrides = [
        f"ckpt={ckpt}",
        f"num_samples={num_samples}",
        "render=none",
        "format=bvh",
        "rig=bandai_namco",
        f"out={folder}",
    ]
    start = time.perf_counter()
    samples = np.load(sample(compose_config("sample", overrides)))
    seconds = time.perf_counter() - start
    rig = Rig.from_config(rig_keys("bandai_namco"))
    index = {n: j for j, n in enumerate(smpl_skeleton().joint_names)}
    differences = {name: [] for name in HINGES}
    toes, feet = [], []
    for path in sorted(folder.glob("*.bandai_namco.bvh")):
        k = int(path.name.split("_")[1])
        motion = read_bvh(path)
        smpl = samples["joints"][k, : motion.num_frames].astype(np.float64)
        names = {s: rig.joints[s] for hinge in HINGES.values() for s in hinge}
        names.update(left_foot=rig.joints["left_foot"], right_foot=rig.joints["right_foot"])
        world = motion.world_transforms([motion.index(b) for b in names.values()])[1]
        world = dict(zip(names, world.transpose(1, 0, 2) @ rig.frame.T * rig.unit_m, strict=True))
        for hinge, joints in HINGES.items():
            ours = flexion(*(smpl[:, index[j]] for j in joints))
            theirs = flexion(*(world[j] for j in joints))
            differences[hinge].append(np.abs(ours - theirs))
        toes.append(min(world[f"{s}_foot"][:, 1].min() for s in ("left", "right")))
        feet.append(smpl[:, [index["left_foot"], index["right_foot"]], 1].min())
    flex = {}
    for hinge, diffs in differences.items():
        diffs = np.concatenate(diffs)
        flex[f"{hinge}_degrees_max"] = float(diffs.max())
        flex[f"{hinge}_degrees_mean"] = float(diffs.mean())
    return {
        "ckpt": str(ckpt),
        "samples": len(toes),
        "frames": int(samples["length"].sum()),
        "seconds": round(seconds, 1),
        "flexion_difference": flex,
        "lowest_toe_cm": {
            "rig_min": float(min(toes) * 100),
            "rig_mean_of_samples": float(np.mean(toes) * 100),
            "smpl_foot_min": float(min(feet) * 100),
        },
        "blender": played_by_blender(sorted(folder.glob("*.bandai_namco.bvh")), samples, rig),
    }


def played_by_blender(paths: list[Path], samples: dict, rig: Rig) -> dict | str:
    """The rig's BVH files as Blender imports them (one headless process): their knee and
    elbow flexion against the SMPL motion's, and how high the lowest toe is per frame over
    the floor the rig's files stand on (its lowest toe in the sampled files, which the
    writer sets to the reference clip's)."""
    missing = missing_blender()
    if missing is not None:
        return f"skipped: no Blender ({missing})"
    played = blender_joint_positions([Import(p) for p in paths], timeout=600)
    index = {n: j for j, n in enumerate(smpl_skeleton().joint_names)}
    differences = {name: [] for name in HINGES}
    lowest = []
    for path, joints in zip(paths, played, strict=True):
        k = int(path.name.split("_")[1])
        world = {s: joints[b] @ rig.frame.T * rig.unit_m for s, b in rig.joints.items()}
        smpl = samples["joints"][k, : len(world["pelvis"])].astype(np.float64)
        for hinge, names in HINGES.items():
            ours = flexion(*(smpl[:, index[j]] for j in names))
            theirs = flexion(*(world[j] for j in names))
            differences[hinge].append(np.abs(ours - theirs))
        lowest.append(np.minimum(world["left_foot"][:, 1], world["right_foot"][:, 1]))
    lowest = np.concatenate(lowest)
    above = (lowest - lowest.min()) * 100
    return {
        "files": len(paths),
        "frames": int(lowest.size),
        "flexion_difference_degrees_max": {
            hinge: float(np.concatenate(d).max()) for hinge, d in differences.items()
        },
        "lowest_toe_cm": float(lowest.min() * 100),
        "lowest_toe_above_floor_cm": {
            "p50": float(np.percentile(above, 50)),
            "p90": float(np.percentile(above, 90)),
            "max": float(above.max()),
            "frames_within_2_cm": float((above <= 2.0).mean()),
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--bandai", type=Path, default=SHARED_BANDAI)
    parser.add_argument("--ckpt", type=Path, default=None)
    parser.add_argument("--num-samples", type=int, default=10)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "retarget_out.json"
    )
    args = parser.parse_args()
    result: dict = {"machine": machine()}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        files = sorted(args.bandai.glob("*.bvh")) if args.bandai.is_dir() else []
        if files:
            rig = Rig.from_config(rig_keys("bandai_namco"))
            clips = [read_bvh(p) for p in files]
            sums = CalibrationSums(rig)
            for clip in clips:
                sums.add(clip)
            library = sums.calibration(str(args.bandai))
            pairs = [(c, library) for c in clips]
            result["bandai_round_trip"] = round_trip(pairs, rig, tmp)
            # one skeleton for the library (its floor height from the first clip)
            result["bandai_round_trip_onto_the_first_clip"] = round_trip(pairs, rig, tmp, clips[0])
        else:
            result["bandai_round_trip"] = f"skipped: no .bvh files in {args.bandai}"
        rig = Rig.from_config(rig_keys("cmu"))
        cmu = [read_bvh(write_cmu_bvh(tmp / f"cmu_{seed}.bvh", 240, seed)) for seed in range(3)]
        result["cmu_round_trip"] = round_trip([(c, calibrate(c, rig)) for c in cmu], rig, tmp)
        if args.ckpt is not None:
            out = tmp / "samples"
            result["sampled_on_bandai_rig"] = sampled_on_rig(args.ckpt, args.num_samples, out)
    write_result(result, args.out)


if __name__ == "__main__":
    main()
