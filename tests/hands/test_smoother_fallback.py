"""A diverging high-order smoother falls back to constant acceleration, and the artifact says so."""

from __future__ import annotations

import numpy as np

import howtransfer.hands.reconstruct as rc
from howtransfer.geometry import se3
from howtransfer.hands.config import WristTrackConfig


def _poses(n=40, seed=3):
    rng = np.random.default_rng(seed)
    pos = np.cumsum(rng.normal(0, 0.002, (n, 3)), axis=0)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return se3.from_pos_quat(pos, quat)


def test_divergence_falls_back_to_constant_acceleration(monkeypatch):
    real = rc.iekf_rts
    seen = []

    def flaky(Z, Q, R, *, motion_model, **kw):
        seen.append(motion_model)
        if motion_model == "constant_snap":
            raise np.linalg.LinAlgError("Singular matrix")
        return real(Z, Q, R, motion_model=motion_model, **kw)

    monkeypatch.setattr(rc, "iekf_rts", flaky)
    cfg = WristTrackConfig(motion_model="constant_snap")
    res, used = rc._smooth(_poses(), np.eye(6) * 1e-2, 1.0, cfg)
    assert seen == ["constant_snap", "constant_acceleration"] and used == "constant_acceleration"
    assert np.isfinite(res.T_world_wrist_seq).all()


def test_stable_model_is_used_as_configured():
    for model in ("constant_acceleration", "constant_snap"):
        res, used = rc._smooth(_poses(), np.eye(6) * 1e-2, 1.0, WristTrackConfig(motion_model=model))
        assert used == model and np.isfinite(res.T_world_wrist_seq).all()
