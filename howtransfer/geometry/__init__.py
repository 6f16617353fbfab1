"""SE(3), quaternions, cameras, triangulation, IEKF-RTS smoothing and trajectory editing."""
