"""Model files of the hand backends: names and checksums (no I/O here).

The MediaPipe ``hand_landmarker.task`` bundle is assembled reproducibly by
``scripts/fetch_hand_model.py`` (`make models`) from the mediapipe 0.10.21 wheel (Apache-2.0):
``palm_detection_full.tflite`` -> ``hand_detector.tflite`` and ``hand_landmark_full.tflite`` ->
``hand_landmarks_detector.tflite`` in a deterministic zip. The constants below must equal the
script's (a test checks it).
"""

from __future__ import annotations

import hashlib

HAND_LANDMARKER_FILE = "hand_landmarker.task"
HAND_LANDMARKER_DIR = (".cache", "models")  # relative to the repository root
HAND_LANDMARKER_SHA256 = "76839f622b2923ac8ee857300422283621490de0122425c2313ab8f040a7d100"


def sha256_hex(data: bytes) -> str:
    """Hex sha256 of a model file's bytes."""
    return hashlib.sha256(data).hexdigest()
