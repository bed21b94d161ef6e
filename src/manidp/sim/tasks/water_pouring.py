"""Water pouring (asymmetric, BRM): the left hand holds a cup, the right lifts a heavy bottle of spheres
and pours them into it.

Both objects are placed in the hands by the reset: bodies attached rigidly to the grippers, like the
plate and the strip of the other asymmetric tasks, so no grasp has to engage (opening a gripper
releases nothing). The bottle is a heavy stoneware tube (octagonal, inner radius 3.2 cm, 20 cm long,
`BOTTLE_MASS` = 10.5 kg) closed at one end, lying along world y in the right hand with its mouth
raised by 12 degrees, on a stand beside the cup. Inside it are `N_SPHERES` = 12 spheres of radius
1 cm, parcels of a viscous liquid: frictionless (condim 1, so three slide joints move them as a free
joint would), with linear drag (terminal speed 0.49 m/s); their total mass, the fill mass, 1.8-3.2 kg,
is the hidden difficulty. The cup (inner radius 5 cm, 10 cm deep) hangs on the left pad's face.

The expert spins the bottle about its own axis while it rests on the stand (the posture: the gripper
orbits the bottle, pitched down by 1.0-1.1 rad at the compatible end and level, 0-0.25 rad, at the
incompatible one; the bottle and its contents are the same whatever the spin), lifts it 23 cm with a
commanded force (servo setpoints offset by Kp^-1 J^T f), carries it over the cup and tilts it
mouth-down about the mouth (to 20 degrees below horizontal); the spheres slide out and drop into the
cup. Success: at least `IN_CUP_FRACTION` (10 of the 12) of the spheres inside the cup.

Why posture decides: the lift is a vertical force at the bottle's centre, and the right arm's elbow
(59 N m) carries it over the horizontal distance from the elbow to the load. With the gripper level
that lever is about 0.53 m, so the elbow's limit supports about 110-114 N (lift, carry and pour poses);
pitched down by 1.0-1.1 rad, 147-167 N. The filled bottle weighs 121-134 N: the level
("incompatible") grip cannot lift it off its stand, tilts it there and spills the spheres onto the
table; with the torque limits raised tenfold it lifts and pours like the pitched grip.

The capacity TCI measures that cause: the vertical (left end-effector z) force capacity against the
mean filled weight (127.5 N), with the task's `load` "right" at `load_point` the bottle's centre.
The weight is an external load on the right hand, not a force between the hands: a relative wrench
of the whole BRM would load the left arm's joints too (equal and opposite on the cup), and the
left arm's vertical capacity there (55-78 N, set by its elbow and wrist, the same in both postures)
would then bound the BRM's (the capacities combine as 1 / rho^2 = 1 / rho_l^2 + 1 / rho_r^2) and
squeeze the postures' contrast to 66 N against 58 N (TCI 0.49 against 0.41). The right columns of
J_rel at the bottle's centre (so that the joints carry the weight's moment about the site too)
give the guaranteed capacity of the right arm's torque-limit ellipsoid (a lower bound of what the
box of limits allows): about 120-127 N pitched and 95-114 N level; mean TCI 0.96 against 0.81 on the
50 validation seeds. Measured on 10 seeds per posture: success 1.0 for s <= 0.3 (pitch >= 0.93
rad), 0.5 at s = 0.4 (0.78 rad) and 0 for s >= 0.5 (<= 0.63 rad); the compatible expert's elbow
touches its limit only briefly (pushing the commanded 150 N while the bottle still rests on the
stand), the incompatible one's shoulder, elbow, forearm roll and wrist angle all saturate.

The objects are rigid parts of the hands, so the model turns off the noslip pass that friction-held
grasps need (`noslip_iterations` = 0): with it an episode costs several times more.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch

from manidp.robot import DualArm
from manidp.sim.ik import place_hand, solve_ik
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS
from manidp.sim.tasks.base import Task, TaskInfo

GRAVITY = 9.81
N_SPHERES = 12
WALL_SIDES = 8  # the bottle and the cup are polygonal tubes of box walls
SPHERE_RADIUS = 0.01  # m
DRAG = 20.0  # 1/s: the spheres' linear drag per unit mass (terminal speed g / DRAG = 0.49 m/s)
BOTTLE_INNER, BOTTLE_WALL, BOTTLE_HALF_LENGTH = 0.032, 0.006, 0.10  # m
BOTTLE_OUTER = BOTTLE_INNER + BOTTLE_WALL
BOTTLE_MASS = 10.5  # kg, the empty bottle
FILL_MASS = (1.8, 3.2)  # kg, all spheres together: the hidden difficulty
CUP_INNER, CUP_WALL, CUP_HALF_HEIGHT = 0.05, 0.006, 0.05  # m
BASE_THICKNESS = 0.02  # m, of the cup's and the bottle's bottoms (thin ones let fast spheres through)
CUP_OUTER = CUP_INNER + CUP_WALL
CUP_MASS = 0.3  # kg
MOUTH_RAISE = math.radians(12.0)  # the bottle's axis rises toward the mouth by this at the start
POUR_TILT = math.radians(20.0)  # the axis falls toward the mouth by this when pouring
IN_CUP_FRACTION = 0.8
GRIP_OFFSET = 2 * PAD_RADIUS + BOTTLE_OUTER  # m, from the right end-effector site to the bottle's axis
LEFT_HOLD = np.array([-0.05, 0.40, 0.28])  # m, world: the left pad centre (before jitter)
BOTTLE_START = np.array([0.12, 0.50, 0.15])  # m, world: the bottle's centre on its stand (before jitter)
LIFT_TO = 0.38  # m, height of the bottle's centre when carried
MOUTH_ABOVE_RIM = 0.06  # m, the mouth's centre above the cup's rim when pouring
LIFT_FORCE = 150.0  # N, the expert's commanded upward force while lifting and carrying
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (1.1, 1.0, 0.25, 0.0)  # rad: the right gripper pitched down about the bottle's axis
STAND_HALF = np.array([0.03, 0.07, 0.065])  # m


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by `angle` (rad) about the unit `axis` (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


# the right gripper at the start: level, pointing along world -x (toward the left arm)
GRIP_START = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
# the bottle's axis (toward the mouth) in the right gripper's frame: along the gripper's y, raised
AXIS_IN_GRIP = np.array([0.0, math.cos(MOUTH_RAISE), math.sin(MOUTH_RAISE)])
# the bottle's frame (z = axis toward the mouth, x = from the axis away from the gripper) in the
# gripper's frame
BOTTLE_IN_GRIP = np.stack([[1.0, 0.0, 0.0], np.cross(AXIS_IN_GRIP, [1.0, 0.0, 0.0]), AXIS_IN_GRIP], axis=1)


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
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=1,  # frictionless for the spheres (a contact takes the larger condim of its geoms)
            **kw,
        )


class WaterPouring(Task):
    info = TaskInfo(
        name="water_pouring",
        coordination="asymmetric",
        representation="brm",
        directions=((0.0, 0.0, 1.0),),  # the lift: up in the left (level) end-effector frame
        kinds=("force",),
        demands=((BOTTLE_MASS + sum(FILL_MASS) / 2) * GRAVITY,),  # N, the filled bottle's weight
        episode_steps=90,
        difficulty=FILL_MASS,
        difficulty_name="fill mass of the bottle [kg]",
        object_state=(
            "cup centre (3) [m], bottle centre (3) [m], bottle axis toward the mouth (3), "
            "fraction of spheres in the cup (1)"
        ),
        description="hold the cup with the left hand; lift the heavy bottle with the right and pour its "
        "spheres into the cup",
        load="right",  # the bottle's weight loads the right arm alone, not the left
        load_point=(GRIP_OFFSET, 0.0, 0.0),  # at the bottle's centre, in the right end-effector frame
    )

    def __init__(self) -> None:
        self._jitter = np.zeros(3)

    # ----------------------------------------------------------------- scene
    def add_objects(self, spec: mujoco.MjSpec) -> None:
        # look both sites up before adding bodies (a body looked up after an addition lists no sites)
        left, right = spec.body("vx300s_left/gripper_link"), spec.body("vx300s_right/gripper_link")
        left_site = next(s for s in left.sites if s.name == "left/ee").pos.copy()
        right_site = next(s for s in right.sites if s.name == "right/ee").pos.copy()
        cup = left.add_body(name="cup", pos=left_site + np.array([2 * PAD_RADIUS + CUP_OUTER, 0.0, 0.0]))
        cup.mass, cup.ipos, cup.inertia, cup.explicitinertial = CUP_MASS, [0, 0, 0], [1e-3] * 3, True
        rgba_cup = [0.3, 0.5, 0.9, 1.0]
        _polygon_walls(cup, "cup", CUP_INNER, CUP_WALL, CUP_HALF_HEIGHT, WALL_SIDES, rgba=rgba_cup)
        cup.add_geom(
            name="cup_bottom",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[CUP_OUTER, BASE_THICKNESS / 2, 0],
            pos=[0, 0, -CUP_HALF_HEIGHT - BASE_THICKNESS / 2],
            rgba=rgba_cup,
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=1,
        )
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, BOTTLE_IN_GRIP.reshape(-1))
        bottle = right.add_body(name="bottle", pos=right_site + np.array([GRIP_OFFSET, 0.0, 0.0]), quat=quat)
        bottle.mass, bottle.ipos, bottle.explicitinertial = BOTTLE_MASS, [0, 0, 0], True
        r2, l2 = BOTTLE_OUTER**2, (2 * BOTTLE_HALF_LENGTH) ** 2
        bottle.inertia = BOTTLE_MASS * np.array([(3 * r2 + l2) / 12, (3 * r2 + l2) / 12, r2 / 2])
        rgba_bottle = [0.55, 0.35, 0.2, 0.6]
        _polygon_walls(
            bottle, "bottle", BOTTLE_INNER, BOTTLE_WALL, BOTTLE_HALF_LENGTH, WALL_SIDES, rgba=rgba_bottle
        )
        bottle.add_geom(
            name="bottle_bottom",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[BOTTLE_OUTER, BASE_THICKNESS / 2, 0],
            pos=[0, 0, -BOTTLE_HALF_LENGTH - BASE_THICKNESS / 2],
            rgba=rgba_bottle,
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=1,
        )
        bottle.add_site(name="bottle_mouth", pos=[0, 0, BOTTLE_HALF_LENGTH], size=[0.005, 0, 0])
        stand = spec.worldbody.add_body(name="stand", pos=[0.0, 0.0, 0.0])
        stand.add_geom(
            name="stand",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=STAND_HALF,
            rgba=[0.6, 0.6, 0.55, 1],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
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
                contype=OBJECT_BIT,
                conaffinity=OBJECT_BIT,
                condim=1,
                solref=[0.005, 1.0],  # stiff: a sphere falling at 1-2 m/s must not sink through a wall
            )
        # the objects are rigid parts of the hands: no friction-held grasp needs the costly noslip pass
        spec.option.noslip_iterations = 0

    def bind(self, model: mujoco.MjModel) -> None:
        self.cup_body = model.body("cup").id
        self.bottle_body = model.body("bottle").id
        self.stand_body = model.body("stand").id
        self.sphere_bodies = np.array([model.body(f"sphere{i}").id for i in range(N_SPHERES)])
        self.sphere_dofs = np.array(
            [model.jnt_dofadr[model.joint(f"sphere{i}_{a}").id] for i in range(N_SPHERES) for a in "xyz"]
        )
        self.sphere_qadr = np.array(
            [model.jnt_qposadr[model.joint(f"sphere{i}_x").id] for i in range(N_SPHERES)]
        )

    # ----------------------------------------------------------------- episode
    def initial_arm_qpos(self, arm: DualArm, rng: np.random.Generator) -> np.ndarray:
        home = arm.home.numpy()
        hold = LEFT_HOLD + np.array([0.0, rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02)])
        left = place_hand(arm, 0, hold, 0.0, torch.from_numpy(home[:6]), PAD_RADIUS)
        self._jitter = np.array([rng.uniform(-0.015, 0.015), rng.uniform(-0.015, 0.015), 0.0])
        right = self._right_ik(arm, BOTTLE_START + self._jitter, GRIP_START, torch.from_numpy(home[7:13]))
        return np.concatenate([left.numpy(), right.numpy()])

    @staticmethod
    def _right_ik(
        arm: DualArm,
        centre: np.ndarray,
        grip: np.ndarray,
        q_start: torch.Tensor,
        wrench: np.ndarray | None = None,
        with_error: bool = False,
    ):
        """Right servo setpoint (6,) holding the bottle's centre at `centre` (world, m) with the gripper
        at rotation `grip` (3, 3); with `wrench` (6,) at the site offset by Kp^-1 J^T wrench;
        `with_error`: (setpoint, IK error) instead."""
        rot = torch.from_numpy(grip)
        site = torch.from_numpy(np.asarray(centre, dtype=np.float64) - GRIP_OFFSET * grip[:, 0])
        q, err = solve_ik(arm, 1, site, rot, q_start)
        if with_error:
            return q, float(err)
        if wrench is not None:
            jac = arm.jacobians(torch.cat([torch.zeros_like(q), q]))[1]
            q = q + (jac.T @ torch.as_tensor(wrench, dtype=torch.float64)) / torch.tensor(
                ARM_KP, dtype=torch.float64
            )
        return q

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> float:
        fill = float(rng.uniform(*self.info.difficulty))
        m = fill / N_SPHERES
        model.body_mass[self.sphere_bodies] = m
        model.body_inertia[self.sphere_bodies] = 0.4 * m * SPHERE_RADIUS**2
        model.dof_damping[self.sphere_dofs] = m * DRAG
        mujoco.mj_kinematics(model, data)
        # the stand under the bottle, its top parallel to the bottle's axis
        centre = data.xpos[self.bottle_body].copy()
        rot = data.xmat[self.bottle_body].reshape(3, 3)
        axis = rot[:, 2]
        normal = np.cross([1.0, 0.0, 0.0], axis)
        normal /= np.linalg.norm(normal)
        normal *= np.sign(normal[2])
        frame = np.stack([[1.0, 0.0, 0.0], np.cross(normal, [1.0, 0.0, 0.0]), normal], axis=1)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, frame.reshape(-1))
        model.body_pos[self.stand_body] = centre - (BOTTLE_OUTER + STAND_HALF[2] + 0.001) * normal
        model.body_quat[self.stand_body] = quat
        # spheres in rings of three near the closed end, in the lower part of the tube
        down = rot.T @ np.array([0.0, 0.0, -1.0])
        down[2] = 0.0
        down /= np.linalg.norm(down)
        side = np.cross([0.0, 0.0, 1.0], down)
        k = 0
        for layer in range((N_SPHERES + 2) // 3):
            z = -BOTTLE_HALF_LENGTH + SPHERE_RADIUS + 0.002 + 0.0215 * layer
            for angle in (-1.0, 0.0, 1.0):
                if k == N_SPHERES:
                    break
                radial = 0.019 * (math.cos(angle) * down + math.sin(angle) * side)
                local = radial + np.array([0.0, 0.0, z])
                adr = self.sphere_qadr[k]
                data.qpos[adr : adr + 3] = centre + rot @ local  # slide joints from the world origin
                k += 1
        return fill

    def _in_cup(self, data: mujoco.MjData) -> np.ndarray:
        rot = data.xmat[self.cup_body].reshape(3, 3)
        local = (data.xpos[self.sphere_bodies] - data.xpos[self.cup_body]) @ rot
        radial = np.linalg.norm(local[:, :2], axis=1)
        return (radial < CUP_INNER) & (local[:, 2] > -CUP_HALF_HEIGHT) & (local[:, 2] < CUP_HALF_HEIGHT)

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        axis = data.xmat[self.bottle_body].reshape(3, 3)[:, 2]
        return np.concatenate(
            [data.xpos[self.cup_body], data.xpos[self.bottle_body], axis, [self._in_cup(data).mean()]]
        )

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(self._in_cup(data).mean() >= IN_CUP_FRACTION)

    # ----------------------------------------------------------------- expert
    def expert_plan(self, arm, obs, s: float) -> list[tuple[int, np.ndarray]]:
        """Left: hold the cup still. Right: spin the bottle about its axis to the posture's pitch on
        the stand, lift it, carry it over the cup, tilt it mouth-down about the mouth and hold."""
        pitch = float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))
        q0 = obs["qpos"].copy()
        cup, centre, axis = obs["object_state"][:3], obs["object_state"][3:6], obs["object_state"][6:9]
        mouth = np.array([cup[0], cup[1], cup[2] + CUP_HALF_HEIGHT + MOUTH_ABOVE_RIM])
        tilt = MOUTH_RAISE + POUR_TILT
        # waypoints (step, bottle centre before the tilt, spin about the bottle's axis, tilt about
        # world x through the mouth, commanded lift)
        lifted = np.array([centre[0], centre[1], LIFT_TO])
        carried = mouth - BOTTLE_HALF_LENGTH * axis
        plan = (
            (0, centre, 0.0, 0.0, False),
            (12, centre, pitch, 0.0, True),
            (32, lifted, pitch, 0.0, True),
            (50, carried, pitch, 0.0, True),
            (68, carried, pitch, tilt, True),
            (90, carried, pitch, tilt, True),
        )
        home = torch.from_numpy(arm.home.numpy()[7:13])
        q_prev = torch.from_numpy(q0[7:13])
        out = [(0, q0)]
        for step, c, spin, tilt_angle, lift in plan[1:]:
            rot_tilt = axis_rotation([1.0, 0.0, 0.0], tilt_angle)
            grip = rot_tilt @ axis_rotation(axis, spin) @ GRIP_START
            where = mouth + rot_tilt @ (c - mouth)
            q_prev = self._nearest_ik(arm, where, grip, (q_prev, home))
            q_target = q_prev
            if lift:  # the load hangs at the bottle's centre: push up there (force and moment at the site)
                force = np.array([0.0, 0.0, LIFT_FORCE])
                wrench = np.concatenate([force, np.cross(GRIP_OFFSET * grip[:, 0], force)])
                q_target = self._right_ik(arm, where, grip, q_prev, wrench)
            q = q0.copy()
            q[7:13] = q_target.numpy()
            out.append((step, q))
        return out

    def _nearest_ik(self, arm: DualArm, where: np.ndarray, grip: np.ndarray, starts) -> torch.Tensor:
        """The converged IK solution nearest in joint space to the first of `starts` (from which
        each is tried; a large rotation from one start alone may converge elsewhere or not at all)."""
        best, best_cost = None, math.inf
        for start in starts:
            q, err = self._right_ik(arm, where, grip, start, with_error=True)
            cost = float((q - starts[0]).abs().sum()) + 1e3 * float(err > 1e-4)
            if cost < best_cost:
                best, best_cost = q, cost
        return best
