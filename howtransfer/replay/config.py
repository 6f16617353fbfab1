"""Replay verification parameters (paper §4.3 "Success Rate of Evaluative Replay", App. E) with
their source. Check thresholds are lengths [m] or durations [s]; a check fails when its
measured value passes the threshold (howtransfer/replay/checks.py)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from howtransfer.replay import gripper as G


class ReplayConfig(BaseModel):
    """MuJoCo replay of every episode with the floating Panda gripper, and its checks."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # object models (howtransfer/replay/scene.py)
    object_match_m: float = Field(0.1, gt=0)  # design: as trajectories.object_match_m, a segment's object is the nearest cloud within 10 cm of its first contact TCP
    object_model: Literal["auto", "fitted", "hull", "volume", "cloud"] = "auto"  # design (44-demo benchmark, docs/RESULTS.md, sessions 8 and 10): "hull" the box fitted to scene_geometry's two-view visual hull; "volume" / "cloud": the upright cylinder of the mask-area radius r and the centroid height h, radius sqrt(2 r³ / 3 h) (keeps the sphere's volume) / r itself; "fitted": that cylinder with the volume over the taller of h and the hull box's half-height, its radius at most the hull box's mean footprint half extent (a low centroid inflated the "volume" radius up to 2× the object's width); "auto": the "fitted" cylinder, the hull box where the cylinder is degenerate (flat and lying objects)
    object_match_s: float = Field(0.5, ge=0)  # design: a cloud bound by a grasp candidate this close to the segment's onset comes first (44 demos: all within 0.4 s)
    min_object_size_m: float = Field(0.005, gt=0)  # design: a cloud radius or centroid height above the table under 5 mm is no object model
    density_kg_m3: float = Field(G.DEFAULT_DENSITY, gt=0)  # design (gripper.DEFAULT_DENSITY): water, a household object's order of magnitude
    object_friction: tuple[float, float, float] = (1.0, 0.005, 0.01)  # MuJoCo's default sliding and torsional friction; design: rolling friction 1 cm (a box of 1 cm half width resists rolling so; the cylinder model of a box laid down or dropped on its side rolled away: docs/RESULTS.md session 12)
    object_condim: Literal[3, 4, 6] = 6  # design: the objects' contact dimensionality (6: sliding, torsional and rolling friction, object_friction's terms; 4: no rolling friction). Session 10 (soft pads): 6 kept the gripper from tipping a box onto its side (seed 4242 lay_down 20 -> 14 / 20); with the stiff pads of session 12 it does not (20 / 20)
    pad_solref: tuple[float, float] = G.GripperParams().pad_solref  # design (GripperParams.pad_solref): the fingertip pads' contact time constant [s] and damping ratio, 4 ms critically damped (robosuite's: [0.01, 0.5])
    pad_solimp: tuple[float, float, float, float, float] = G.GripperParams().pad_solimp  # design (GripperParams.pad_solimp): the pads' contact impedance, 0.99 (MuJoCo's default: [0.9, 0.95, 0.001, 0.5, 2])
    pad_solmix: float = Field(G.GripperParams().pad_solmix, gt=0)  # design (GripperParams.pad_solmix): the pads' weight in a pad-object contact's mixed solref / solimp, 100: the pads' values (MuJoCo's default 1: the mean)
    grip_force_n: float = Field(G.GripperParams().max_force_n, gt=0)  # Franka Hand datasheet: 70 N continuous grasping force
    # checks (howtransfer/replay/checks.py)
    slip_m: float = Field(0.01, gt=0)  # design (issue 12): the object moves at most 1 cm in the TCP frame while carried
    drop_s: float = Field(0.1, gt=0)  # design: no gripper contact with the carried object this long is a drop (contacts flicker for a step)
    off_path_m: float = Field(0.03, gt=0)  # design (issue 12): the object stays within 3 cm of the demonstrated object path
    demo_lift_m: float = Field(0.03, gt=0)  # design (issue 12): a demonstrated path that rises more than 3 cm lifts the object ...
    sim_lift_m: float = Field(0.02, gt=0)  # design (issue 12): ... and then the simulated object must rise more than 2 cm
    place_m: float = Field(0.02, gt=0)  # design (issue 12): the settled object ends within 2 cm (in the table plane) of the demo's release pose
    table_penetration_m: float = Field(0.002, ge=0)  # design (issue 12): gripper below the table plane / in a contact deeper than 2 mm
    max_qvel: float = Field(100.0, gt=0)  # design: |qvel| above 100 m/s or rad/s is an exploding simulation (planned moves: 0.5 m/s, 1.5 rad/s)
    # embodiment (howtransfer/replay/arm.py)
    embodiment: Literal["floating", "panda"] = "floating"  # issue 12: the floating Franka hand; "panda": also the Panda arm's reachability along every episode
    arm_base_offset_m: float = Field(0.55, gt=0)  # design (robosuite mounts the Panda 0.56 m behind the table centre): base this far from the work area's centre, towards where the episode starts
    arm_base_pose: tuple[float, float, float, float] | None = None  # design: an explicit base pose x, y, z [m], yaw [rad] about the table normal, world frame; None: the default above
    arm_pos_tol_m: float = Field(0.005, gt=0)  # design: a step is reachable when IK brings the TCP within 5 mm ...
    arm_rot_tol_rad: float = Field(0.05, gt=0)  # design: ... and 3° of its target
    # execution
    threads: int = Field(2, ge=1)  # design: episodes of a demo replayed in this many threads (one MjData each; results do not depend on it)
