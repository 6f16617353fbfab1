"""Session-wide fixtures: the ../shared data (skipped with a reason when absent), Prefect harness."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"

for _k, _v in {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PREFECT_LOGGING_LEVEL": "WARNING",
               "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "90", "MUJOCO_GL": "osmesa",
               "PYOPENGL_PLATFORM": "osmesa"}.items():
    os.environ.setdefault(_k, _v)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data/real`` — real recordings; tests skip visibly when a clone has none."""
    real = SHARED / "data" / "real"
    if not real.is_dir():
        pytest.skip(f"real recordings not available: {real} is absent (only CI and dev machines have ../shared)")
    return real


@pytest.fixture(scope="session")
def prefect_harness():
    """One temporary Prefect server for every test that runs a flow (~15 s, once)."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=240):
        yield


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO
