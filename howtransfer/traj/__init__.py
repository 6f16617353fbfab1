"""Trajectory refinement and augmentation (paper §3.3, App. D): Laplacian trajectory editing of
propagated gripper trajectories. Not yet a pipeline stage."""
