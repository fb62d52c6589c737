"""Blender as a test client: joint positions of BVH and glTF files as Blender imports them,
and Workbench renderings of a glTF's animation.

Blender runs in a subprocess (``blender -b``, its own Python, never imported here), one
process for a batch of files, so that a test module pays its start-up once. Works for any
BVH (any rig: the joints are the bones Blender makes of it) and any skinned glTF/GLB.
The executable is ``$POSEGPT_BLENDER`` or ``blender`` on PATH (Debian's apt package).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).with_name("blender_joints.py")
RENDER_SCRIPT = Path(__file__).with_name("blender_render.py")


def blender_executable() -> str | None:
    """The Blender to run, or None where there is none."""
    return os.environ.get("POSEGPT_BLENDER") or shutil.which("blender")


def missing_blender() -> str | None:
    """What to install for :func:`blender_joint_positions`, or None when it can run."""
    if blender_executable() is None:
        return "blender (apt-get install blender python3-numpy, or set POSEGPT_BLENDER)"
    return None


def blender_environment() -> dict[str, str]:
    """This process's environment without its Python's: Blender's embedded Python takes its
    prefix from the first python3 on PATH (a virtualenv's or pyenv's would hide the system
    numpy that Blender's glTF importer needs) and would read PYTHONPATH."""
    env = {
        k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "PYENV", "VIRTUAL_ENV"))
    }
    env["PATH"] = os.defpath
    return env


def run_blender(script: Path, *args: str, timeout: float = 120.0) -> str:
    """Run ``script`` in a headless Blender with ``args`` after ``--``; its output
    (RuntimeError with the output's end when the script fails)."""
    executable = blender_executable()
    if executable is None:
        raise FileNotFoundError(missing_blender())
    command = [executable, "-b", "--factory-startup", "--python-exit-code", "1"]
    command += ["--python", str(script), "--", *args]
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=timeout, env=blender_environment()
    )
    if done.returncode != 0:
        raise RuntimeError(f"blender failed ({done.returncode}):\n{done.stdout[-3000:]}")
    return done.stdout


@dataclass(frozen=True)
class Import:
    """One file to import: a BVH, or a glTF/GLB played at ``fps`` (its keyframes are in
    seconds; Blender's frames are at the scene's integral rate), its animation named
    ``animation`` (None: the one Blender makes active, the first)."""

    path: str | Path
    fps: float | None = None
    animation: str | None = None


def blender_joint_positions(
    imports: Sequence[Import], timeout: float = 120.0
) -> list[dict[str, np.ndarray]]:
    """Per file, {joint: (T, 3) world positions at each keyframe}, in the file's own axes
    and units (Blender's y-up to z-up turn undone), from one Blender process."""
    request = []
    for item in imports:
        gltf = Path(item.path).suffix.lower() in (".glb", ".gltf")
        if gltf and (item.fps is None or item.fps != int(item.fps)):
            raise ValueError(f"{item.path}: a glTF file needs an integral fps, got {item.fps}")
        request.append(
            {"path": str(Path(item.path).resolve()), "fps": item.fps, "animation": item.animation}
        )
    with tempfile.TemporaryDirectory() as tmp:
        asked, answer = Path(tmp) / "request.json", Path(tmp) / "answer.json"
        asked.write_text(json.dumps(request))
        run_blender(SCRIPT, str(asked), str(answer), timeout=timeout)
        result = json.loads(answer.read_text())
    return [
        {name: np.asarray(p, dtype=np.float64) for name, p in item["joints"].items()}
        for item in result
    ]


def blender_bvh_joint_positions(path: str | Path) -> dict[str, np.ndarray]:
    """{joint: (T, 3)} of a BVH file (any rig) as Blender imports it, in the file's units."""
    return blender_joint_positions([Import(path)])[0]


def blender_glb_joint_positions(
    path: str | Path, fps: float, animation: str | None = None
) -> dict[str, np.ndarray]:
    """{joint: (T, 3)} metres of a glTF/GLB's skeleton as Blender imports and plays it."""
    return blender_joint_positions([Import(path, fps, animation)])[0]


def blender_render_glb(
    path: str | Path,
    fps: float,
    frames: Sequence[int],
    out: str | Path,
    centre: Sequence[float],
    scale: float,
    elevation: float = 15.0,
    azimuth: float = -20.0,
    size: int = 320,
) -> list[Path]:
    """Render keyframes ``frames`` of a glTF/GLB's animation as Blender plays it (Workbench,
    an orthographic camera ``scale`` metres across aimed at ``centre``, y-up, from
    ``elevation`` and ``azimuth`` in our y-up frame: the defaults are the GIF renderings'
    view, whose matplotlib azimuth is this one negated) to ``out``/glb_frame_<i>.png."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    request = {
        "path": str(Path(path).resolve()),
        "fps": fps,
        "frames": [int(f) for f in frames],
        "out": str(out.resolve()),
        "centre": [float(x) for x in centre],
        "scale": scale,
        "elevation": elevation,
        "azimuth": azimuth,
        "size": size,
    }
    with tempfile.TemporaryDirectory() as tmp:
        asked = Path(tmp) / "request.json"
        asked.write_text(json.dumps(request))
        run_blender(RENDER_SCRIPT, str(asked), timeout=300)
    return [out / f"glb_frame_{f:03d}.png" for f in request["frames"]]
