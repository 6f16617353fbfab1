"""Config: paper defaults, --set overrides, unknown keys are errors."""

from __future__ import annotations

import pytest

from howtransfer.errors import ConfigError
from schemas.config import build_config, load_config, section_json


def test_defaults_and_override():
    assert build_config().ingest.min_views == 2
    assert build_config(overrides=["ingest.min_views=1"]).ingest.min_views == 1


@pytest.mark.parametrize("overrides, match", [
    (["nosuchstage.x=1"], "nosuchstage"),
    (["ingest.nosuchparam=1"], "nosuchparam"),
    (["ingest.min_views=zero"], "min_views"),
    (["ingest"], "expected stage.param=value"),
])
def test_bad_config_is_an_error_naming_the_key(overrides, match):
    with pytest.raises(ConfigError, match=match):
        build_config(overrides=overrides)


def test_config_file_yaml_and_toml(tmp_path):
    (tmp_path / "c.yaml").write_text("ingest:\n  min_views: 1\n")
    (tmp_path / "c.toml").write_text("[ingest]\nmin_views = 1\n")
    assert load_config(tmp_path / "c.yaml").ingest.min_views == 1
    assert load_config(tmp_path / "c.toml", ["ingest.min_views=2"]).ingest.min_views == 2
    assert section_json(load_config(tmp_path / "c.toml"), "ingest") == {"min_views": 1}
    (tmp_path / "bad.yaml").write_text("ingest: [1, 2\n")
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "bad.yaml")
    assert info.value.code == "config.malformed"


def test_config_command_prints_a_file_that_loads_back(tmp_path, capsys):
    from flows.cli import main

    assert main(["config", "--set", "wrist_track.motion_model=constant_acceleration"]) == 0
    (tmp_path / "c.yaml").write_text(capsys.readouterr().out)
    cfg = load_config(tmp_path / "c.yaml")
    assert cfg.wrist_track.motion_model == "constant_acceleration"
    assert cfg.wrist_track.process_noise == 1e-5 and cfg.wrist_track.measurement_noise == 1e-2  # paper App. A
