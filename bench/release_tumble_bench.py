"""Set-downs a store's trajectories turned into a rest pose (issue 12, trajectories.settle_release),
and the predicted tumble (trajectories.release_move, quasi-static tipping) against the replay.

    .venv/bin/python bench/release_tumble_bench.py STORE [--before STORE_WITHOUT_SETTLE] [--all]

STORE is converted with this branch's trajectories (its segment reports give each refined mode's
``release_move_mm``, the tumble predicted for the solid let go as the refined carry sets it down,
and ``settle_turn_deg``). Prints the refined modes set down with a rest pose within
settle_max_deg, the turned ones (``--all``: every one), and the median / 90th percentile / maximum
predicted tumble. With ``--before`` (the same corpus converted with
``--set trajectories.settle_release=false``): for each single-segment demo, the predicted tumble
(median over its modes) against the replay's object movement in the table plane from the gripper's
opening to the episode's end (median over its episodes), and their correlation. The newest run
record's keys are used.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from storage.runs import latest_run  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402


def reports(store: ArtifactStore, run: dict) -> dict[str, list[dict]]:
    """demo -> its trajectories segment reports (the run record ``run``)."""
    out = {}
    for demo, st in sorted(run["demos"].items()):
        key = st.get("trajectories", {}).get("key")
        if key:
            md = store.load(demo, "trajectories", key).schema.metadata or {}
            if b"trajectories" in md:
                out[demo] = json.loads(md[b"trajectories"])["segments"]
    return out


def replay_moves_mm(store: ArtifactStore, run: dict, demo: str) -> list[float]:
    """Per episode: how far [mm] the first object moves in the table plane from the first ``open`` step to the end."""
    key = run["demos"].get(demo, {}).get("replay", {}).get("key")
    if not key:
        return []
    d = store.load(demo, "replay", key).select(["episode", "phase", "objects"]).to_pandas()
    out = []
    for ep in d.episode.unique():
        e = d[d.episode == ep]
        i = np.flatnonzero(e.phase.values == "open")
        if len(i):
            obj = np.stack(e.objects.values)[:, :3]
            out.append(float(1000 * np.linalg.norm(obj[-1, :2] - obj[i[0], :2])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--before")
    ap.add_argument("--all", action="store_true")
    a = ap.parse_args()
    store = ArtifactStore(a.store)
    rep = reports(store, latest_run(store))
    rows = [(demo, s["segment"], mv, tn) for demo, segs in rep.items() for s in segs
            for mv, tn in zip(s.get("release_move_mm", []), s.get("settle_turn_deg", []))]
    moves = [r[2] for r in rows if r[2] is not None]
    print(f"{a.store}: {len(rows)} refined modes, {len(moves)} set down with a rest pose in reach, "
          f"{sum(1 for r in rows if r[3])} turned")
    for r in rows:
        if r[3] or a.all:
            print(f"  {r[0]:22s} segment {r[1]}  predicted tumble {r[2]} mm  turned {r[3]}°")
    if moves:
        print("  predicted tumble [mm] median / p90 / max:", np.percentile(moves, [50, 90, 100]).round(2).tolist())
    if not a.before:
        return
    before = ArtifactStore(a.before)
    before_run = latest_run(before)
    pairs = []
    for demo, segs in rep.items():
        pred = [v for v in (segs[0].get("release_move_mm", []) if len(segs) == 1 else []) if v is not None]
        sim = replay_moves_mm(before, before_run, demo)
        if pred and sim:
            pairs.append((demo, float(np.median(pred)), float(np.median(sim))))
            print(f"  {demo:22s} predicted {pairs[-1][1]:6.2f} mm  replay (no settle) {pairs[-1][2]:6.2f} mm")
    if len(pairs) > 2:
        p, s = np.array([x[1] for x in pairs]), np.array([x[2] for x in pairs])
        print(f"  n {len(pairs)}  correlation {np.corrcoef(p, s)[0, 1]:.2f}")


if __name__ == "__main__":
    main()
