"""The package layers of pyproject.toml's import-linter contracts: no upward import and no
import cycle anywhere in src/posegpt (what `lint-imports` checks), and what importing the
training entry pulls in."""

from __future__ import annotations

import subprocess
import sys

from tests.conftest import ROOT

# `lint-imports` of this interpreter's environment
LINT_IMPORTS_CODE = "from importlinter.cli import lint_imports_command; lint_imports_command()"


def test_the_import_contracts_are_kept():
    result = subprocess.run(
        [sys.executable, "-c", LINT_IMPORTS_CODE, "--no-cache", "--no-logo"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]


def test_importing_the_training_entry_pulls_in_no_sweep_summary_or_rendering():
    code = (
        "import sys, posegpt.cli.train; "
        "print(' '.join(m for m in sys.modules if m.startswith('posegpt')))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    loaded = set(result.stdout.split())
    assert "posegpt.cli.train" in loaded
    unneeded = {m for m in loaded if m.startswith(("posegpt.viz", "posegpt.cli.pipeline"))}
    unneeded |= loaded & {"posegpt.sweeps.summary", "posegpt.sweeps.plot", "posegpt.stages.prior"}
    assert not unneeded
