"""Grasp-stage figures on a converted synthetic corpus (needs ground-truth annotations):
per contact segment matched to a ground-truth contact, the distance of the mode-0 onset grasp
point to the manipulated object's centre, and how far the propagated gripper drifts against
the carried object (range of that distance over the frames where the object has moved > 2 cm).

    .venv/bin/python bench/grasp_bench.py [OUT] [CORPUS]      # e.g. out/demo .cache/corpora/synth-v4-seed0

Without arguments (``make bench``): OUT is /tmp/grasp_bench; when it holds no run with grasps,
the default synthetic corpus (``howtransfer demo``'s, cached in .cache/corpora) is converted
into it up to ``grasps`` with the simulated detector. CORPUS defaults to the run's corpus.
"""

from __future__ import annotations

import ast
import json
import statistics
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from storage.runs import latest_run  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402
from tasks.registry import SCHEMAS  # noqa: E402


def _load(x):
    return ast.literal_eval(x) if isinstance(x, str) else x


def _converted(out: Path) -> Path:
    """OUT's corpus; converts the default corpus up to grasps first when OUT has no such run."""
    try:
        rec = latest_run(ArtifactStore(str(out)))
        if any("grasps" in st for st in rec["demos"].values()):
            return Path(rec["corpus"])
    except Exception:  # no run yet  # noqa: BLE001
        pass
    from flows.convert import convert
    from flows.sample_corpus import default_corpus
    from schemas.config import build_config

    corpus = default_corpus(REPO / ".cache" / "corpora")
    convert(corpus, str(out), config=build_config({}, ["hands_2d.backend=precomputed"]), until="grasps")
    return Path(corpus)


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("/tmp/grasp_bench")
    run_corpus = _converted(out)
    corpus = Path(sys.argv[2]) if len(sys.argv) > 2 else run_corpus
    store = ArtifactStore(str(out))
    rec = latest_run(store)["demos"]
    rows, d0s, drifts = [], [], []
    for demo, st in sorted(rec.items()):
        g = st.get("grasps", {})
        if g.get("status") not in ("computed", "cached"):
            rows.append((demo, "-", "-", "-", "-", g.get("status", "absent")))
            continue
        ann = json.loads((corpus / demo / "annotations.json").read_text())
        objs = {k: np.array(v)[:, :3] for k, v in _load(ann["objects"]).items()}
        gt = ann["contacts"]
        tab = store.load(demo, "grasps", g["key"], SCHEMAS["grasps"])
        meta = json.loads(tab.schema.metadata[b"grasps"])
        t = tab.to_pylist()
        for s in meta["segments"]:
            k, on, off = s["segment"], s["onset"], s["release"]
            ov = [i for i, (a, b) in enumerate(gt) if a <= off and on <= b]
            if not ov or not s["modes"]:
                rows.append((demo, k, len(s["modes"]), "-", "-", s["reason"] or "no ground-truth contact"))
                continue
            obj = objs[ann["manipulated"][ov[0]]]
            m0 = [r for r in t if r["segment"] == k and r["mode"] == 0]
            p = np.array([r["position"] for r in m0])
            fr = np.array([r["frame"] for r in m0])
            d = np.linalg.norm(p - obj[fr], axis=1)
            moved = np.linalg.norm(obj[fr] - obj[fr[0]], axis=1) > 0.02
            drift = float(np.ptp(d[moved])) if moved.any() else float("nan")
            d0s.append(float(d[0]))
            if moved.any():
                drifts.append(drift)
            rows.append((demo, k, len(s["modes"]), f"{d[0] * 100:.1f}", "-" if not moved.any() else f"{drift * 100:.1f}", ""))
    print(f"{'demo':22s} seg modes  onset→object [cm]  drift while carried [cm]  note")
    for r in rows:
        print(f"{r[0]:22s} {r[1]!s:>3s} {r[2]!s:>5s} {r[3]:>18s} {r[4]:>25s}  {r[5]}")
    if d0s:
        print(f"segments {len(d0s)}: onset grasp to object centre median {statistics.median(d0s) * 100:.1f} cm, "
              f"max {max(d0s) * 100:.1f}; drift while carried median {statistics.median(drifts) * 100:.1f} cm, max {max(drifts) * 100:.1f}")


if __name__ == "__main__":
    main()
