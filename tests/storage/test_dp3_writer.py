"""write_dp3: read back as DP3's ReplayBuffer does; short episodes left out; atomic and refusing."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import zarr

from storage.dp3_writer import CHUNK_STEPS, DP3Episode, existing_dp3_content_key, write_dp3
from storage.lerobot_writer import ExportError

P, S, A = 1024, 8, 7


def episode(name: str, t: int, seed: int, images: bool = True) -> DP3Episode:
    rng = np.random.default_rng(seed)
    pc = np.concatenate([rng.uniform(-0.5, 0.5, (t, P, 3)), rng.integers(0, 256, (t, P, 3))], -1)
    return DP3Episode(name=name, point_cloud=pc.astype(np.float32),
                      state=rng.normal(size=(t, S)).astype(np.float32),
                      action=rng.normal(size=(t, A)),  # float64: converted
                      img=rng.integers(0, 256, (t, 84, 84, 3), dtype=np.uint8) if images else None,
                      depth=rng.uniform(0.3, 1.5, (t, 84, 84)).astype(np.float32) if images else None)


def test_round_trip_as_dp3_reads_it(tmp_path, caplog):
    eps = [episode("demo_a/0", 130, 0), episode("demo_a/1", 5, 1), episode("demo_b/0", 90, 2)]
    path = tmp_path / "dp3.zarr"
    with caplog.at_level(logging.WARNING, logger="storage.dp3_writer"):
        left_out = write_dp3(path, iter(eps), content_key="ck")
    assert left_out == ["demo_a/1"] and "demo_a/1" in caplog.text
    root = zarr.open(str(path), mode="r")  # DP3: zarr.open(path, 'r') (zarr 2's positional mode)
    ends = root["meta"]["episode_ends"][:]
    assert ends.dtype == np.int64 and ends.tolist() == [130, 220]
    assert sorted(root["data"].array_keys()) == ["action", "depth", "img", "point_cloud", "state"]
    kept = [eps[0], eps[2]]
    expect = {"point_cloud": (np.float32, (P, 6)), "state": (np.float32, (S,)), "action": (np.float32, (A,)),
              "img": (np.uint8, (84, 84, 3)), "depth": (np.float32, (84, 84))}
    for key, (dtype, tail) in expect.items():
        arr = root["data"][key]
        assert arr.shape == (ends[-1], *tail) and arr.dtype == dtype, key
        assert arr.chunks == (CHUNK_STEPS, *tail), key
        np.testing.assert_array_equal(arr[:], np.concatenate([e.arrays()[key] for e in kept]))
        meta = json.loads((path / "data" / key / ".zarray").read_text())  # what zarr 2.12 parses
        assert meta["zarr_format"] == 2
        assert meta["compressor"] == {"id": "blosc", "cname": "zstd", "clevel": 3, "shuffle": 1, "blocksize": 0}
    assert existing_dp3_content_key(path) == "ck"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dp3.zarr"]


def test_replace_refuse_and_no_episode(tmp_path):
    path = tmp_path / "dp3.zarr"
    write_dp3(path, [episode("a", 20, 0, images=False)], content_key="one")
    assert "img" not in zarr.open(str(path), mode="r")["data"]
    write_dp3(path, [episode("a", 20, 0, images=False), episode("b", 12, 1, images=False)], content_key="two")
    assert zarr.open(str(path), mode="r")["meta"]["episode_ends"][:].tolist() == [20, 32]
    assert existing_dp3_content_key(path) == "two"
    # nothing kept: refused, the previous store stays
    with pytest.raises(ExportError) as exc:
        write_dp3(path, [episode("short", 8, 0)], content_key="three")
    assert exc.value.code == "export.no_episodes" and existing_dp3_content_key(path) == "two"
    # a failure half-way (shapes disagree) leaves the previous store and no temp folder
    with pytest.raises(ExportError) as exc:
        write_dp3(path, [episode("a", 20, 0), episode("b", 20, 1, images=False)])
    assert exc.value.code == "export.bad_episode" and "DP3 episode b" in str(exc.value)
    assert existing_dp3_content_key(path) == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dp3.zarr"]
    foreign = tmp_path / "other.zarr"
    foreign.mkdir()
    (foreign / "x").write_text("keep")
    with pytest.raises(ExportError) as exc:
        write_dp3(foreign, [episode("a", 20, 0)])
    assert exc.value.code == "export.not_our_dataset" and (foreign / "x").read_text() == "keep"
