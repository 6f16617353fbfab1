"""sample-corpus: render a synthetic calibrated two-view corpus with ground truth (issue 3).

Demo i of a corpus has task family ``tasks[i % len(tasks)]`` and id ``s<i:04d>_<family>``;
its content depends only on (seed, i, family, options), so corpora of different sizes share
their first demos. Rendering uses MuJoCo offscreen through MUJOCO_GL (default "egl").
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported anywhere below

import multiprocessing as mp  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from pathlib import Path  # noqa: E402

from howtransfer.synth import TASK_FAMILIES, SynthConfig, demo_id_for, generate_demo  # noqa: E402
from howtransfer.synth.demo import GENERATOR_VERSION  # noqa: E402
from storage.corpus_writer import clean_stale_temp, write_demo  # noqa: E402

DEFAULT_DEMOS = len(TASK_FAMILIES)  # the default corpus: one demo per family
COMPLETE_MARKER = ".complete"


def _one(out_dir: str, seed: int, index: int, family: str, config_json: str) -> str:
    demo = generate_demo(seed, index, family, SynthConfig.model_validate_json(config_json))
    write_demo(demo, Path(out_dir))
    return demo.demo_id


def _worker_init() -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")  # llvmpipe: one thread per worker process


def sample_corpus(
    out_dir: str | Path,
    *,
    demos: int = 8,
    seed: int = 0,
    tasks: Sequence[str] | None = None,
    size: tuple[int, int] = (640, 480),
    detector_noise_px: float = 2.5,
    dropout: float = 0.05,
    depth: bool = False,
    progress: Callable[[int, int, str], None] | None = None,
    workers: int = 2,
    camera_distance_m: tuple[float, float] | None = None,
    occluder_s: float = 0.0,
) -> list[str]:
    """Generate ``demos`` demos into ``out_dir``; returns their ids in index order.

    tasks: task families to cycle through (default all, TASK_FAMILIES order); size (width,
    height) [px]; detector_noise_px: keypoint noise sigma [px]; dropout: per-frame detection
    dropout probability; depth: also write depth_<view>/; progress(done, total, demo_id) after
    each demo; workers: processes (1 = in this process); camera_distance_m: (min, max) camera to
    workspace distance [m] (default SynthConfig's); occluder_s: a panel hides the hand from one
    view for this long [s] while it holds an object (0 = none; issue 14 stress corpus).
    """
    fams = tuple(tasks) if tasks else TASK_FAMILIES
    unknown = [t for t in fams if t not in TASK_FAMILIES]
    if unknown:
        raise ValueError(f"unknown task families {unknown}; valid: {', '.join(TASK_FAMILIES)}")
    extra = {"camera_distance_m": tuple(camera_distance_m)} if camera_distance_m else {}
    cfg = SynthConfig(
        image_size=tuple(size), detector_noise_px=detector_noise_px, dropout=dropout, depth=depth,
        occluder_s=occluder_s, **extra,
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    clean_stale_temp(out)
    jobs = [(str(out), seed, i, fams[i % len(fams)], cfg.model_dump_json()) for i in range(demos)]
    ids = [demo_id_for(i, f) for _, _, i, f, _ in jobs]
    done = 0
    if workers <= 1 or demos <= 1:
        for job in jobs:
            _one(*job)
            done += 1
            if progress:
                progress(done, demos, ids[job[2]])
        return ids
    ctx = mp.get_context("spawn")  # no GL state or threads inherited through fork
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init) as pool:
        futures = [pool.submit(_one, *job) for job in jobs]
        for fut in as_completed(futures):
            demo_id = fut.result()
            done += 1
            if progress:
                progress(done, demos, demo_id)
    return ids


def default_corpus(cache_dir: str | Path, *, progress: Callable[[int, int, str], None] | None = None) -> Path:
    """The default corpus (one demo per task family, seed 0, 640x480), generated once into
    ``cache_dir/synth-v<version>-seed0`` and reused when its completion marker is there."""
    folder = Path(cache_dir) / f"synth-v{GENERATOR_VERSION}-seed0"
    marker = folder / COMPLETE_MARKER
    if marker.exists():
        return folder
    ids = sample_corpus(folder, demos=DEFAULT_DEMOS, seed=0, progress=progress)
    marker.write_text("\n".join(ids) + "\n")  # written last: its presence means complete
    return folder
