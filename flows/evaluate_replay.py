"""``howtransfer evaluate replay OUT [--corpus C]``: the replay verdicts of the latest run, and with
annotations that hold ``objects`` the replayed object's final position against the true one.

Report::

    {"overall": {"episodes": N, "verified": V, "success_rate": V / N, "reasons": {code: count},
                 "object_final_error_m_median": m | null},
     "families": {task_family: {"episodes", "verified", "success_rate"}},
     "demos": {demo: {"family": task_family, "episodes": [{"episode", "verified", "reason", "metrics",
                                                           "object_final_error_m"}]}},
     "run_id": ..., "clips": [paths], "failed": {demo: code}, "errors": {demo: message}}

A demo whose annotations.json is malformed is left out, under "failed" (``annotations.malformed``).

``object_final_error_m``: for the episode's last segment, the distance [m] on the table plane
between its object's final simulated position and the true position of the object the demo
manipulates in the ground-truth contact overlapping that segment, at the demo's last frame
(null when unknown; in-plane because the model's centre is its cylinder's, not the true
object's origin).
A clip (``diagnostics/<demo>/replay_<episode>.mp4``) is written for the first verified and the
first failed episode of each demo when ``clips`` is true, with the verdict written on it.
"""

from __future__ import annotations

import json
import shutil
import statistics
import tempfile
from pathlib import Path

import numpy as np

from howtransfer.errors import CorpusError
from schemas.replay import OBJECT_POSE_WIDTH, REPLAY_META_KEY
from storage.corpus import read_annotations
from storage.runs import latest_run
from storage.store import DIAGNOSTIC_PATH, ArtifactStore

CLIP_SIZE = (320, 240)


def _final_error(ann: dict | None, e: dict, rows: dict, segments: list[tuple[int, int]], table_normal) -> float | None:
    if not ann or not isinstance(ann.get("objects"), dict) or not ann.get("contacts"):
        return None
    objs = e.get("objects", [])
    segs = [o for o in objs if o.get("segments")]
    if not segs:
        return None
    last = max(segs, key=lambda o: max(o["segments"]))
    k = max(last["segments"])
    if k >= len(segments):
        return None
    s, t = segments[k]
    ov = [i for i, (a, b) in enumerate(ann["contacts"]) if a <= t and s <= b]
    if not ov or len(ann.get("manipulated", [])) <= ov[0]:
        return None
    true = ann["objects"].get(ann["manipulated"][ov[0]])
    if not true:
        return None
    j = objs.index(last)
    poses = np.asarray(rows["objects"][-1], float).reshape(-1, OBJECT_POSE_WIDTH)
    if j >= len(poses) or not np.isfinite(poses[j]).all():
        return None
    d = poses[j][:3] - np.asarray(true[-1][:3], float)
    n = np.asarray(table_normal, float) / np.linalg.norm(table_normal)
    return float(np.linalg.norm(d - (d @ n) * n))  # on the table plane: the model's centre is its cylinder's, not the object's origin


def evaluate_replay(out_dir: str | Path, corpus_dir: str | Path | None = None, clips: bool = False) -> dict:
    store = ArtifactStore(str(out_dir))
    run = latest_run(store)
    corpus = Path(corpus_dir) if corpus_dir else Path(run["corpus"])
    demos, reasons, errors, fams = {}, {}, [], {}
    failed, messages = {}, {}
    n = v = 0
    written = []
    for demo, stages in sorted(run.get("demos", {}).items()):
        rec = stages.get("replay", {})
        if rec.get("status") not in ("computed", "cached") or not rec.get("key"):
            continue
        try:
            ann = read_annotations(corpus, demo) if corpus else None
        except CorpusError as exc:  # only this demo goes unscored
            failed[demo], messages[demo] = exc.code, str(exc)
            continue
        tab = store.load(demo, "replay", rec["key"])
        meta = json.loads((tab.schema.metadata or {}).get(REPLAY_META_KEY, b"{}"))
        segs = []
        c = stages.get("contacts", {})
        if c.get("key"):
            segs = sorted((r["start"], r["end"]) for r in store.load(demo, "contacts", c["key"]).to_pylist() if r["kind"] == "contact")
        ep_col = tab.column("episode").to_pylist()
        out = []
        fam = (ann or {}).get("task_family", "unknown")
        f = fams.setdefault(fam, {"episodes": 0, "verified": 0})
        for e in meta.get("episodes", []):
            k = int(e["episode"])
            idx = [i for i, x in enumerate(ep_col) if x == k]
            rows = {"objects": [tab.column("objects")[i].as_py() for i in idx[-1:]]} if idx else {"objects": []}
            err = _final_error(ann, e, rows, segs, (meta.get("table") or {}).get("normal") or [0, 0, 1]) if idx else None
            ok = e.get("verdict") == "verified"
            n += 1
            v += ok
            f["episodes"] += 1
            f["verified"] += ok
            if not ok:
                reasons[e.get("reason") or "unknown"] = reasons.get(e.get("reason") or "unknown", 0) + 1
            if ok and err is not None:
                errors.append(err)
            out.append({"episode": k, "verified": ok, "reason": e.get("reason") or None, "metrics": e.get("metrics", {}),
                        "object_final_error_m": err})
        demos[demo] = {"family": fam, "episodes": out}
        if clips:
            written += _clips(store, run, demo, stages, meta)
    for f in fams.values():
        f["success_rate"] = f["verified"] / f["episodes"] if f["episodes"] else None
    return {"overall": {"episodes": n, "verified": v, "success_rate": v / n if n else None, "reasons": reasons,
                        "object_final_error_m_median": statistics.median(errors) if errors else None},
            "families": fams, "demos": demos, "run_id": run.get("run_id"), "clips": written,
            "failed": failed, "errors": messages}


def _clips(store: ArtifactStore, run: dict, demo: str, stages: dict, meta: dict) -> list[str]:
    """The first verified and the first failed episode of a demo, rendered at its first camera."""
    import av
    import cv2

    from flows.export import context, make_renderer
    from howtransfer.replay.render import RenderCamera, RenderObject
    from tasks import inputs as I

    eps = meta.get("episodes", [])
    picks = [e for e in eps if e.get("verdict") == "verified"][:1] + [e for e in eps if e.get("verdict") != "verified"][:1]
    if not picks:
        return []
    ctx = context(store, Path(run["corpus"]), demo, stages)
    cam = sorted(ctx.cameras().items())[0][1]
    rc = RenderCamera(cam.name, cam.K, cam.T_world_camera, tuple(cam.image_size)).scaled(CLIP_SIZE)
    normal, height = I.table_plane(ctx)
    tab = ctx.table("replay").sort_by([("episode", "ascending"), ("step", "ascending")])
    idx = np.asarray(tab.column("episode").to_numpy(), int)
    pos, quat = I.rows(tab, "position", 3), I.rows(tab, "quat_xyzw", 4)
    grip = np.asarray(tab.column("gripper").to_numpy(), float)
    objs = tab.column("objects").to_pylist()
    phase = tab.column("phase").to_pylist()
    tsec = np.asarray(tab.column("time_s").to_numpy(), float)
    written = []
    for e in picks:
        k = int(e["episode"])
        rows = np.flatnonzero(idx == k)
        objects = [RenderObject(o["name"], o["type"], tuple(o["size_m"])) for o in e.get("objects", [])]
        label = "verified" if e.get("verdict") == "verified" else f"failed: {e.get('reason')}"
        rel = DIAGNOSTIC_PATH.format(demo=demo, name=f"replay_{k}.mp4")
        path = store.root + "/" + rel  # a remote store: encoded into a local temp file, then uploaded
        local = Path(path) if store.local else Path(tempfile.mkdtemp(prefix="howtransfer-clip-")) / f"replay_{k}.mp4"
        local.parent.mkdir(parents=True, exist_ok=True)
        with make_renderer([rc], objects, normal, height, pos[rows]) as r, av.open(str(local) + ".tmp.mp4", "w") as box:
            dt = np.diff(tsec[rows])
            s = box.add_stream("libx264", rate=max(1, int(round(1.0 / np.median(dt)))) if len(dt) else 30)
            s.width, s.height, s.pix_fmt = CLIP_SIZE[0], CLIP_SIZE[1], "yuv420p"
            for i in rows:
                r.set_state(pos[i], quat[i], grip[i], np.asarray(objs[i], float).reshape(-1, OBJECT_POSE_WIDTH))
                img = np.ascontiguousarray(r.render(rc.name))
                cv2.putText(img, f"{demo} ep {k}: {label}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1)
                cv2.putText(img, phase[i], (6, CLIP_SIZE[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 0), 1)
                for pkt in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                    box.mux(pkt)
            for pkt in s.encode():
                box.mux(pkt)
        Path(str(local) + ".tmp.mp4").replace(local)
        if not store.local:
            store.write_bytes(rel, local.read_bytes())
            shutil.rmtree(local.parent, ignore_errors=True)
            path = f"{store.url.rstrip('/')}/{rel}"
        written.append(path)
    return written
