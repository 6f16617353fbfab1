"""Run ``howtransfer`` as a user does, a subprocess from the repository, for the CLI tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def howtransfer(*args, env=None, timeout=600) -> subprocess.CompletedProcess:
    """``python -m flows.cli ARGS`` (what the console script runs), text output captured."""
    full = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run([sys.executable, "-m", "flows.cli", *map(str, args)], cwd=REPO, env=full,
                          capture_output=True, text=True, timeout=timeout)


def harness_env() -> dict[str, str]:
    """The session's Prefect server (the prefect_harness fixture), so a subprocess need not start its own."""
    from prefect.settings import get_current_settings

    return {"PREFECT_API_URL": str(get_current_settings().api.url)}
