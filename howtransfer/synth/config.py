"""Configuration of the synthetic two-view corpus generator (issue 3).

Not a paper method: the defaults are chosen to make the corpus look like the recordings of
the paper (30 fps, 640x480 RealSense-D435-like views, MediaPipe-like detector noise).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

# Positive task families, then the negatives (contacts: []).
POSITIVE_FAMILIES: tuple[str, ...] = (
    "pick_place",
    "pour",
    "lay_down",
    "wipe",
    "drop",
    "multi_stage",
    "regrasp",
    "tool_use",
)
NEGATIVE_FAMILIES: tuple[str, ...] = ("neg_close_air", "neg_hover", "neg_wave")
# Interleaved so that the first 8 demos of a corpus include negatives.
TASK_FAMILIES: tuple[str, ...] = (
    "pick_place",
    "pour",
    "neg_close_air",
    "lay_down",
    "wipe",
    "neg_hover",
    "drop",
    "multi_stage",
    "regrasp",
    "tool_use",
    "neg_wave",
)


class SynthConfig(BaseModel):
    """Parameters of one generated demo; sizes in px, times in s, lengths in m."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    image_size: tuple[int, int] = (640, 480)  # (width, height) [px], both even (yuv420p)
    fps: float = 30.0
    duration_s: tuple[float, float] = (4.0, 8.0)  # demo length range [s]
    speed: tuple[float, float] = (0.8, 1.25)  # motion speed factor range
    detector_noise_px: float = Field(2.5, ge=0.0)  # keypoint noise sigma [px]
    dropout: float = Field(0.05, ge=0.0, le=1.0)  # random per-frame detection dropout
    outlier_rate: float = Field(0.005, ge=0.0, le=1.0)  # frames with one gross outlier keypoint
    outlier_shift_px: tuple[float, float] = (30.0, 80.0)
    occluded_noise_factor: float = 2.5  # noise multiplier for occluded keypoints
    min_visible_fraction: float = 0.35  # a new detection needs this visible fraction
    min_tracked_fraction: float = 0.2  # a hand tracked in the previous frame is kept down to this
    min_in_image: int = 10  # fewer keypoints inside the image: dropped
    # metric 3D hand keypoints of the detector (keypoints_3d_hand, MediaPipe-like world landmarks,
    # detector.py): per-coordinate noise [m], per-view hand-size error (sd of log scale), slow
    # size drift (sd of log scale, correlation time [s]); False: not written
    detector_hand_3d: bool = True
    detector_noise_3d_m: float = Field(0.005, ge=0.0)
    detector_scale_sd: float = Field(0.08, ge=0.0)
    detector_scale_drift: float = Field(0.1, ge=0.0)
    detector_scale_tau_s: float = Field(0.35, gt=0.0)
    depth: bool = False  # render depth_<view>/ (uint16 mm)
    distortion_prob: float = Field(0.5, ge=0.0, le=1.0)  # chance a view has lens distortion
    n_distractors: tuple[int, int] = (0, 2)
    baseline_m: tuple[float, float] = (0.4, 1.3)  # camera centre distance range [m]
    camera_distance_m: tuple[float, float] = (0.65, 1.05)  # camera to workspace centre [m]
    # both views keep every hand keypoint of the demo and the task objects this far (fraction of
    # the image width) inside the image: a stereo rig set up for the task frames its workspace
    frame_margin: float = Field(0.04, ge=0.0, lt=0.5)
    # a rig set up for the task sees the hand: camera pairs that lose it behind an object or the
    # table (visible fraction < min_visible_fraction) for longer than this in a view are redrawn
    max_occluded_s: float = Field(0.5, ge=0.0)
    camera_attempts: int = Field(20, ge=1)
    table_clearance_m: float = 0.0  # wrist and knuckle keypoints stay at or above z = this [m]
    # stress test (issue 14): a panel hides the hand from one (random) view for this long [s], placed
    # inside the longest contact (while the hand holds the object) when it fits; 0 = none
    occluder_s: float = Field(0.0, ge=0.0)
    max_attempts: int = 20  # resample a script whose held object would enter the table

    @field_validator("image_size")
    @classmethod
    def _even(cls, v: tuple[int, int]) -> tuple[int, int]:
        if v[0] < 32 or v[1] < 32 or v[0] % 2 or v[1] % 2:
            raise ValueError(f"image_size must be even and >= 32 px, got {v}")
        return v

    @model_validator(mode="after")
    def _ranges(self) -> SynthConfig:
        for name in ("duration_s", "speed", "outlier_shift_px", "baseline_m", "camera_distance_m"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} must be an increasing non-negative range, got {(lo, hi)}")
        return self
