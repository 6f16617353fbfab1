"""Physics cost of the replay's contact settings (issue 12, session 12): the same episodes of a
converted store replayed in this process with session 10's soft pad contacts and no rolling
friction, and with the defaults, interleaved; CPU time of this thread per simulated second.

    MUJOCO_GL=osmesa .venv/bin/python bench/replay_contact_speed.py STORE CORPUS [DEMO,DEMO ...] [--episodes 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from howtransfer.replay import replay as RP  # noqa: E402
from howtransfer.replay.config import ReplayConfig  # noqa: E402
from storage.runs import latest_run  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402
from tasks.base import StageContext  # noqa: E402
from tasks.registry import SCHEMAS, STAGE_BY_NAME  # noqa: E402
from tasks.replay import load_replay_inputs  # noqa: E402

SESSION_10 = ReplayConfig(pad_solref=(0.01, 0.5), pad_solimp=(0.9, 0.95, 0.001, 0.5, 2.0), pad_solmix=1.0,
                          object_condim=4, object_friction=(1.0, 0.005, 0.0001))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("corpus", type=Path)
    ap.add_argument("demos", nargs="?", default="s0006_drop,s0012_pour,s0033_pick_place,s0041_regrasp,s0015_wipe")
    ap.add_argument("--episodes", type=int, default=2)
    a = ap.parse_args()
    rec, store = latest_run(a.store), ArtifactStore(a.store)
    tot = {"session 10": [0.0, 0.0], "default": [0.0, 0.0]}
    for demo in a.demos.split(","):
        st = rec["demos"][demo]
        up = {s: (st[s]["key"], SCHEMAS[s]) for s in STAGE_BY_NAME["replay"].inputs}
        inputs = load_replay_inputs(StageContext(demo, a.corpus, store, ReplayConfig(), up))
        for ep in inputs.episodes[: a.episodes]:
            for name, cfg in (("session 10", SESSION_10), ("default", ReplayConfig())) * 2:
                t0 = time.process_time()
                RP.replay_episode(ep, inputs, cfg)
                tot[name][0] += time.process_time() - t0
                tot[name][1] += len(ep.phase) / ep.rate_hz
    for name, (cpu, sim) in tot.items():
        print(f"{name}: {cpu:.2f} CPU s for {sim:.1f} simulated s, {sim / cpu:.0f}x real time")


if __name__ == "__main__":
    main()
