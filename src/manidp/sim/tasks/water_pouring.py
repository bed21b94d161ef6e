"""Water pouring (asymmetric, BRM): the left hand grasps a cup standing on the table and lifts it, the
right grasps a heavy bottle of spheres lying in a cradle, lifts it and pours the spheres into the cup.

Both objects start free: nothing is attached to a hand at reset. Each hand grasps its object in the
episode by a real closing grasp (`WeldGrasp`: the pad touches the object, the gripper closes, the
pad barely moves; a weld is then made at the pose of that moment).
- The cup (inner radius 5 cm, 10 cm deep, octagonal, 0.6 kg, in a soft 1 cm sleeve that covers the
  octagon's corners, so the pad never strikes a rigid corner) stands on the table, its centre drawn over
  10 x 20 cm (x -0.10..0.00, y 0.30..0.50 m)
  with yaw +-30 degrees (a loose object).
- The bottle is a heavy stoneware tube (octagonal, inner radius 3.2 cm, 20 cm long, `BOTTLE_MASS`
  = 9.5 kg empty) closed at one end, lying in a V cradle (the stand, a fixture drawn over +-6 cm in
  x and y with yaw +-10 degrees) along world -y with its mouth raised 12 degrees. The cradle touches
  the bottle only (not the pads, the spheres or the table: its own collision bit).
- Inside the bottle, `N_SPHERES` = 12 spheres of radius 1 cm, parcels of a viscous liquid:
  frictionless (condim 1, so three slide joints move them as a free joint would), with linear drag
  (terminal speed 0.49 m/s); their total mass, the fill mass, `FILL_MASS` = 1.0-3.9 kg (x0.41-1.59
  of its mean), is the hidden difficulty (set after the scene has settled; it never shows in the
  observation). Spilled spheres fall through the table (they collide only with each other and the
  bottle's and cup's walls).

The closed-loop expert (`expert_phases`), re-planned every control step from the observation:
both hands approach their objects (the left level, pointing from its base toward the cup, coming in
9 cm above its grasp height and lowering beside the cup, so it never sweeps into it; the right
orbiting the bottle's axis at the posture's pitch), press their pads on them and keep pressing on
the observed poses while closing (the left eases off to a light touch once it sees the cup slide;
the right closes only once its site is seen, by forward kinematics, within 4.5 mm of its grasp
distance from the bottle's axis); the left then raises its hand 3 cm and checks that the cup rose
with it: if not (a missed grasp), it opens, backs off, presses and closes again on the cup where it
is now seen (phases check/reopen/repress/reclose, which only hold the hand when the cup rose); then the
left lifts the cup
to a pouring point chosen from where the cup stood (its start drawn 30 % of the way toward
`POUR_AT`, at a height 0.22 m + 0.2 x its start's y offset) while the right lifts the bottle with a commanded
upward force (servo setpoints offset by Kp^-1 J^T f), carries its mouth above the cup's observed
centre (8 cm above the rim) and tilts it mouth-down about the mouth (to 20 degrees below
horizontal); the spheres slide
out and drop into the cup. The bottle's and the cup's poses relative to the grippers are read from
the observation when the grasps have closed, and each later target follows the cup's observed pose.
Success: at least `IN_CUP_FRACTION` (10 of the 12) spheres inside the cup, the cup held clear of
the table (its bottom at least `CUP_LIFTED` above it).

Why posture decides (a margin): the lift is a vertical force at the bottle's centre that the right
arm's elbow (59 N m) carries over the horizontal distance from the elbow to the load. The posture
s in [0, 1] sets the right gripper's pitch about the bottle's axis continuously (`PITCH_KNOTS`:
1.2 rad down at s = 0, 1.1 at 0.35, 0.8 at 0.6, 0.45 at 0.75, level at s = 1; the compatible
band reaches 0.35 so that drift stays in it): the level grip has the longest lever. The filled
bottle weighs 103-132 N over the fill range (a level grip lifts about 105-115 N, depending on
where the stand is, a pitched one about 132 N); at its light end nearly every grip lifts it, at its heavy end
only the pitched (compatible) grips do; a grip that cannot lift it tilts it in the cradle and
spills the spheres on the table. With the torque limits raised tenfold the level grip lifts and
pours like the pitched one.

The capacity TCI measures that cause: the vertical (left end-effector z) force capacity against the
mean filled weight, with the task's `load` "right" at `load_point` the bottle's centre (the weight
is an external load on the right hand, carried by the right arm's joints alone).

The grasps are welds, not friction holds, so the model turns off the noslip pass
(`noslip_iterations` = 0): with it an episode costs several times more.

Measured on tuning seeds (60000-61999 only; operator style): compatible 48/48 (61000-61015,
61600-61615 at fill 1.5-3.9; 61100-61115 at 1.0-3.9) and 60810 (a former knocked-over cup) passes;
compatible at the 8 corner combinations of the cup's and the stand's ranges (yaw at its extremes,
heaviest fill) 8/8; incompatible 4/16
(60610+, fill 1.0-3.9; 1/14 at 1.5-3.9); incompatible with tenfold torque limits at the heaviest
fill 8/8 (60700+); idle 0/5, random walk 0/5 (60400+); one compatible demonstration replayed on 2
other seeds each 3/20 (60300+, fill 1.5-3.9; 3/20 again at 1.0-3.9; 1/10 from 60320+), the
per-step mean of 10 demonstrations 0/4 and 0/2; mixed demonstrations (60500-60539, fill 1.0-3.9): 30
kept of 40, posture std
0.20, 0.27 of them with s > 0.5; 60540-60559: 13 kept of 20, std 0.27, 0.23 with s > 0.5;
60560-60579: 13 kept of 20, std 0.26, 0.38 with s > 0.5 (together 16 of 56 kept with s > 0.5). The retry
of the left grasp fired on
4 of 16 compatible episodes before the right waited for its touch and the left kept pressing while
closing; after, on none of 48.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch

from manidp.robot import DualArm
from manidp.sim.experts import Phase
from manidp.sim.ik import gripper_rotation, solve_ik
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.grasp import WeldGrasp

GRAVITY = 9.81
N_SPHERES = 12
WALL_SIDES = 8  # the bottle and the cup are polygonal tubes of box walls
SPHERE_RADIUS = 0.01  # m
DRAG = 20.0  # 1/s: the spheres' linear drag per unit mass (terminal speed g / DRAG = 0.49 m/s)
BOTTLE_INNER, BOTTLE_WALL, BOTTLE_HALF_LENGTH = 0.032, 0.006, 0.10  # m
BOTTLE_OUTER = BOTTLE_INNER + BOTTLE_WALL
BOTTLE_MASS = 9.5  # kg, the empty bottle
FILL_MASS = (1.0, 3.9)  # kg, all spheres together: the hidden difficulty
CUP_INNER, CUP_WALL, CUP_HALF_HEIGHT = 0.05, 0.006, 0.05  # m
BASE_THICKNESS = 0.02  # m, of the cup's and the bottle's bottoms (thin ones let fast spheres through)
CUP_OUTER = CUP_INNER + CUP_WALL
CUP_MASS = 0.6  # kg
CUP_BAND = 0.010  # m, thickness of the soft sleeve round the cup (the hand's grip on it)
CUP_PRESS = 0.010  # m, the left pad this far into the sleeve when grasping
CUP_TOUCH = 0.003  # m, the left pad this far into the sleeve once the cup is seen sliding
CUP_SLID = 0.005  # m, the cup's observed slide at which the left eases off
CUP_LIFTED = 0.05  # m: success needs the cup's bottom this far above the table
MOUTH_RAISE = math.radians(12.0)  # the bottle's axis rises toward the mouth by this at the start
POUR_TILT = math.radians(20.0)  # the axis falls toward the mouth by this when pouring
IN_CUP_FRACTION = 0.8
GRIP_OFFSET = 2 * PAD_RADIUS + BOTTLE_OUTER  # m, from the right end-effector site to the bottle's axis
# placement: the cup's centre (on the table), the bottle's centre in its cradle
CUP_AT = np.array([-0.05, 0.40])  # m, world x, y: the middle of the cup's range
CUP_RANGE = np.array([0.05, 0.10])  # m, half-ranges in x and y
CUP_YAW = math.radians(30.0)
STAND_AT = np.array([0.13, 0.50, 0.15])  # m, world: the bottle's centre in the cradle (middle of range)
STAND_RANGE = np.array([0.06, 0.06])  # m, half-ranges in x and y
STAND_YAW = math.radians(10.0)
POUR_AT = np.array([0.0, 0.42])  # m, world x, y: the left brings the cup 30 % of the way toward it
POUR_PULL = 0.3
CUP_POUR_Z = 0.22  # m, height of the cup's centre when pouring, for a cup that stood at CUP_AT's y
POUR_Z_SLOPE = 0.2  # the pouring height rises by this per metre the cup stood further in +y
LIFT_BY = 0.20  # m, the bottle's first lift above the cradle
MOUTH_ABOVE_RIM = 0.08  # m, the mouth's centre above the cup's rim when pouring
LIFT_FORCE = 150.0  # N, the expert's commanded upward force while lifting and carrying
POSTURE_KNOTS = (0.0, 0.35, 0.6, 0.75, 1.0)
PITCH_KNOTS = (1.2, 1.1, 0.8, 0.45, 0.0)  # rad: the right gripper pitched down about the bottle's axis
ABOVE_RIM = 0.09  # m, the left pad this far above its grasp height on the approach
RIGHT_TOUCH = 0.0045  # m: the right closes once its site is this near its grasp distance from the axis
CHECK_RAISE = 0.03  # m, the left hand's raise after closing, to check the cup follows it
CHECK_ROSE = 0.012  # m, the cup's rise that shows the left grasp held
STANDOFF = 0.04  # m, pads this far off their objects on approach
PRESS = 0.004  # m, pads this far into their objects' faces when grasping
CRADLE_HALF = np.array([0.008, 0.022, 0.07])  # m, each of the cradle's two slabs
CRADLE_BIT = 4  # the cradle collides with the bottle only
SPHERE_BIT = 8  # the spheres collide with each other and the bottle's and cup's walls only
RIGHT_NOMINAL = np.array([0.0, -0.55, 0.75, 0.2, 0.9, -0.2])  # rad: the right arm near its grasp


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by `angle` (rad) about the unit `axis` (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


# the right gripper level, pointing along world -x (toward the left arm)
GRIP_START = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
# the bottle's axis (toward the mouth) in that gripper's frame: along the gripper's y, raised
AXIS_IN_GRIP = np.array([0.0, math.cos(MOUTH_RAISE), math.sin(MOUTH_RAISE)])
# the bottle's frame (z = axis toward the mouth, x = from the axis away from the right arm, level)
# in the level gripper's frame
BOTTLE_IN_GRIP = np.stack([[1.0, 0.0, 0.0], np.cross(AXIS_IN_GRIP, [1.0, 0.0, 0.0]), AXIS_IN_GRIP], axis=1)


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot).reshape(-1))
    return q


def _polygon_walls(body, prefix: str, inner: float, wall: float, half_length: float, sides: int, **kw):
    """A tube of `sides` box walls around the body's z axis (inner radius `inner`, wall thickness)."""
    half_tangent = (inner + wall) * math.tan(math.pi / sides) + 0.001
    for i in range(sides):
        angle = 2 * math.pi * i / sides
        quat = np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])
        body.add_geom(
            name=f"{prefix}_wall{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[wall / 2, half_tangent, half_length],
            pos=[(inner + wall / 2) * math.cos(angle), (inner + wall / 2) * math.sin(angle), 0.0],
            quat=quat,
            condim=1,  # frictionless for the spheres (a contact takes the larger condim of its geoms)
            **kw,
        )


def pitch_of(s: float) -> float:
    """The right gripper's pitch about the bottle's axis (rad) at posture s (continuous)."""
    return float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))


class WaterPouring(Task):
    info = TaskInfo(
        name="water_pouring",
        coordination="asymmetric",
        representation="brm",
        directions=((0.0, 0.0, 1.0),),  # the lift: up in the left (level) end-effector frame
        kinds=("force",),
        demands=((BOTTLE_MASS + sum(FILL_MASS) / 2) * GRAVITY,),  # N, the mean filled bottle's weight
        episode_steps=172,
        difficulty=FILL_MASS,
        difficulty_name="fill mass of the bottle [kg]",
        object_state=(
            "cup centre (3) [m], bottle centre (3) [m], bottle axis toward the mouth (3), "
            "bottle x axis (3, across the axis), fraction of spheres in the cup (1)"
        ),
        description="grasp the cup with the left hand and lift it; grasp the heavy bottle with the right, "
        "lift it and pour its spheres into the cup",
        load="right",  # the bottle's weight loads the right arm alone, not the left
        load_point=(GRIP_OFFSET, 0.0, 0.0),  # at the bottle's centre, in the right end-effector frame
        loose_objects=("cup",),
        fixtures=("stand",),
        yaw_range=CUP_YAW,
    )

    def __init__(self) -> None:
        self.cup_grasp = WeldGrasp(
            "left_grasp",
            "left",
            "cup",
            (*(f"cup_wall{i}" for i in range(WALL_SIDES)), "cup_bottom", "cup_band"),
        )
        self.bottle_grasp = WeldGrasp(
            "right_grasp",
            "right",
            "bottle",
            (*(f"bottle_wall{i}" for i in range(WALL_SIDES)), "bottle_bottom"),
        )

    # ----------------------------------------------------------------- scene
    def add_objects(self, spec: mujoco.MjSpec) -> None:
        obj = {"contype": OBJECT_BIT, "conaffinity": OBJECT_BIT}
        cup = spec.worldbody.add_body(name="cup", pos=[CUP_AT[0], CUP_AT[1], 0.5])
        cup.add_freejoint(name="cup_joint")
        cup.mass, cup.ipos, cup.inertia, cup.explicitinertial = CUP_MASS, [0, 0, 0], [1e-3] * 3, True
        rgba_cup = [0.3, 0.5, 0.9, 1.0]
        walls = {"contype": OBJECT_BIT, "conaffinity": OBJECT_BIT | SPHERE_BIT}
        _polygon_walls(cup, "cup", CUP_INNER, CUP_WALL, CUP_HALF_HEIGHT, WALL_SIDES, rgba=rgba_cup, **walls)
        # a soft sleeve round the outside (a rubber grip): the pad sinks a few mm into it, so a grasp
        # of the free-standing cup keeps its contact under the operator's setpoint noise
        # (a solid cylinder round the walls: the spheres do not collide with it, see SPHERE_BIT)
        cup.add_geom(
            name="cup_band",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[CUP_OUTER + CUP_BAND, 0.8 * CUP_HALF_HEIGHT, 0],
            rgba=[0.2, 0.3, 0.6, 0.5],
            condim=3,
            solref=[0.04, 1.0],
            solmix=1e3,  # its contacts take its soft solref
            **obj,
        )
        cup.add_geom(
            name="cup_bottom",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[CUP_OUTER, BASE_THICKNESS / 2, 0],
            pos=[0, 0, -CUP_HALF_HEIGHT - BASE_THICKNESS / 2],
            rgba=rgba_cup,
            condim=3,  # stands on the table with friction; the spheres' contacts are frictionless anyway
            friction=[1.5, 0.005, 0.0001],
            **walls,
        )
        bottle = spec.worldbody.add_body(name="bottle", pos=[0.3, 0.3, 0.6])
        bottle.add_freejoint(name="bottle_joint")
        bottle.mass, bottle.ipos, bottle.explicitinertial = BOTTLE_MASS, [0, 0, 0], True
        r2, l2 = BOTTLE_OUTER**2, (2 * BOTTLE_HALF_LENGTH) ** 2
        bottle.inertia = BOTTLE_MASS * np.array([(3 * r2 + l2) / 12, (3 * r2 + l2) / 12, r2 / 2])
        rgba_bottle = [0.55, 0.35, 0.2, 0.6]
        bottle_bits = {"contype": OBJECT_BIT, "conaffinity": OBJECT_BIT | CRADLE_BIT | SPHERE_BIT}
        _polygon_walls(
            bottle,
            "bottle",
            BOTTLE_INNER,
            BOTTLE_WALL,
            BOTTLE_HALF_LENGTH,
            WALL_SIDES,
            rgba=rgba_bottle,
            **bottle_bits,
        )
        bottle.add_geom(
            name="bottle_bottom",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[BOTTLE_OUTER, BASE_THICKNESS / 2, 0],
            pos=[0, 0, -BOTTLE_HALF_LENGTH - BASE_THICKNESS / 2],
            rgba=rgba_bottle,
            condim=1,
            **bottle_bits,
        )
        bottle.add_site(name="bottle_mouth", pos=[0, 0, BOTTLE_HALF_LENGTH], size=[0.005, 0, 0])
        # the cradle: two slabs under the bottle's two lower side faces (at +-45 degrees from its
        # bottom face), in the bottle's frame at rest (its y axis points down); it touches the bottle only
        stand = spec.worldbody.add_body(name="stand", pos=[0.0, 0.0, 0.0])
        for k, angle in enumerate((math.pi / 4, 3 * math.pi / 4)):
            normal = np.array([math.cos(angle), math.sin(angle), 0.0])
            stand.add_geom(
                name=f"stand{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=CRADLE_HALF,
                pos=(BOTTLE_OUTER + CRADLE_HALF[0] + 0.0005) * normal,
                quat=[math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)],
                rgba=[0.6, 0.6, 0.55, 1],
                contype=CRADLE_BIT,
                conaffinity=CRADLE_BIT,
                condim=3,
                friction=[1.0, 0.005, 0.0001],
            )
        for i in range(N_SPHERES):
            # frictionless spheres (condim 1) like a liquid's parcels: no contact torques, so three
            # slide joints (no rotation) move them exactly as a free joint would, at half the cost
            ball = spec.worldbody.add_body(name=f"sphere{i}", pos=[0.0, 0.0, 0.0])
            for k, axis in enumerate(np.eye(3)):
                ball.add_joint(name=f"sphere{i}_{'xyz'[k]}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis)
            ball.mass, ball.ipos, ball.explicitinertial = 0.1, [0, 0, 0], True
            ball.inertia = [0.4 * 0.1 * SPHERE_RADIUS**2] * 3
            ball.add_geom(
                name=f"sphere{i}",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[SPHERE_RADIUS, 0, 0],
                rgba=[0.2, 0.6, 1.0, 1.0],
                condim=1,
                solref=[0.005, 1.0],  # stiff: a sphere falling at 1-2 m/s must not sink through a wall
                contype=SPHERE_BIT,
                conaffinity=SPHERE_BIT,
            )
        self.cup_grasp.add(spec)
        self.bottle_grasp.add(spec)
        # the grasps are welds: no friction-held grasp needs the costly noslip pass
        spec.option.noslip_iterations = 0

    def bind(self, model: mujoco.MjModel) -> None:
        self.cup_body = model.body("cup").id
        self.bottle_body = model.body("bottle").id
        self.stand_body = model.body("stand").id
        self.cup_qadr = model.jnt_qposadr[model.joint("cup_joint").id]
        self.bottle_qadr = model.jnt_qposadr[model.joint("bottle_joint").id]
        self.sphere_bodies = np.array([model.body(f"sphere{i}").id for i in range(N_SPHERES)])
        self.sphere_dofs = np.array(
            [model.jnt_dofadr[model.joint(f"sphere{i}_{a}").id] for i in range(N_SPHERES) for a in "xyz"]
        )
        self.sphere_qadr = np.array(
            [model.jnt_qposadr[model.joint(f"sphere{i}_x").id] for i in range(N_SPHERES)]
        )
        self.cup_grasp.bind(model)
        self.bottle_grasp.bind(model)

    # ----------------------------------------------------------------- episode
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self.cup_grasp.reset(data)
        self.bottle_grasp.reset(data)
        # the cup stands on the table
        xy = CUP_AT + rng.uniform(-1.0, 1.0, 2) * CUP_RANGE
        yaw = rng.uniform(-CUP_YAW, CUP_YAW)
        z = TABLE_TOP_Z + BASE_THICKNESS + CUP_HALF_HEIGHT + 0.0005
        data.qpos[self.cup_qadr : self.cup_qadr + 7] = [
            xy[0],
            xy[1],
            z,
            *_quat(axis_rotation([0, 0, 1], yaw)),
        ]
        # the cradle (a fixture) and the bottle in it
        centre = STAND_AT + np.array([*(rng.uniform(-1.0, 1.0, 2) * STAND_RANGE), 0.0])
        rot = axis_rotation([0, 0, 1], rng.uniform(-STAND_YAW, STAND_YAW)) @ GRIP_START @ BOTTLE_IN_GRIP
        quat = _quat(rot)
        model.body_pos[self.stand_body] = centre
        model.body_quat[self.stand_body] = quat
        data.qpos[self.bottle_qadr : self.bottle_qadr + 7] = [*centre, *quat]
        # spheres in rings of three near the closed end, in the lower part of the tube
        down = rot.T @ np.array([0.0, 0.0, -1.0])
        down[2] = 0.0
        down /= np.linalg.norm(down)
        side = np.cross([0.0, 0.0, 1.0], down)
        k = 0
        for layer in range((N_SPHERES + 2) // 3):
            zl = -BOTTLE_HALF_LENGTH + SPHERE_RADIUS + 0.002 + 0.0215 * layer
            for angle in (-1.0, 0.0, 1.0):
                if k == N_SPHERES:
                    break
                radial = 0.019 * (math.cos(angle) * down + math.sin(angle) * side)
                adr = self.sphere_qadr[k]
                data.qpos[adr : adr + 3] = centre + rot @ (radial + np.array([0.0, 0.0, zl]))
                k += 1

    def apply_difficulty(self, model: mujoco.MjModel, data: mujoco.MjData, value: float) -> None:
        m = float(value) / N_SPHERES
        model.body_mass[self.sphere_bodies] = m
        model.body_inertia[self.sphere_bodies] = 0.4 * m * SPHERE_RADIUS**2
        model.dof_damping[self.sphere_dofs] = m * DRAG

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.cup_grasp.update(model, data)
        self.bottle_grasp.update(model, data)

    def _in_cup(self, data: mujoco.MjData) -> np.ndarray:
        rot = data.xmat[self.cup_body].reshape(3, 3)
        local = (data.xpos[self.sphere_bodies] - data.xpos[self.cup_body]) @ rot
        radial = np.linalg.norm(local[:, :2], axis=1)
        return (radial < CUP_INNER) & (local[:, 2] > -CUP_HALF_HEIGHT) & (local[:, 2] < CUP_HALF_HEIGHT)

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        rot = data.xmat[self.bottle_body].reshape(3, 3)
        return np.concatenate(
            [
                data.xpos[self.cup_body],
                data.xpos[self.bottle_body],
                rot[:, 2],
                rot[:, 0],
                [self._in_cup(data).mean()],
            ]
        )

    def cup_lifted(self, data: mujoco.MjData) -> bool:
        bottom = data.xpos[self.cup_body][2] - CUP_HALF_HEIGHT - BASE_THICKNESS
        return bool(bottom > TABLE_TOP_Z + CUP_LIFTED)

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(self._in_cup(data).mean() >= IN_CUP_FRACTION and self.cup_lifted(data))

    # ----------------------------------------------------------------- expert
    def expert_phases(self, arm: DualArm, obs: dict, style) -> list[Phase]:
        """Both hands approach and press on their objects (re-planned from their observed poses),
        close (the grasps engage), then the left lifts the cup to its pouring point while the right
        lifts the bottle, carries its mouth above the cup's observed centre, tilts it and holds."""
        home = arm.home.numpy()
        left_base = (arm.chain.base[0] @ arm.chain.fixed[0, 0])[:3, 3].numpy()
        cup0 = np.asarray(obs["object_state"][:3], dtype=np.float64).copy()
        pour_xy = cup0[:2] + POUR_PULL * (POUR_AT - cup0[:2])
        pour_cup = np.array([pour_xy[0], pour_xy[1], CUP_POUR_Z + POUR_Z_SLOPE * (cup0[1] - CUP_AT[1])])

        def ik(side: int, site: np.ndarray, rot: np.ndarray, memo: dict, key: str, init=None) -> np.ndarray:
            """IK warm-started from the last solution (or from `init()`, else home, on the first call)."""
            if key not in memo:
                memo[key] = init() if init is not None else (home[:6] if side == 0 else home[7:13]).copy()
            target = torch.from_numpy(np.asarray(site, dtype=np.float64)), torch.from_numpy(rot)
            q, err = solve_ik(arm, side, *target, torch.from_numpy(memo[key]), iterations=30)
            if float(err) > 1e-4:  # a large move: keep iterating from there
                q, err = solve_ik(arm, side, *target, q, iterations=200)
            q = q.numpy()
            memo[key] = q
            return q

        def left_level(towards: np.ndarray) -> np.ndarray:
            rel = towards - left_base
            yaw = torch.tensor(math.atan2(rel[1], rel[0]), dtype=torch.float64)
            return gripper_rotation(0, yaw, torch.tensor(0.0, dtype=torch.float64)).numpy()

        def left_on_cup(state, gap: float, cup: np.ndarray | None = None, up: float = 0.0) -> np.ndarray:
            """Left setpoint: level pad `gap` off the near face (negative: into it) of the cup at
            `cup` (default: where it is observed now)."""
            cup = state.obs["object_state"][:3] if cup is None else cup
            rot = left_level(cup)
            pad = cup - rot[:, 0] * (CUP_OUTER + CUP_BAND + PAD_RADIUS + gap) + np.array([0.0, 0.0, up])
            return ik(0, pad - PAD_RADIUS * rot[:, 0], rot, state.memo, "left")

        def bottle_frame(os: np.ndarray) -> np.ndarray:
            z, x = os[6:9], os[9:12]
            return np.stack([x, np.cross(z, x), z], axis=1)

        def right_on_bottle(state, gap: float) -> np.ndarray:
            """Right setpoint: pad `gap` off the bottle's surface, orbiting its axis at the posture's
            pitch."""
            os = state.obs["object_state"]
            centre, rb = os[3:6], bottle_frame(os)
            pitch = pitch_of(state.s)

            def pose(p: float):
                rot = axis_rotation(rb[:, 2], p) @ rb @ BOTTLE_IN_GRIP.T
                return centre - (GRIP_OFFSET + gap) * rot[:, 0], rot

            def init() -> np.ndarray:
                """First solve: from a nominal grasping posture (from home the large rotation may
                end in the wrist-flipped solution)."""
                q, _ = solve_ik(
                    arm,
                    1,
                    *(torch.from_numpy(x) for x in pose(pitch)),
                    torch.from_numpy(RIGHT_NOMINAL),
                    iterations=300,
                )
                return q.numpy()

            return ik(1, *pose(pitch), state.memo, "right", init)

        def compose(left: np.ndarray, right: np.ndarray, lg: float, rg: float) -> np.ndarray:
            q = home.copy()
            q[:6], q[6], q[7:13], q[13] = left, lg, right, rg
            return q

        def approach_above(state):
            # the left comes in above the cup's rim (a hand swept in at the cup's height may knock it
            # over), then lowers beside it
            return compose(
                left_on_cup(state, STANDOFF, up=ABOVE_RIM), right_on_bottle(state, STANDOFF), 1.0, 1.0
            )

        def approach(state):
            return compose(left_on_cup(state, STANDOFF), right_on_bottle(state, STANDOFF), 1.0, 1.0)

        def left_press(state, key: str = "") -> np.ndarray:
            # the left presses on the cup's observed pose; once the cup is seen sliding (the pad
            # pushes it along the table) it eases off to a light touch, as an operator would
            cup = np.asarray(state.obs["object_state"][:3], dtype=np.float64)
            start = state.memo.setdefault(key + "press_cup", cup.copy())
            if np.linalg.norm(cup[:2] - start[:2]) > CUP_SLID:
                state.memo[key + "cup_slid"] = True
            depth = CUP_TOUCH if state.memo.get(key + "cup_slid") else CUP_PRESS
            return left_on_cup(state, -depth)

        def press(state):
            return compose(left_press(state), right_on_bottle(state, -PRESS), 1.0, 1.0)

        def close(state):
            if "closing" not in state.memo:  # hold where the pads pressed; the objects follow them
                state.memo["closing"] = press(state)
            q = state.memo["closing"].copy()
            # both keep their pads pressed on their objects' observed poses (a cup that rocks back,
            # a bottle that settles in its cradle stays touched)
            q[:6] = left_press(state)
            q[7:13] = right_on_bottle(state, -PRESS)
            q[6] = 0.0
            q[13] = 0.0 if right_on(state) else 1.0  # the right closes once its pad is seen on the bottle
            return q

        def right_on(state) -> bool:
            """Once the right site is seen (forward kinematics of the observed joints) within 4.5 mm
            of its grasp distance from the bottle's observed axis (latched)."""
            if not state.memo.get("right_on"):
                os = state.obs["object_state"]
                site = arm.fk(torch.from_numpy(np.asarray(state.obs["qpos"], dtype=np.float64)))[1].numpy()[
                    :3, 3
                ]
                v = site - os[3:6]
                radial = float(np.linalg.norm(v - np.dot(v, os[6:9]) * os[6:9]))
                state.memo["right_on"] = radial < GRIP_OFFSET + RIGHT_TOUCH
            return bool(state.memo["right_on"])

        def closed(state) -> bool:
            return bool(state.obs["qpos"][6] < 0.12 and state.obs["qpos"][13] < 0.12)

        # the check and the retry: the left raises its hand a little; if the cup does not rise with
        # it (the grasp missed: the cup slid or turned away as the pad closed), it opens, backs
        # off, and presses and closes again on the cup where it is now seen (the right holds the
        # closed bottle meanwhile). When the cup rose, these phases hold the raised hand.
        def test_left(state) -> np.ndarray:
            if "test_left" not in state.memo:
                q = state.memo["closing"]
                t_l = arm.fk(torch.from_numpy(np.asarray(state.obs["qpos"], dtype=np.float64)))[0].numpy()
                state.memo["test_cup"] = np.asarray(state.obs["object_state"][:3], dtype=np.float64).copy()
                raised = ik(
                    0, t_l[:3, 3] + np.array([0.0, 0.0, CHECK_RAISE]), t_l[:3, :3], state.memo, "left"
                )
                state.memo["test_left"] = raised
                state.memo["right_closed"] = q[7:13].copy()
            return state.memo["test_left"]

        def check(state):
            return compose(test_left(state), state.memo["closing"][7:13], 0.0, 0.0)

        def cup_rose(state) -> bool:
            test_left(state)
            return bool(state.obs["object_state"][2] - state.memo["test_cup"][2] > CHECK_ROSE)

        def retry(state) -> bool:
            if "retry" not in state.memo:
                state.memo["retry"] = not cup_rose(state)
            return bool(state.memo["retry"])

        def reopen(state):
            if not retry(state):
                return check(state)
            return compose(left_on_cup(state, STANDOFF), state.memo["closing"][7:13], 1.0, 0.0)

        def repress(state):
            if not retry(state):
                return check(state)
            return compose(left_press(state, "re"), state.memo["closing"][7:13], 1.0, 0.0)

        def reclose(state):
            if not retry(state):
                return check(state)
            if "reclosing" not in state.memo:
                state.memo["reclosing"] = repress(state)
            q = state.memo["reclosing"].copy()
            q[:6] = left_press(state, "re")
            q[6] = 0.0
            return q

        def left_closed(state) -> bool:
            return bool(state.obs["qpos"][6] < 0.12)

        def grasped(state) -> None:
            """Once: the objects' poses in their grippers' site frames, read from the observation."""
            if "cup_in_site" in state.memo:
                return
            os = state.obs["object_state"]
            t_l, t_r = (t.numpy() for t in arm.fk(torch.from_numpy(state.obs["qpos"])))
            state.memo["cup_in_site"] = t_l[:3, :3].T @ (os[:3] - t_l[:3, 3])
            state.memo["bottle_in_site"] = (
                t_r[:3, :3].T @ (os[3:6] - t_r[:3, 3]),
                t_r[:3, :3].T @ bottle_frame(os),
            )
            state.memo["bottle0"] = (os[3:6].copy(), bottle_frame(os))

        def left_carry(state) -> np.ndarray:
            rot = left_level(pour_cup)
            site = pour_cup - rot @ state.memo["cup_in_site"]
            return ik(0, site, rot, state.memo, "left")

        def right_hold_bottle(state, centre: np.ndarray, rb: np.ndarray) -> np.ndarray:
            """Right setpoint holding the bottle's centre at `centre` with frame `rb`, pushing up."""
            c_site, r_site = state.memo["bottle_in_site"]
            rot = rb @ r_site.T
            site = centre - rot @ c_site
            q = ik(1, site, rot, state.memo, "right")
            force = np.array([0.0, 0.0, LIFT_FORCE])
            wrench = np.concatenate([force, np.cross(centre - site, force)])
            jac = arm.jacobians(torch.from_numpy(np.concatenate([np.zeros(7), q, [0.0]])))[1].numpy()
            return q + (jac.T @ wrench) / np.asarray(ARM_KP)

        def lift(state):
            grasped(state)
            c0, rb0 = state.memo["bottle0"]
            right = right_hold_bottle(state, c0 + np.array([0.0, 0.0, LIFT_BY]), rb0)
            return compose(left_carry(state), right, 0.0, 0.0)

        def mouth_target(state) -> np.ndarray:
            cup = state.obs["object_state"][:3]
            return cup + np.array([0.0, 0.0, CUP_HALF_HEIGHT + MOUTH_ABOVE_RIM])

        def pour_pose(state, fraction: float):
            _, rb0 = state.memo["bottle0"]
            axis = rb0[:, 2]
            tilt_axis = np.cross([0.0, 0.0, 1.0], axis)
            tilt_axis /= np.linalg.norm(tilt_axis)
            angle = fraction * (math.asin(float(np.clip(axis[2], -1.0, 1.0))) + POUR_TILT)
            rb = axis_rotation(tilt_axis, angle) @ rb0
            return mouth_target(state) - BOTTLE_HALF_LENGTH * rb[:, 2], rb

        def carry(state):
            grasped(state)
            centre, rb = pour_pose(state, 0.0)
            return compose(left_carry(state), right_hold_bottle(state, centre, rb), 0.0, 0.0)

        def pour(state):
            grasped(state)
            centre, rb = pour_pose(state, 1.0)
            return compose(left_carry(state), right_hold_bottle(state, centre, rb), 0.0, 0.0)

        return [
            Phase("approach", 14, approach_above, correct=True),
            Phase("lower", 6, approach),
            Phase("press", 6, press),
            Phase("close", 8, close, until=closed, max_wait=10),
            Phase("check", 4, check, until=cup_rose, max_wait=3),
            Phase("reopen", 5, reopen),
            Phase("repress", 4, repress),
            Phase("reclose", 6, reclose, until=left_closed, max_wait=8),
            Phase("lift", 15, lift),
            Phase("carry", 16, carry),
            Phase("pour", 14, pour),
            Phase("hold", 14, pour),
        ]
