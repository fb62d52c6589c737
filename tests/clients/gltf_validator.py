"""The Khronos glTF validator (the gltf-validator npm package, run by node) as a test
client: its JSON report of a glTF or GLB file.

The package is looked for in ``$POSEGPT_GLTF_VALIDATOR`` (its folder), else in
``.ci/node_modules/gltf-validator`` (where .ci/run installs it:
``npm install --prefix .ci gltf-validator``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = Path(__file__).with_name("gltf_validate.js")


def validator_dir() -> Path | None:
    """The gltf-validator package's folder, or None where it is not installed."""
    found = os.environ.get("POSEGPT_GLTF_VALIDATOR")
    folder = Path(found) if found else ROOT / ".ci" / "node_modules" / "gltf-validator"
    return folder if (folder / "package.json").is_file() else None


def missing_validator() -> str | None:
    """What to install for :func:`validate_gltf`, or None when it can run."""
    if shutil.which("node") is None:
        return "node (apt-get install nodejs)"
    if validator_dir() is None:
        return "the gltf-validator npm package (npm install --prefix .ci gltf-validator)"
    return None


def validate_gltf(path: str | Path, timeout: float = 60.0) -> dict:
    """The validator's report of ``path``: ``issues`` holds numErrors, numWarnings,
    numInfos, numHints and every message (none are cut)."""
    folder = validator_dir()
    if folder is None or shutil.which("node") is None:
        raise FileNotFoundError(missing_validator())
    done = subprocess.run(
        ["node", str(SCRIPT), str(folder), str(path)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if done.returncode != 0:
        raise RuntimeError(f"gltf-validator failed on {path}: {done.stderr[-2000:]}")
    return json.loads(done.stdout)
