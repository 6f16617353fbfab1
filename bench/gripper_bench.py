"""Simulation speed of the floating Panda gripper (howtransfer/replay/gripper.py), one core.

    .venv/bin/python bench/gripper_bench.py [--assets .cache/models/robosuite] [--repeat 3]

One 10 s hold-and-lift episode: a 5 cm box on the table, the open gripper around it settles
(0.5 s), closes (0.5 s ramp), holds (0.5 s), lifts 10 cm (1 s, minimum jerk) and holds (7.5 s).
Timed twice, from the same reset: a Python loop that sets the targets and calls mj_step once per
2 ms step (what a step-by-step replay does), and mujoco.rollout on the precomputed commands (the
C loop). Prints simulated seconds per wall second (best of --repeat) and checks that the box was
lifted (>= 9 cm) in both. Needs the robot models of `make env`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from howtransfer.replay import gripper as G  # noqa: E402

EPISODE_S = 10.0
HALF = 0.025  # box half extent [m]
Q_DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # TCP +z (approach) = world -z


def commands(dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per step: TCP position (T, 3), quat_xyzw (T, 4), opening (T,) of the 10 s episode."""
    t = np.arange(1, int(round(EPISODE_S / dt)) + 1) * dt
    open_w = 2 * HALF + 0.02
    width = np.interp(t, [0.0, 0.5, 1.0], [open_w, open_w, 0.0])
    s = np.clip((t - 1.5) / 1.0, 0.0, 1.0)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    pos = np.zeros((len(t), 3))
    pos[:, 2] = HALF + 0.1 * s
    return pos, np.tile(Q_DOWN, (len(t), 1)), width


def scene(assets: Path) -> G.GripperScene:
    spec = G.scene_spec(assets)
    G.add_box(spec, "box", [HALF] * 3, [0.0, 0.0, HALF])
    sc = G.compile_scene(spec)
    sc.reset([0.0, 0.0, HALF], Q_DOWN, 2 * HALF + 0.02)
    return sc


def run_loop(sc: G.GripperScene, pos, quat, width) -> float:
    """Step by step from Python; returns the box's final height [m]."""
    for p, q, w in zip(pos, quat, width):
        sc.set_tcp_target(p, q)
        sc.set_gripper_opening(w)
        sc.step()
    return float(sc.object_pose("box")[0][2])


def run_rollout(sc: G.GripperScene, pos, quat, width) -> float:
    states = sc.rollout(pos, quat, width)
    sc.set_state(states[-1])
    return float(sc.object_pose("box")[0][2])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=Path, default=REPO / ".cache" / "models" / "robosuite")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    sc = scene(args.assets)
    build_s = time.perf_counter() - t0
    pos, quat, width = commands(sc.timestep_s)
    print(f"scene build + compile: {build_s * 1e3:.0f} ms; {len(pos)} steps of {sc.timestep_s * 1e3:g} ms")
    ok = True
    for name, fn in (("python mj_step loop", run_loop), ("mujoco.rollout", run_rollout)):
        best, z = float("inf"), float("nan")
        for _ in range(args.repeat):
            sc = scene(args.assets)
            t0 = time.perf_counter()
            z = fn(sc, pos, quat, width)
            best = min(best, time.perf_counter() - t0)
        lifted = z - HALF
        ok &= lifted >= 0.09
        print(f"{name:>20}: {best:.3f} s wall for {EPISODE_S:g} s simulated = {EPISODE_S / best:.0f}x real time; "
              f"box lifted {lifted * 100:.1f} cm")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
