"""The stage graph in execution order (DESIGN §2)."""

from __future__ import annotations

from howtransfer.errors import ConfigError
from tasks.base import Stage
from tasks.contact import CONTACT_STAGES
from tasks.grasp import GRASPS
from tasks.hands import HANDS_2D, WRIST_TRACK
from tasks.ingest import CALIBRATION, INGEST
from tasks.replay import REPLAY_STAGES
from tasks.traj import TRAJECTORY_STAGES

STAGES: tuple[Stage, ...] = (INGEST, CALIBRATION, HANDS_2D, WRIST_TRACK, *CONTACT_STAGES, GRASPS, *TRAJECTORY_STAGES,
                            *REPLAY_STAGES)
STAGE_BY_NAME = {s.name: s for s in STAGES}
SCHEMAS = {s.name: s.schema for s in STAGES}


def get_stage(name: str) -> Stage:
    if name not in STAGE_BY_NAME:
        raise ConfigError("config.unknown_stage", f"unknown stage {name!r}; stages: {', '.join(STAGE_BY_NAME)}")
    return STAGE_BY_NAME[name]


def stages_until(until: str | None) -> tuple[Stage, ...]:
    """The stages up to and including ``until`` (all when None)."""
    if until is None:
        return STAGES
    idx = STAGES.index(get_stage(until))
    return STAGES[: idx + 1]


def downstream_of(name: str) -> set[str]:
    """``name`` and every stage that (transitively) reads it."""
    out = {get_stage(name).name}
    for s in STAGES:
        if any(i in out for i in s.inputs):
            out.add(s.name)
    return out
