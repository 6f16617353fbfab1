"""Per-view hand backends, the active hand, stereo fusion and the smoothed wrist trajectory."""
