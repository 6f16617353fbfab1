"""Replay verdicts of a converted store recomputed in this process with other trajectories /
episodes / replay settings, without writing anything (issue 12: trying a setting on the benchmark
in minutes, not a full ``convert``).

    MUJOCO_GL=osmesa .venv/bin/python bench/replay_recompute.py STORE CORPUS [DEMO,DEMO|ALL]
        [traj.KEY=VALUE ...] [ep.KEY=VALUE ...] [rp.KEY=VALUE ...]

Reads the latest run of STORE (its grasps, scene_geometry, contacts, wrist track: what the
``trajectories`` stage reads), reruns trajectories -> episodes -> replay with this checkout's code
and the given overrides (VALUE as JSON, e.g. ``"rp.pad_solref=[0.01,0.5]"``), and prints the verified
episodes per demo and per task family. With no override it gives what ``convert`` + ``evaluate
replay`` give for the same code (session 12: 159 / 236, 132 / 216, 60 / 82 and make demo's 33 / 68
reproduced exactly).
"""

from __future__ import annotations

import collections
import dataclasses
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from howtransfer.replay import replay as RP  # noqa: E402
from howtransfer.replay.config import ReplayConfig  # noqa: E402
from howtransfer.traj import episodes as E  # noqa: E402
from howtransfer.traj import trajectories as TR  # noqa: E402
from howtransfer.traj.config import EpisodesConfig, TrajectoriesConfig  # noqa: E402
from storage.runs import latest_run  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402
from tasks import traj as TT  # noqa: E402
from tasks.base import StageContext  # noqa: E402
from tasks.registry import SCHEMAS, STAGE_BY_NAME  # noqa: E402
from tasks.replay import augmentation_offsets, load_replay_inputs  # noqa: E402


def main(argv: list[str]) -> None:
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__.strip())
        raise SystemExit(0)
    if len(argv) < 2:
        print(__doc__.strip(), file=sys.stderr)
        raise SystemExit(2)
    store_p, corpus, which = argv[0], Path(argv[1]), argv[2] if len(argv) > 2 else "ALL"
    over: dict[str, dict] = {"traj": {}, "ep": {}, "rp": {}}
    for a in argv[3:]:
        key, value = a.split("=", 1)
        section, key = key.split(".", 1)
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            pass
        over[section][key] = value
    tcfg, ecfg, rcfg = TrajectoriesConfig(**over["traj"]), EpisodesConfig(**over["ep"]), ReplayConfig(**over["rp"])
    rec, store = latest_run(store_p), ArtifactStore(store_p)
    demos = (sorted(d for d, st in rec["demos"].items() if st.get("replay", {}).get("key")) if which == "ALL"
             else which.split(","))

    def ctx(demo: str, stage: str, cfg) -> StageContext:
        st = rec["demos"][demo]
        up = {s: (st[s]["key"], SCHEMAS[s]) for s in STAGE_BY_NAME[stage].inputs if s in st and "key" in st[s]}
        return StageContext(demo, corpus, store, cfg, up)

    fam: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    for demo in demos:
        tr = TR.run(TT.load_trajectories_inputs(ctx(demo, "trajectories", tcfg)), tcfg)
        ei = dataclasses.replace(TT.load_episodes_inputs(ctx(demo, "episodes", ecfg)), candidates=tr.candidates)
        er = E.run(ei, ecfg)
        ri = dataclasses.replace(load_replay_inputs(ctx(demo, "replay", rcfg)), episodes=er.episodes,
                                 path_offsets=augmentation_offsets(tr.candidates))
        eps = RP.run(ri, rcfg).episodes
        ok = sum(e.verdict == "verified" for e in eps)
        print(f"{demo}: {ok} / {len(eps)} verified {collections.Counter(e.reason for e in eps if e.reason).most_common()}")
        f = demo.split("_", 1)[1]
        fam[f][0] += ok
        fam[f][1] += len(eps)
    for f, (ok, n) in sorted(fam.items()):
        if n:
            print(f"  {f:12s} {ok} / {n}")
    print(f"all: {sum(v[0] for v in fam.values())} / {sum(v[1] for v in fam.values())}")


if __name__ == "__main__":
    main(sys.argv[1:])
