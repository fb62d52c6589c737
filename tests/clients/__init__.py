"""Real clients of our files (a browser, Blender, the Khronos glTF validator), run in
subprocesses by the tests; each test skips where its client is absent, unless CI requires
it (.ci/run sets POSEGPT_REQUIRE_<CLIENT>=1 and installs them), where that fails."""

from __future__ import annotations

import os

import pytest


def require_client(missing: str | None, variable: str) -> None:
    """Skip the calling test when ``missing`` names an absent client (what to install),
    or fail it when the environment variable ``variable`` is 1."""
    if missing is None:
        return
    if os.environ.get(variable) == "1":
        pytest.fail(f"{variable}=1 but {missing} is not installed")
    pytest.skip(f"{missing} is not installed")
