"""The DP3 export: robot episodes -> the zarr store 3D Diffusion Policy's ``ReplayBuffer`` reads.

Layout written (zarr format 2, which DP3's pinned ``zarr==2.12`` reads; written with zarr 3)::

    <zarr_path>/
      .zattrs                      {"howtransfer": {"writer", "version", "content_key", "episodes", "left_out"}}
      data/point_cloud             float32 (N_total, P, 6)  xyz world [m] + rgb 0-255
      data/state                   float32 (N_total, S)
      data/action                  float32 (N_total, A)
      data/img                     uint8   (N_total, 84, 84, 3)   when the episodes carry images
      data/depth                   float32 (N_total, 84, 84)      [m], when the episodes carry depth
      meta/episode_ends            int64   (E,)  cumulative exclusive ends; episode_ends[-1] == N_total

Every ``data/*`` array is chunked by 100 steps along the first axis and compressed with
Blosc zstd level 3, byte shuffle (DP3's own generation scripts). An episode shorter than DP3's
default horizon (9 steps: n_obs_steps 2 + horizon 4 + padding) gives no training sample and is
left out with a warning naming it. The store is built in ``.tmp-<name>-new-…`` beside the target
and renamed into place (the same crash safety as the LeRobot export); a store we did not
write is never replaced (``export.not_our_dataset``).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numcodecs
import numpy as np
import zarr

from storage.lerobot_writer import (
    ACTIVE_TEMP_PATHS,
    ExportError,
    publish_dir,
    recover_and_clean,
    temp_path_beside,
)

log = logging.getLogger(__name__)

WRITER_NAME = "howtransfer.dp3_export"
WRITER_VERSION = 1
CHUNK_STEPS = 100
MIN_EPISODE_STEPS = 9  # DP3's default horizon: shorter episodes yield no sample
COMPRESSOR = numcodecs.Blosc(cname="zstd", clevel=3, shuffle=numcodecs.Blosc.SHUFFLE)


@dataclass(frozen=True)
class DP3Episode:
    """One episode of T steps for DP3.

    ``point_cloud`` (T, P, 6) float32: xyz in the world frame [m] then rgb 0-255 (P = 1024 by
    default, see ``howtransfer.export.pointcloud``); ``state`` (T, S) and ``action`` (T, A)
    float32; ``img`` (T, 84, 84, 3) uint8 RGB and ``depth`` (T, 84, 84) float32 [m], both
    optional (all episodes of a store carry them or none does); ``name`` identifies it in logs.
    """

    name: str
    point_cloud: np.ndarray
    state: np.ndarray
    action: np.ndarray
    img: np.ndarray | None = None
    depth: np.ndarray | None = None

    @property
    def num_steps(self) -> int:
        return int(np.shape(self.state)[0]) if np.ndim(self.state) else 0

    def arrays(self) -> dict[str, np.ndarray]:
        """The ``data/*`` arrays of this episode, converted to the store's dtypes."""
        out = {"point_cloud": np.asarray(self.point_cloud, np.float32),
               "state": np.asarray(self.state, np.float32), "action": np.asarray(self.action, np.float32)}
        if self.img is not None:
            out["img"] = np.asarray(self.img)
        if self.depth is not None:
            out["depth"] = np.asarray(self.depth, np.float32)
        return out


def _is_ours(path: Path) -> bool:
    try:
        attrs = json.loads((path / ".zattrs").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(attrs, dict) and isinstance(attrs.get("howtransfer"), dict) \
        and attrs["howtransfer"].get("writer") == WRITER_NAME


def existing_dp3_content_key(zarr_path: str | os.PathLike) -> str | None:
    """The content key of the DP3 store we wrote at ``zarr_path``; None when there is none."""
    path = Path(zarr_path)
    if not _is_ours(path):
        return None
    key = json.loads((path / ".zattrs").read_text(encoding="utf-8"))["howtransfer"].get("content_key")
    return key if isinstance(key, str) else None


def _check_replaceable(path: Path) -> None:
    if not path.exists() and not path.is_symlink():
        return
    if path.is_dir() and not path.is_symlink() and (not any(path.iterdir()) or _is_ours(path)):
        return
    raise ExportError("export.not_our_dataset", f"{path} exists and is not a DP3 store written by howtransfer; "
                      "nothing was deleted: remove it or choose another path", file=str(path))


class _Layout:
    """The per-step shapes and dtypes fixed by the first episode kept; later episodes must match."""

    def __init__(self, first: dict[str, np.ndarray]):
        self.keys = sorted(first)
        self.tail = {k: first[k].shape[1:] for k in self.keys}

    def check(self, ep: DP3Episode, arrays: dict[str, np.ndarray]) -> None:
        t = ep.num_steps
        problems = []
        if sorted(arrays) != self.keys:
            problems.append(f"arrays {sorted(arrays)} != {self.keys} of the first episode")
        for k, a in arrays.items():
            if a.shape[:1] != (t,):
                problems.append(f"{k}: {a.shape[0] if a.ndim else 0} steps, state has {t}")
            if k in self.tail and a.shape[1:] != self.tail[k]:
                problems.append(f"{k}: per-step shape {a.shape[1:]} != {self.tail[k]}")
            if a.dtype != np.float32 and k != "img":
                problems.append(f"{k}: dtype {a.dtype}")
            elif k != "img" and not np.isfinite(a).all():
                problems.append(f"{k}: not finite")
        if "img" in arrays and arrays["img"].dtype != np.uint8:
            problems.append(f"img: dtype {arrays['img'].dtype}, expected uint8")
        pc = arrays["point_cloud"]
        if pc.ndim != 3 or pc.shape[2] != 6:
            problems.append(f"point_cloud: shape {pc.shape}, expected (T, P, 6)")
        if problems:
            raise ExportError("export.bad_episode", f"DP3 episode {ep.name}: " + "; ".join(problems))


def write_dp3(zarr_path: str | os.PathLike, episodes: Iterable[DP3Episode], *,
              content_key: str | None = None) -> list[str]:
    """Write ``episodes`` as one DP3 zarr store at ``zarr_path``; returns the names left out (< 9 steps).

    Episodes are streamed (one in memory at a time). Raises ``export.no_episodes`` (nothing
    written) when none is kept, ``export.bad_episode`` when shapes disagree and
    ``export.not_our_dataset`` when ``zarr_path`` holds something we did not write.
    """
    path = Path(zarr_path).absolute()
    _check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recover_and_clean(path, _is_ours)
    tmp = temp_path_beside(path, "new")
    ACTIVE_TEMP_PATHS.add(tmp)
    left_out: list[str] = []
    try:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=2)
        data = root.create_group("data")
        layout: _Layout | None = None
        ends: list[int] = []
        for ep in episodes:
            if ep.num_steps < MIN_EPISODE_STEPS:
                log.warning("DP3 export: episode %s has %d steps (< %d, DP3's horizon): left out",
                            ep.name, ep.num_steps, MIN_EPISODE_STEPS)
                left_out.append(ep.name)
                continue
            arrays = ep.arrays()
            if layout is None:
                layout = _Layout(arrays)
                for k, a in arrays.items():
                    data.create_array(k, shape=(0, *a.shape[1:]), chunks=(CHUNK_STEPS, *a.shape[1:]),
                                      dtype=a.dtype, compressors=COMPRESSOR)
            layout.check(ep, arrays)
            for k, a in arrays.items():
                data[k].append(a, axis=0)
            ends.append((ends[-1] if ends else 0) + ep.num_steps)
        if not ends:
            raise ExportError("export.no_episodes", f"no DP3 episode of at least {MIN_EPISODE_STEPS} steps "
                              f"(left out: {left_out}); nothing was written", file=str(path))
        meta = root.create_group("meta")
        meta.create_array("episode_ends", shape=(len(ends),), chunks=(max(len(ends), 1),), dtype=np.int64,
                          compressors=None)[:] = np.asarray(ends, np.int64)
        root.attrs["howtransfer"] = {"writer": WRITER_NAME, "version": WRITER_VERSION, "content_key": content_key,
                                     "episodes": len(ends), "steps": ends[-1], "left_out": left_out}
        _check_replaceable(path)
        publish_dir(tmp, path)
    finally:
        ACTIVE_TEMP_PATHS.discard(tmp)
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return left_out
