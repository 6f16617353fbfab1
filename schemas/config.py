"""The pipeline configuration: one pydantic section per stage, paper defaults, unknown keys rejected.

Method parameters are defined once, beside the method (``howtransfer/<area>/config.py``);
this module assembles them. A config file is YAML or TOML with one table per stage::

    wrist_track:
      process_noise: 1.0e-5
    contacts:
      method: threshold

``--set stage.param=value`` overrides one value (the value is parsed as YAML: ``true``,
``0.5``, ``[1, 2]``).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from howtransfer.contact.config import (
    ContactsConfig,
    EvidenceConfig,
    HandCuesConfig,
    ObjectCapsuleConfig,
    ObjectProposalsConfig,
    SceneGeometryConfig,
)
from howtransfer.errors import ConfigError
from howtransfer.grasp.config import GraspsConfig
from howtransfer.hands.config import Hands2DConfig, WristTrackConfig
from howtransfer.replay.config import ReplayConfig
from howtransfer.traj.config import EpisodesConfig, TrajectoriesConfig


class IngestConfig(BaseModel):
    """Corpus reading (CORPUS_FORMAT.md)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min_views: int = Field(2, ge=1)  # CORPUS_FORMAT: exactly two views is the normal case


class PipelineConfig(BaseModel):
    """All stage sections. A stage's artifact key hashes only its own section."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    ingest: IngestConfig = IngestConfig()
    hands_2d: Hands2DConfig = Hands2DConfig()
    wrist_track: WristTrackConfig = WristTrackConfig()
    hand_cues: HandCuesConfig = HandCuesConfig()
    object_proposals: ObjectProposalsConfig = ObjectProposalsConfig()
    object_capsule: ObjectCapsuleConfig = ObjectCapsuleConfig()
    scene_geometry: SceneGeometryConfig = SceneGeometryConfig()
    evidence: EvidenceConfig = EvidenceConfig()
    contacts: ContactsConfig = ContactsConfig()
    grasps: GraspsConfig = GraspsConfig()
    trajectories: TrajectoriesConfig = TrajectoriesConfig()
    episodes: EpisodesConfig = EpisodesConfig()
    replay: ReplayConfig = ReplayConfig()


def _set_path(tree: dict, dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError("config.bad_override", f"--set {dotted!r}: expected stage.param=value")
    node = tree
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError("config.bad_override", f"--set {dotted!r}: {p!r} is not a section")
    node[parts[-1]] = value


def parse_overrides(overrides: list[str]) -> dict:
    tree: dict = {}
    for item in overrides:
        if "=" not in item:
            raise ConfigError("config.bad_override", f"--set {item!r}: expected stage.param=value")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError as exc:
            raise ConfigError("config.bad_override", f"--set {item!r}: {exc}") from exc
        _set_path(tree, key.strip(), value)
    return tree


def merge_config(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = merge_config(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_config_file(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError("config.unreadable", f"cannot read config file: {exc}", file=str(path)) from exc
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else yaml.safe_load(text)
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as exc:
        raise ConfigError("config.malformed", f"cannot parse config: {exc}", file=str(path)) from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("config.malformed", "the config must be a mapping of stage sections", file=str(path))
    return data


def build_config(data: dict | None = None, overrides: list[str] | None = None, *, file: str | None = None
                 ) -> PipelineConfig:
    """Validate a config mapping plus ``--set`` overrides; every problem is listed in one error."""
    merged = merge_config(data or {}, parse_overrides(overrides or []))
    try:
        return PipelineConfig.model_validate(merged)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise ConfigError("config.invalid", problems, file=file) from exc


def load_config(path: Path | None = None, overrides: list[str] | None = None) -> PipelineConfig:
    data = read_config_file(path) if path else {}
    return build_config(data, overrides, file=str(path) if path else None)


def section_json(config: PipelineConfig, section: str | None) -> Any:
    """The JSON form of one section (what its stage's key hashes)."""
    if section is None:
        return None
    return getattr(config, section).model_dump(mode="json")
