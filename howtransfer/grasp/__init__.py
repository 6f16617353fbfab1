"""Grasp retargeting method code (paper §3.3, App. C): clustering of parallel-jaw grasp
hypotheses on SE(3) and their propagation along the wrist trajectory. Not yet a pipeline
stage (no hypothesis generator is wired in)."""
