"""Compare two artifact stores stage by stage (issue 16: behaviour unchanged by a refactor).

For every run record of A and B, paired in order (the same convert commands run in the same
order on both), and every (demo, stage) of the given stages that both computed, the table
(values, types, schema metadata) is compared with its provenance left out (keys and upstream
keys change when a stage's version or schema does); the note is compared too.

    .venv/bin/python bench/artifact_compare.py /tmp/base/artifacts /tmp/new/artifacts --stages contacts grasps
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from storage.runs import list_runs  # noqa: E402
from storage.store import META_KEY, ArtifactStore  # noqa: E402


def _content(store: ArtifactStore, demo: str, stage: str, key: str):
    t = store.load(demo, stage, key)
    meta = dict(t.schema.metadata or {})
    prov = json.loads(meta.pop(META_KEY))
    return t.replace_schema_metadata(meta), prov.get("note")


def compare(a: ArtifactStore, b: ArtifactStore, stages: list[str]) -> dict[str, dict[str, list]]:
    """{stage: {"same": [...], "different": [...]}} over every paired run and demo."""
    out = {s: {"same": [], "different": []} for s in stages}
    runs_a, runs_b = list_runs(a), list_runs(b)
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
                same = ta.equals(tb, check_metadata=True) and na == nb
                out[st]["same" if same else "different"].append((i, demo, "" if same else "table or note differs"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--stages", nargs="+", required=True)
    args = ap.parse_args()
    res = compare(ArtifactStore(args.a), ArtifactStore(args.b), args.stages)
    for st, r in res.items():
        print(f"{st}: {len(r['same'])} identical, {len(r['different'])} different" + "".join(f"\n  {d}" for d in r["different"][:10]))
    if any(r["different"] for r in res.values()):
        sys.exit(1)


if __name__ == "__main__":
    main()
