"""The LeRobot v3.0 export: robot episodes -> a dataset lerobot 0.4.4 loads and trains on.

Layout written (lerobot's own, plus two howtransfer files in ``meta/``)::

    <dataset_dir>/
      data/chunk-000/file-000.parquet                 frames: observation.state, action, extra state, indices
      videos/observation.images.<view>/chunk-000/file-000.mp4   one stream per view
      meta/info.json  stats.json  tasks.parquet  episodes/chunk-000/file-000.parquet
      meta/howtransfer_export.json                     marker: writer, content key, counts (ours, not lerobot's)
      meta/howtransfer_lineage.parquet                 episode_index + the caller's lineage keys, one row per episode

Everything goes through ``LeRobotDataset.create / add_frame / save_episode / finalize``. The
dataset is built in ``<parent>/.tmp-<name>-new-<pid>-<hex8>`` beside ``dataset_dir`` and published
only after ``finalize``: the old dataset is renamed aside, the new one renamed in, the old one
deleted. A killed export therefore leaves the previous dataset at ``dataset_dir`` (or, killed
between the two renames, aside, where the next export puts it back) and a temp folder that the
next export removes. A folder at ``dataset_dir`` that we did not write is never touched
(``export.not_our_dataset``).

Three lerobot 0.4.4 facts shape this module (measured, see ``bench/export_bench.py``):

- Its image statistics have std 0: the running stats square uint8 pixels in uint8 (overflow),
  so ``meta/stats.json`` would normalise images by ~1e-8 for anyone training with
  ``--dataset.use_imagenet_stats=false``. We compute the per-channel std of the same frames in
  float64 and rewrite it in ``meta/stats.json`` (the per-episode stats in ``meta/episodes`` keep
  lerobot's value).
- Its streaming encoder drops frames when its queue is full; we pass an unbounded queue
  (``encoder_queue_maxsize=0``) and check every video's duration against its episode length.
- Its per-frame image statistics, not the encoder, set the export speed: every pixel of every
  frame goes through a 5000-bin histogram (8.5 ms CPU per 256x192 frame; SVT-AV1 encodes one in
  ~2.7 ms). lerobot subsamples only images of 300 px and more (to ~150 px); with
  ``VideoEncoding.subsample_stats`` (default) images between 150 and 300 px are subsampled by 2
  as well, during our export only (3.2 ms per frame; on the bench images mean and quantiles
  move by < 4e-3 of the range, about one grey level, min and max by two).
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import threading
import uuid
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from howtransfer.errors import HowTransferError
from storage.runs import pid_alive

log = logging.getLogger(__name__)

MARKER_PATH = "meta/howtransfer_export.json"
LINEAGE_PATH = "meta/howtransfer_lineage.parquet"
STATS_PATH = "meta/stats.json"
WRITER_NAME = "howtransfer.lerobot_export"
MARKER_VERSION = 1
STATE_KEY = "observation.state"
ACTION_KEY = "action"
IMAGE_KEY = "observation.images.{view}"
TMP_PREFIX = ".tmp-"
VIEW_RE = re.compile(r"[A-Za-z0-9_-]+")
MIN_EPISODE_FRAMES = 2  # lerobot's stats need two frames per episode
STATS_SAMPLE_FRAMES = 100  # frames per episode and view for the image std (lerobot samples >= 100)


class ExportError(HowTransferError):
    """A dataset export cannot be written or would overwrite something (``export.*``)."""

    default_code = "export.invalid"


@dataclass(frozen=True)
class VideoEncoding:
    """How lerobot encodes the image streams (options of ``LeRobotDataset.create``).

    ``vcodec``: ``h264`` (libx264, its default preset; ours: at lerobot's fixed GOP 2 and CRF 30
    it gave the same PSNR as SVT-AV1 with 2/3 of the bytes and the same CPU per frame in
    ``bench/export_bench.py``; both decode in < 0.5 ms per frame), ``libsvtav1`` (lerobot's
    default; preset 12, which SVT-AV1 3.0 maps to 10) or ``hevc``.
    ``streaming``: frames go straight to one encoder thread per view instead of PNG files that
    are encoded at ``save_episode`` (lerobot's ``streaming_encoding``).
    ``encoder_threads``: threads per encoder; None lets the codec decide.
    ``subsample_stats``: lerobot's image statistics read every 2nd row and column of images
    whose longer side is 150-299 px (lerobot itself does so from 300 px on); 1.6x faster export.
    """

    vcodec: str = "h264"
    streaming: bool = True
    encoder_threads: int | None = None
    subsample_stats: bool = True


@dataclass(frozen=True)
class EpisodeFrames:
    """One robot episode of T frames, as the export writes it.

    ``state`` (T, S) and ``action`` (T, A) float32 (other float dtypes are converted);
    ``images`` {view: (T, H, W, 3) uint8 RGB}; ``extra_state`` {feature name: (T, D) float32};
    ``task`` the language instruction; ``lineage`` {key: str | int | float | bool | None |
    JSON-able dict/list} — one row of ``meta/howtransfer_lineage.parquet``.
    """

    state: np.ndarray
    action: np.ndarray
    images: Mapping[str, np.ndarray]
    task: str
    lineage: Mapping[str, Any] | None = None
    extra_state: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "state", _as_float32(self.state))
        object.__setattr__(self, "action", _as_float32(self.action))
        object.__setattr__(self, "extra_state", {k: _as_float32(v) for k, v in self.extra_state.items()})
        object.__setattr__(self, "images", dict(self.images))

    @property
    def num_frames(self) -> int:
        return int(self.state.shape[0]) if self.state.ndim >= 1 else 0


def _as_float32(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return a.astype(np.float32, copy=False) if np.issubdtype(a.dtype, np.floating) else a


# -- lerobot's image statistics on fewer pixels ------------------------------------------------
_STATS_PATCH_LOCK = threading.Lock()
_STATS_PATCH_DEPTH = 0


@contextmanager
def subsampled_image_stats(enabled: bool):
    """While active, lerobot's ``auto_downsample_height_width`` also halves 150-299 px images.

    lerobot looks the function up at call time (``sample_images``) and at each encoder thread's
    start, so replacing the module attribute reaches both encoding paths. Re-entrant.
    """
    global _STATS_PATCH_DEPTH
    if not enabled:
        yield
        return
    from lerobot.datasets import compute_stats

    with _STATS_PATCH_LOCK:
        if _STATS_PATCH_DEPTH == 0:
            original = compute_stats.auto_downsample_height_width

            def downsample(img, target_size=150, max_size_threshold=300):
                if target_size < max(img.shape[1:]) < max_size_threshold:
                    return img[:, ::2, ::2]
                return original(img, target_size, max_size_threshold)

            downsample.original = original
            compute_stats.auto_downsample_height_width = downsample
        _STATS_PATCH_DEPTH += 1
    try:
        yield
    finally:
        with _STATS_PATCH_LOCK:
            _STATS_PATCH_DEPTH -= 1
            if _STATS_PATCH_DEPTH == 0:
                compute_stats.auto_downsample_height_width = compute_stats.auto_downsample_height_width.original


# -- the marker: what makes a folder "ours" ----------------------------------------------------
def _read_marker(dataset_dir: Path) -> dict | None:
    try:
        marker = json.loads((dataset_dir / MARKER_PATH).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(marker, dict) or marker.get("writer") != WRITER_NAME:
        return None
    if not isinstance(marker.get("content_key"), str) or not (dataset_dir / "meta" / "info.json").is_file():
        return None
    return marker


def existing_content_key(dataset_dir: str | os.PathLike) -> str | None:
    """The content key of the dataset we exported at ``dataset_dir``; None when there is none."""
    marker = _read_marker(Path(dataset_dir))
    return marker["content_key"] if marker else None


def _check_replaceable(dataset_dir: Path) -> None:
    """Raise ``export.not_our_dataset`` unless ``dataset_dir`` is absent, empty or ours."""
    if not dataset_dir.exists() and not dataset_dir.is_symlink():
        return
    if dataset_dir.is_dir() and not dataset_dir.is_symlink():
        if not any(dataset_dir.iterdir()) or _read_marker(dataset_dir) is not None:
            return
    raise ExportError("export.not_our_dataset",
                      f"{dataset_dir} exists and is not a dataset written by howtransfer (no {MARKER_PATH}); "
                      "nothing was deleted: remove it or choose another output folder", file=str(dataset_dir))


# -- temp folders beside the target ------------------------------------------------------------
# (shared with storage/dp3_writer.py: the same temp-folder naming, recovery and publishing)
def temp_path_beside(dataset_dir: Path, role: str) -> Path:
    """``<parent>/.tmp-<name>-<role>-<pid>-<hex8>``: role ``new`` (being built) or ``old`` (moved aside)."""
    return dataset_dir.parent / f"{TMP_PREFIX}{dataset_dir.name}-{role}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


ACTIVE_TEMP_PATHS: set[Path] = set()  # temp folders of exports running in this process


def recover_and_clean(dataset_dir: Path, is_ours: Callable[[Path], bool] | None = None) -> None:
    """Undo what a killed export left beside ``dataset_dir``.

    A previous dataset renamed aside (``.tmp-<name>-old-…``) while ``dataset_dir`` is missing is
    put back; every other temp folder of a dead process is deleted. Folders of live processes
    (a concurrent export) are left alone.
    """
    is_ours = is_ours or (lambda p: _read_marker(p) is not None)
    parent = dataset_dir.parent
    if not parent.is_dir():
        return
    pattern = re.compile(rf"{re.escape(TMP_PREFIX + dataset_dir.name)}-(new|old)-(\d+)-[0-9a-f]{{8}}")
    for p in sorted(parent.iterdir()):
        m = pattern.fullmatch(p.name)
        if not m or p in ACTIVE_TEMP_PATHS or (int(m.group(2)) != os.getpid() and pid_alive(int(m.group(2)))):
            continue
        if m.group(1) == "old" and not dataset_dir.exists() and is_ours(p):
            log.warning("restoring %s from %s (an export was killed while publishing)", dataset_dir, p.name)
            os.rename(p, dataset_dir)
            continue
        log.info("removing %s left by a killed export", p)
        shutil.rmtree(p, ignore_errors=True)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def publish_dir(new: Path, dataset_dir: Path) -> None:
    """Rename ``new`` to ``dataset_dir``, moving an existing dataset aside and deleting it."""
    old = None
    if dataset_dir.exists():
        old = temp_path_beside(dataset_dir, "old")
        os.rename(dataset_dir, old)
    os.rename(new, dataset_dir)
    _fsync_dir(dataset_dir.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# -- lineage -----------------------------------------------------------------------------------
def _lineage_value(key: str, value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, str | bool | int | float):
        return value
    if isinstance(value, Mapping | list | tuple):
        return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    raise ExportError("export.bad_lineage", f"lineage key {key!r}: {type(value).__name__} is not a str, int, "
                      "float, bool, None or JSON-able dict/list")


def _lineage_table(rows: list[dict[str, Any]]) -> pa.Table:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    cols = {"episode_index": pa.array([r["episode_index"] for r in rows], pa.int64())}
    for k in keys:
        if k == "episode_index":
            continue
        try:
            cols[k] = pa.array([r.get(k) for r in rows])
        except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            raise ExportError("export.bad_lineage", f"lineage key {k!r} mixes types across episodes: {exc}") from exc
    return pa.table(cols)


# -- the writer --------------------------------------------------------------------------------
class LeRobotExport:
    """Context manager writing robot episodes as one LeRobot v3.0 dataset at ``dataset_dir``.

    ``fps`` must be a whole number (lerobot stores it as int); ``image_size`` is (W, H) [px] of
    every view; ``extra_state`` maps further float32 feature names (``observation.…``, e.g.
    ``observation.environment_state``) to their per-dimension names. ``content_key`` identifies
    the content (the caller's hash of its inputs) and is stored in ``meta/howtransfer_export.json``.

    Leaving the ``with`` block normally finalises and publishes; an exception discards the
    half-built dataset and leaves ``dataset_dir`` as it was. ``finalize()`` is idempotent.
    """

    def __init__(self, dataset_dir: str | os.PathLike, repo_id: str, fps: float, state_names: list[str],
                 action_names: list[str], image_views: list[str], image_size: tuple[int, int],
                 extra_state: Mapping[str, list[str]] | None = None, *, content_key: str,
                 encoding: VideoEncoding = VideoEncoding(), robot_type: str | None = None):
        self.dataset_dir = Path(dataset_dir).absolute()
        self.repo_id = repo_id
        self.content_key = content_key
        self.encoding = encoding
        self.robot_type = robot_type
        self.state_names = list(state_names)
        self.action_names = list(action_names)
        self.image_views = list(image_views)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.extra_state = {k: list(v) for k, v in (extra_state or {}).items()}
        self.fps = self._check_spec(fps)
        self._ds = None
        self._tmp: Path | None = None
        self._lineage: list[dict[str, Any]] = []
        self._lengths: list[int] = []
        self._img_sums = {v: np.zeros((3, 3)) for v in self.image_views}  # rows: count, sum, sum of squares
        self._published: Path | None = None
        self._closed = False

    def _check_spec(self, fps: float) -> int:
        problems = []
        if not (math.isfinite(fps) and fps > 0 and abs(fps - round(fps)) < 1e-6):
            problems.append(f"fps {fps} is not a positive whole number")
        if not isinstance(self.content_key, str) or not self.content_key:
            problems.append("content_key must be a non-empty string")
        for what, names in (("state_names", self.state_names), ("action_names", self.action_names)):
            if not names or len(set(names)) != len(names):
                problems.append(f"{what} must be non-empty and unique, got {names}")
        bad_views = [v for v in self.image_views if not VIEW_RE.fullmatch(v)]
        if bad_views or len(set(self.image_views)) != len(self.image_views):
            problems.append(f"image_views must be unique names of [A-Za-z0-9_-], got {self.image_views}")
        if min(self.image_size) <= 0:
            problems.append(f"image_size (W, H) must be positive, got {self.image_size}")
        for k, names in self.extra_state.items():
            if (not k.startswith("observation.") or k == STATE_KEY or k.startswith("observation.images.")
                    or "/" in k or not names):
                problems.append(f"extra_state {k!r}: needs a name 'observation.<x>' other than the state and "
                                "images, without '/', with at least one dimension name")
        if problems:
            raise ExportError("export.bad_spec", "; ".join(problems), file=str(self.dataset_dir))
        return int(round(fps))

    # -- features and checks ------------------------------------------------------------------
    def features(self) -> dict[str, dict]:
        """The lerobot feature spec written to ``meta/info.json`` (shapes as tuples)."""
        w, h = self.image_size
        feats = {
            STATE_KEY: {"dtype": "float32", "shape": (len(self.state_names),), "names": self.state_names},
            ACTION_KEY: {"dtype": "float32", "shape": (len(self.action_names),), "names": self.action_names},
        }
        for k, names in self.extra_state.items():
            feats[k] = {"dtype": "float32", "shape": (len(names),), "names": names}
        for v in self.image_views:
            feats[IMAGE_KEY.format(view=v)] = {"dtype": "video", "shape": (h, w, 3),
                                               "names": ["height", "width", "channels"]}
        return feats

    def _check_episode(self, ep: EpisodeFrames) -> None:
        """Every problem of one episode at once (``export.bad_episode``)."""
        t = ep.num_frames
        w, h = self.image_size
        problems = []
        if t < MIN_EPISODE_FRAMES:
            problems.append(f"{t} frames (at least {MIN_EPISODE_FRAMES} needed)")

        def vec(name, a, n):
            if a.shape != (t, n) or a.dtype != np.float32:
                problems.append(f"{name}: expected float ({t}, {n}), got {a.dtype} {a.shape}")
            elif not np.isfinite(a).all():
                problems.append(f"{name}: not finite")

        vec("state", ep.state, len(self.state_names))
        vec("action", ep.action, len(self.action_names))
        if set(ep.extra_state) != set(self.extra_state):
            problems.append(f"extra_state keys {sorted(ep.extra_state)} != {sorted(self.extra_state)}")
        for k, names in self.extra_state.items():
            if k in ep.extra_state:
                vec(k, ep.extra_state[k], len(names))
        if set(ep.images) != set(self.image_views):
            problems.append(f"image views {sorted(ep.images)} != {sorted(self.image_views)}")
        for v in self.image_views:
            img = np.asarray(ep.images.get(v)) if v in ep.images else None
            if img is not None and (img.shape != (t, h, w, 3) or img.dtype != np.uint8):
                problems.append(f"images[{v!r}]: expected uint8 ({t}, {h}, {w}, 3), got {img.dtype} {img.shape}")
        if not isinstance(ep.task, str) or not ep.task.strip():
            problems.append("task must be a non-empty string")
        if problems:
            raise ExportError("export.bad_episode", f"episode {len(self._lengths)}: " + "; ".join(problems),
                              file=str(self.dataset_dir))

    # -- writing ------------------------------------------------------------------------------
    def __enter__(self) -> LeRobotExport:
        _check_replaceable(self.dataset_dir)  # fail before the caller computes anything
        return self

    def _open(self) -> None:
        """Create the lerobot dataset in a fresh temp folder (at the first episode)."""
        if self._ds is not None:
            return
        from lerobot.datasets.lerobot_dataset import LeRobotDataset  # heavy import (~10 s): only when writing

        _check_replaceable(self.dataset_dir)
        self.dataset_dir.parent.mkdir(parents=True, exist_ok=True)
        recover_and_clean(self.dataset_dir)
        _check_replaceable(self.dataset_dir)  # a restored dataset is ours; re-check anyway
        self._tmp = temp_path_beside(self.dataset_dir, "new")
        ACTIVE_TEMP_PATHS.add(self._tmp)
        enc = self.encoding
        self._ds = LeRobotDataset.create(
            repo_id=self.repo_id, fps=self.fps, features=self.features(), root=self._tmp,
            robot_type=self.robot_type, use_videos=True, vcodec=enc.vcodec,
            streaming_encoding=enc.streaming, encoder_queue_maxsize=0,  # 0 = unbounded: never drop a frame
            encoder_threads=enc.encoder_threads)

    def add_episode(self, frames: EpisodeFrames) -> int:
        """Validate and write one episode; returns its episode_index."""
        if self._closed:
            raise ExportError("export.closed", "add_episode after finalize or abort")
        self._check_episode(frames)
        lineage = {k: _lineage_value(k, v) for k, v in (frames.lineage or {}).items()}
        if "episode_index" in lineage:
            raise ExportError("export.bad_lineage", "lineage key 'episode_index' is the writer's own column")
        self._open()
        index = len(self._lengths)
        ds = self._ds
        images = {IMAGE_KEY.format(view=v): np.asarray(frames.images[v]) for v in self.image_views}
        with subsampled_image_stats(self.encoding.subsample_stats):
            for i in range(frames.num_frames):
                frame = {STATE_KEY: frames.state[i], ACTION_KEY: frames.action[i], "task": frames.task}
                for k in self.extra_state:
                    frame[k] = frames.extra_state[k][i]
                for k, img in images.items():
                    frame[k] = img[i]
                ds.add_frame(frame)
            ds.save_episode()
        self._accumulate_image_stats(frames)
        self._lengths.append(frames.num_frames)
        self._lineage.append({"episode_index": index, **lineage})
        return index

    def _accumulate_image_stats(self, frames: EpisodeFrames) -> None:
        t = frames.num_frames
        idx = np.unique(np.round(np.linspace(0, t - 1, min(t, STATS_SAMPLE_FRAMES))).astype(int))
        for v in self.image_views:
            px = np.asarray(frames.images[v])[idx].reshape(-1, 3).astype(np.float64) / 255.0
            self._img_sums[v] += np.stack([np.full(3, len(px)), px.sum(0), (px * px).sum(0)])

    @property
    def num_episodes(self) -> int:
        return len(self._lengths)

    # -- finishing ----------------------------------------------------------------------------
    def finalize(self) -> Path:
        """Finalise lerobot's writers, check, mark and publish; returns ``dataset_dir``. Idempotent."""
        if self._published is not None:
            return self._published
        if self._closed:
            raise ExportError("export.closed", "finalize after abort")
        try:
            if not self._lengths:
                raise ExportError("export.no_episodes", "no episode to export; nothing was written",
                                  file=str(self.dataset_dir))
            self._ds.finalize()  # lerobot's parquet footers: without them nothing loads
            self._check_written()
            self._fix_image_std()
            pq.write_table(_lineage_table(self._lineage), self._tmp / LINEAGE_PATH)
            marker = {"writer": WRITER_NAME, "marker_version": MARKER_VERSION, "content_key": self.content_key,
                      "repo_id": self.repo_id, "episodes": len(self._lengths), "frames": int(sum(self._lengths)),
                      "fps": self.fps, "vcodec": self.encoding.vcodec, "lerobot_version": _lerobot_version()}
            (self._tmp / MARKER_PATH).write_text(json.dumps(marker, indent=1, sort_keys=True), encoding="utf-8")
            _check_replaceable(self.dataset_dir)
            publish_dir(self._tmp, self.dataset_dir)
            ACTIVE_TEMP_PATHS.discard(self._tmp)
            self._tmp = None
            self._published = self.dataset_dir
            return self.dataset_dir
        finally:
            self._close()

    def abort(self) -> None:
        """Discard what was written; ``dataset_dir`` stays as it was. Idempotent."""
        if self._published is None:
            self._close()

    def _close(self) -> None:
        self._closed = True
        ds, self._ds = self._ds, None
        if ds is not None:
            try:
                ds.finalize()  # closes lerobot's parquet writers and encoder threads
            except Exception:  # already broken: the folder is deleted anyway
                log.debug("lerobot finalize failed while discarding", exc_info=True)
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            ACTIVE_TEMP_PATHS.discard(self._tmp)
            self._tmp = None

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None and not self._closed:
                self.finalize()
        finally:
            self.abort()

    def _check_written(self) -> None:
        """lerobot's info and episode index agree with what we added (frame counts, video lengths)."""
        info = json.loads((self._tmp / "meta" / "info.json").read_text(encoding="utf-8"))
        problems = []
        if info.get("total_episodes") != len(self._lengths) or info.get("total_frames") != sum(self._lengths):
            problems.append(f"info.json says {info.get('total_episodes')} episodes / {info.get('total_frames')} "
                            f"frames, we wrote {len(self._lengths)} / {sum(self._lengths)}")
        episodes = pq.read_table(self._tmp / "meta" / "episodes", use_threads=False).to_pylist()
        episodes.sort(key=lambda r: r["episode_index"])
        for row, n in zip(episodes, self._lengths):
            for v in self.image_views:
                k = IMAGE_KEY.format(view=v)
                dur = row[f"videos/{k}/to_timestamp"] - row[f"videos/{k}/from_timestamp"]
                if abs(dur * self.fps - n) > 0.5:
                    problems.append(f"episode {row['episode_index']} {k}: video holds {dur * self.fps:.1f} "
                                    f"frames, episode has {n}")
        if problems:
            raise ExportError("export.incomplete", "; ".join(problems), file=str(self.dataset_dir))

    def _fix_image_std(self) -> None:
        path = self._tmp / STATS_PATH
        stats = json.loads(path.read_text(encoding="utf-8"))
        for v, (count, s, ss) in self._img_sums.items():
            mean = s / count
            std = np.sqrt(np.maximum(ss / count - mean * mean, 0.0))
            stats[IMAGE_KEY.format(view=v)]["std"] = [[[float(x)]] for x in std]
        path.write_text(json.dumps(stats, indent=4), encoding="utf-8")


def _lerobot_version() -> str:
    from importlib.metadata import version

    return version("lerobot")
