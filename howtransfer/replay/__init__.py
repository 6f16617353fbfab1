"""MuJoCo replay of gripper trajectories (issue 12): the floating Panda gripper scene. Not yet a
pipeline stage."""
