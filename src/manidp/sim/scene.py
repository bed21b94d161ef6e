"""The benchmark's MuJoCo scene: the ALOHA arms of gym-aloha, edited with `mujoco.MjSpec`.

Changes to the shipped model (nothing is copied into the repository):
- arm actuators torque-limited at an identified ALOHA model's values (`TORQUE_LIMITS`);
- a flat palm pad (8 x 6 cm plate, its face `PAD_RADIUS` in front of the end-effector site) on
  each gripper, the hands' contact with task objects: flush with a vertical face when the
  gripper is level, on an edge when it is pitched;
- task objects collide with pads and the table only (collision bit 2), not with fingers or links;
- the table collides through a flat box at z = 0 (the mesh's convex hull is not flat);
- finger slide joints' friction loss lowered from 30 N (more than the 7 N their servos exert, so
  the grippers never moved) to `FINGER_FRICTION`;
- physics step 0.002 s, shadows and multisampling off for fast offscreen rendering;
- the cameras of gym-aloha ("top", "angle", "left_pillar", "right_pillar", "front_close").
"""

from __future__ import annotations

import mujoco
import numpy as np

from manidp.robot.aloha import ARM_JOINTS, EE_SITES, SIDES, TORQUE_LIMITS, aloha_spec

TIMESTEP = 0.002
PAD_RADIUS = 0.018  # m: the pad's centre line is this far in front of the site, its face twice as far
PAD_HALF_WIDTH = 0.04
PAD_HALF_HEIGHT = 0.03
TABLE_TOP_Z = 0.0
OBJECT_BIT = 2  # contype/conaffinity bit shared by task objects, pads and the table
CAMERAS = ("top", "angle", "left_pillar", "right_pillar", "front_close")
FINGER_RANGE = (0.021, 0.057)  # m, finger slide joint: closed .. open
# Position gains (N m / rad) and damping of the arm actuators; gym-aloha's wrist gains (10-50) are
# too weak to hold a pose under load, so stiffer ones are set. Torques stay within the limits.
ARM_KP = (800.0, 1600.0, 800.0, 200.0, 300.0, 100.0)
ARM_KV = (40.0, 80.0, 40.0, 4.0, 6.0, 2.0)
JOINT_FRICTION = 2.0  # N m, instead of gym-aloha's 30-60
FINGER_FRICTION = 1.0  # N, finger slide joints (gym-aloha: 30 N, above the 7.2 N of their servos)
JOINT_ARMATURE = 0.02  # kg m^2, reflected rotor inertia of geared servos (gym-aloha has none)


def build_scene_spec() -> mujoco.MjSpec:
    """MjSpec of the arms on the table with torque limits and contact pads; tasks add objects."""
    spec = aloha_spec()
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # stable with stiff position servos
    # elliptic friction cones, a high impratio and noslip iterations: held objects do not creep
    # under friction forces well inside the cone (MuJoCo's soft default contacts let them slip)
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.noslip_iterations = 10
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    for light in spec.lights:
        light.castshadow = False
    limits = dict(zip(ARM_JOINTS, TORQUE_LIMITS, strict=True))
    for act in spec.actuators:
        joint = act.target.split("/")[-1]
        if joint in limits:
            act.forcelimited = True
            act.forcerange = np.array([-limits[joint], limits[joint]])
    # the tabletop mesh's convex hull is not flat where objects stand: collide with a box instead
    mesh = spec.geom("table")
    mesh.contype = mesh.conaffinity = 0
    spec.body("table").add_geom(
        name="table_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.61, 0.381, 0.015],
        pos=[0.0, 0.0, TABLE_TOP_Z - 0.015],
        rgba=[0, 0, 0, 0],
        contype=1,
        conaffinity=1 | OBJECT_BIT,
        group=3,
    )
    for side, site_name in zip(SIDES, EE_SITES, strict=True):
        body = spec.body(f"vx300s_{side}/gripper_link")
        site = next(s for s in body.sites if s.name == site_name)
        pad = body.add_geom(
            name=f"{side}/pad",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[PAD_RADIUS / 2, PAD_HALF_WIDTH, PAD_HALF_HEIGHT],
            pos=site.pos + np.array([1.5 * PAD_RADIUS, 0.0, 0.0]),  # face 2 PAD_RADIUS in front of the site
            rgba=[0.9, 0.6, 0.2, 1.0],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=4,
            friction=[1.0, 0.02, 0.001],
        )
        pad.group = 1
    for joint in spec.joints:
        if joint.name.split("/")[-1] in ("left_finger", "right_finger"):
            joint.frictionloss = FINGER_FRICTION
    for side in SIDES:  # the two fingers of a gripper overlap slightly: ignore their contacts
        spec.add_exclude(
            bodyname1=f"vx300s_{side}/left_finger_link", bodyname2=f"vx300s_{side}/right_finger_link"
        )
    return spec


def gripper_to_fingers(g: float) -> float:
    """Normalised gripper opening in [0, 1] (1 = open) -> left finger slide position [m]."""
    lo, hi = FINGER_RANGE
    return lo + float(np.clip(g, 0.0, 1.0)) * (hi - lo)


def fingers_to_gripper(x: np.ndarray) -> np.ndarray:
    lo, hi = FINGER_RANGE
    return (np.asarray(x) - lo) / (hi - lo)
