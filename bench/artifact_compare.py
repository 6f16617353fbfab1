"""Compare two artifact stores stage by stage (issue 16: behaviour unchanged by a refactor).

For every run record of A and B, paired in order (the same convert commands run in the same
order on both), and every (demo, stage) of the given stages that both computed, the table
(values, types, schema metadata) is compared with its provenance left out (keys and upstream
keys change when a stage's version or schema does); the note is compared too.

    .venv/bin/python bench/artifact_compare.py /tmp/base/artifacts /tmp/new/artifacts --stages contacts grasps
    .venv/bin/python bench/artifact_compare.py A B --stages evidence --values-only --ignore chi f_hand
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import pyarrow as pa

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from storage.runs import list_runs  # noqa: E402
from storage.store import META_KEY, ArtifactStore  # noqa: E402


def _bytes(t) -> bytes:
    """The Arrow IPC bytes of a table (schema metadata included): equal bytes are equal values,
    NaN included (Table.equals says NaN != NaN)."""
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, t.schema) as w:
        w.write_table(t.combine_chunks())
    return sink.getvalue().to_pybytes()


def _content(store: ArtifactStore, demo: str, stage: str, key: str):
    t = store.load(demo, stage, key)
    meta = dict(t.schema.metadata or {})
    prov = json.loads(meta.pop(META_KEY))
    return t.replace_schema_metadata(meta), prov.get("note")


def compare(a: ArtifactStore, b: ArtifactStore, stages: list[str], runs: int | None = None,
            values_only: bool = False, ignore: tuple[str, ...] = ()) -> dict[str, dict[str, list]]:
    """{stage: {"same": [...], "different": [...]}} over every paired run (the first ``runs``) and
    demo. ``values_only``: the columns both have (less ``ignore``), values and types, without
    schema metadata and notes (for a stage whose schema changed on purpose)."""
    out = {s: {"same": [], "different": []} for s in stages}
    runs_a, runs_b = list_runs(a)[:runs], list_runs(b)[:runs]
    if len(runs_a) != len(runs_b):
        raise SystemExit(f"{len(runs_a)} runs in A, {len(runs_b)} in B: not the same commands")
    for i, (ra, rb) in enumerate(zip(runs_a, runs_b)):
        da, db = a.read_json(f"runs/{ra}.json")["demos"], b.read_json(f"runs/{rb}.json")["demos"]
        for demo in sorted(set(da) & set(db)):
            for st in stages:
                sa, sb = da[demo].get(st, {}), db[demo].get(st, {})
                if sa.get("status") not in ("computed", "cached") or sb.get("status") not in ("computed", "cached"):
                    if sa.get("status") != sb.get("status"):
                        out[st]["different"].append((i, demo, f"status {sa.get('status')} vs {sb.get('status')}"))
                    continue
                ta, na = _content(a, demo, st, sa["key"])
                tb, nb = _content(b, demo, st, sb["key"])
                if values_only:
                    cols = [c for c in ta.column_names if c in tb.column_names and c not in ignore]
                    same = _bytes(ta.select(cols).replace_schema_metadata(None)) == _bytes(tb.select(cols).replace_schema_metadata(None))
                else:
                    same = _bytes(ta) == _bytes(tb) and na == nb
                out[st]["same" if same else "different"].append((i, demo, "" if same else "table or note differs"))
    return out


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


def compare_capsule_moves(a: ArtifactStore, b: ArtifactStore, runs: int | None = None) -> tuple[int, list]:
    """Issue 16 moved object_capsule's metadata (JSON under b"contact") into columns and extra
    tables: per demo, A's metadata against what B's tables hold (views, scale, ref_area_px,
    every grasp candidate with its masks). Returns (demos identical, differences)."""
    import json as _json

    from schemas.contact import OBJECT_INTERACTIONS_SCHEMA, OBJECT_REFERENCE_MASKS_SCHEMA

    same, diff = 0, []
    for ra, rb in zip(list_runs(a)[:runs], list_runs(b)[:runs]):
        da, db = a.read_json(f"runs/{ra}.json")["demos"], b.read_json(f"runs/{rb}.json")["demos"]
        for demo in sorted(set(da) & set(db)):
            ka, kb = da[demo].get("object_capsule", {}).get("key"), db[demo].get("object_capsule", {}).get("key")
            if not ka or not kb:
                continue
            meta = _json.loads(a.load(demo, "object_capsule", ka).schema.metadata[b"contact"])
            tb = b.load(demo, "object_capsule", kb).to_pydict()
            it = b.load(demo, "object_capsule.interactions", kb, OBJECT_INTERACTIONS_SCHEMA).sort_by("candidate").to_pylist()
            rm = b.load(demo, "object_capsule.reference_masks", kb, OBJECT_REFERENCE_MASKS_SCHEMA).to_pylist()
            got = {"bound": bool(tb["view"]), "views": sorted(set(tb["view"])),
                   "ref_area_px": {v: r for v, r in zip(tb["view"], tb["ref_area_px"])}, "scale": (tb["mask_scale"] or [meta["scale"]])[0],
                   "interactions": [{
                       "span": [r["span_start"], r["span_end"]], "grasp_frame": r["grasp_frame"], "reason": r["reason"],
                       "airborne": r["airborne"], "centroid_world": [_num(x) for x in r["centroid_world"]],
                       "radius_m": _num(r["radius_m"]), "ray_gap_m": _num(r["ray_gap_m"]), "proximity_m": _num(r["proximity_m"]),
                       "displaced_score": r["displaced_score"], "displaced": [_num(x) for x in r["displaced"]],
                       "ref_frame": {m["view"]: m["ref_frame"] for m in rm if m["candidate"] == r["candidate"]},
                       "masks": {m["view"]: {"rle": m["mask_rle"], "shape": [m["mask_h"], m["mask_w"]]}
                                 for m in rm if m["candidate"] == r["candidate"] and m["mask_rle"] is not None}} for r in it]}
            want = {"bound": meta["bound"], "views": sorted(meta["views"]), "ref_area_px": meta.get("ref_area_px", {}),
                    "scale": meta["scale"], "interactions": [{k: x[k] for k in got["interactions"][0]} for x in meta["interactions"]]
                    if got["interactions"] else meta["interactions"]}
            if _json.dumps(got, sort_keys=True) == _json.dumps(want, sort_keys=True):
                same += 1
            else:
                diff.append(demo)
    return same, diff


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--stages", nargs="+", default=[])
    ap.add_argument("--capsule-moves", action="store_true", help="A's object_capsule metadata against B's columns and extra tables")
    ap.add_argument("--runs", type=int, default=None, help="compare only the first N runs of each")
    ap.add_argument("--values-only", action="store_true", help="shared columns' values only (no metadata, no note)")
    ap.add_argument("--ignore", nargs="*", default=(), help="with --values-only: columns left out")
    args = ap.parse_args()
    res = compare(ArtifactStore(args.a), ArtifactStore(args.b), args.stages, args.runs, args.values_only, tuple(args.ignore))
    for st, r in res.items():
        print(f"{st}: {len(r['same'])} identical, {len(r['different'])} different" + "".join(f"\n  {d}" for d in r["different"][:10]))
    bad = any(r["different"] for r in res.values())
    if args.capsule_moves:
        n, d = compare_capsule_moves(ArtifactStore(args.a), ArtifactStore(args.b), args.runs)
        print(f"object_capsule metadata -> columns + extra tables: {n} identical, {len(d)} different {d[:10]}")
        bad = bad or bool(d)
    if bad:
        sys.exit(1)


if __name__ == "__main__":
    main()
