"""Shared fixtures of the synthetic-corpus tests: one generated demo per task family.

Generation without rendering is about a second per demo; rendering tests use 160x120.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from howtransfer.synth import TASK_FAMILIES, SynthConfig, generate_demo  # noqa: E402

SEED = 7


@pytest.fixture(scope="session")
def family_demos():
    """{family: SyntheticDemo} at the default configuration (frames not rendered)."""
    return {f: generate_demo(SEED, i, f) for i, f in enumerate(TASK_FAMILIES)}


@pytest.fixture(scope="session")
def small_config() -> SynthConfig:
    """A 160x120 configuration for tests that render and encode."""
    return SynthConfig(image_size=(160, 120), duration_s=(4.0, 4.5))
