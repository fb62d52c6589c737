"""Wall time of the full evaluation protocol on CPU (20 repetitions of 1000 motions).

    python benchmarks/eval_protocol.py [--repetitions 20] [--num-samples 1000] [--frames 60]
                                       [--ckpt PRIOR_CKPT | --paper] [--threads 2] [--out FILE]

Runs ``eval.py`` in a fresh process on the synthetic data cut to ``--frames``-frame crops
(the HumanAct12 protocol's 60), with an evaluator of the published Action2Motion GRU's
size (the shared copy when ``../shared/data`` has it, else random weights in its format:
the time is the same). Without ``--ckpt`` it scores a motions file of real crops
(``motions=``): everything but generation. With ``--ckpt`` (a checkpoint of a stage that
generates, e.g. the prior) it runs ``ckpt=<it>``, generation included. ``--paper`` does
the same with a ``model=paper`` VQ and prior trained one step each on the synthetic data
here (untrained weights sample as fast as trained ones: lengths come from the real draws,
so the work is the same). Prints and writes JSON: the protocol process's wall time, and one repetition's parts measured in-process
(two real draws, evaluator features of three sets, the metrics).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from common import matmul_gflops, write_result

ROOT = Path(__file__).resolve().parents[1]
SHARED_GRU = ROOT.parent / "shared" / "data" / "action2motion" / "humanact12_gru.tar"


def _evaluator_file(tmp: Path) -> Path:
    if SHARED_GRU.is_file():
        return SHARED_GRU
    from posegpt.models.classifier import ActionClassifier

    path = tmp / "gru.tar"
    torch.save({"model": ActionClassifier(num_classes=12).state_dict(), "iteration": 0}, path)
    return path


def _parts(cache: Path, gru: Path, num: int, frames: int) -> dict[str, float]:
    """One repetition's pieces, timed in this process; also writes the motions file."""
    from posegpt.data.synthetic import SyntheticDataModule
    from posegpt.evaluation.motion_set import RealClips
    from posegpt.evaluation.protocol import ProtocolSettings, evaluate_features, score_set
    from posegpt.models.evaluator import load_a2m_evaluator

    datamodule = SyntheticDataModule(cache_dir=str(cache / "synthetic"), fps=20, seq_len=frames)
    start = time.perf_counter()
    datamodule.prepare_data()
    clips = RealClips(datamodule.dataset("train"), datamodule.fps)
    prepare_s = time.perf_counter() - start
    start = time.perf_counter()
    first, second = clips.draw(num, [0, 0]), clips.draw(num, [0, 1])
    draws_s = time.perf_counter() - start
    evaluator = load_a2m_evaluator(str(gru))
    settings = ProtocolSettings(num_samples=num)
    start = time.perf_counter()
    features = [
        evaluate_features(evaluator, s, settings.batch_size, True) for s in (first, second, first)
    ]
    features_s = time.perf_counter() - start
    start = time.perf_counter()
    for feats, logits in features[1:]:
        score_set(feats, logits, first.action, features[0][0], settings, 0)
    metrics_s = time.perf_counter() - start
    np.savez(
        cache / "motions.npz",
        joints=first.joints.numpy(),
        action=first.action.numpy(),
        length=first.length.numpy(),
        fps=20.0,
    )
    return {
        "data_preparation_s": round(prepare_s, 2),
        "two_real_draws_s": round(draws_s, 2),
        "evaluator_three_sets_s": round(features_s, 2),
        "metrics_two_rows_s": round(metrics_s, 3),
    }


def _train_one_step(tmp: Path, env: dict[str, str], stage: str, *extra: str) -> Path:
    """``train.py stage=<stage> model=paper`` for one step; its last checkpoint."""
    run_dir = tmp / f"paper_{stage}"
    overrides = [
        f"stage={stage}",
        "data=synthetic",
        "model=paper",
        "logger=none",
        "trainer=cpu",
        "trainer.max_steps=1",
        "trainer.limit_val_batches=1",
        "trainer.num_sanity_val_steps=0",
        "data.batch_size=8",
        "optimized_metric=null",  # one step ends before any validation
        f"hydra.run.dir={run_dir}",
        *extra,
    ]
    subprocess.run(
        [sys.executable, "train.py", *overrides],
        cwd=ROOT,
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return run_dir / "checkpoints" / "last.ckpt"


def _paper_prior(tmp: Path, env: dict[str, str]) -> Path:
    """A ``model=paper`` prior checkpoint (and its VQ) after one training step each."""
    vq = _train_one_step(tmp, env, "vq", "~callbacks.reconstruction_videos")
    return _train_one_step(
        tmp, env, "prior", f"vq_ckpt={vq}", "data.token_copies=1", "~callbacks.sample_videos"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repetitions", type=int, default=20)
    parser.add_argument("--num-samples", type=int, default=1000)
    parser.add_argument("--frames", type=int, default=60)
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--ckpt", type=Path, default=None)
    source.add_argument("--paper", action="store_true")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "eval_protocol.json"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    gflops_before = matmul_gflops()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        gru = _evaluator_file(tmp)
        parts = _parts(tmp, gru, args.num_samples, args.frames)
        env = {
            **os.environ,
            "WANDB_MODE": "disabled",
            "POSEGPT_CACHE_DIR": str(tmp),
            "OMP_NUM_THREADS": str(args.threads),
        }
        ckpt = _paper_prior(tmp, env) if args.paper else args.ckpt
        source = [f"ckpt={ckpt}"] if ckpt else [f"motions={tmp / 'motions.npz'}"]
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "eval.py",
                *source,
                "data=synthetic",
                f"data.seq_len={args.frames}",
                "split=train",
                "evaluator=a2m_humanact12",
                f"evaluator.ckpt={gru}",
                f"eval.repetitions={args.repetitions}",
                f"eval.num_samples={args.num_samples}",
                "device=cpu",
                "logger=none",
                f"out={tmp / 'out'}",
                f"hydra.run.dir={tmp / 'run'}",
            ],
            cwd=ROOT,
            env=env,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wall_s = time.perf_counter() - start
        metrics = json.loads((tmp / "out" / "metrics.json").read_text())
    result = {
        "benchmark": "eval_protocol",
        "machine": {
            "cpus": os.cpu_count(),
            "threads": args.threads,
            "platform": platform.platform(),
            "python": platform.python_version(),
            "torch": torch.__version__,
        },
        "source": (
            "model=paper prior (one training step)"
            if args.paper
            else "ckpt"
            if args.ckpt
            else "motions file (generation not included)"
        ),
        "repetitions": args.repetitions,
        "num_samples": args.num_samples,
        "frames": args.frames,
        "matmul_2048_gflops_per_s": {"before": gflops_before, "after": matmul_gflops()},
        "protocol_process_s": round(wall_s, 2),
        "per_repetition_s": round(wall_s / args.repetitions, 2),
        "one_repetition_in_process": parts,
        "fid": metrics["metrics"]["fid"],
        "real_fid": metrics["real"]["fid"],
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
