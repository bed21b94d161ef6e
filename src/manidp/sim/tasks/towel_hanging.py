"""Towel hanging (symmetric, BAM): both hands hold a heavy wet towel by its top corners, lift it
and drape it over a bar.

The towel is a chain of `SLATS` rigid panels (0.40 m wide along x, 4 cm long, 1.2 cm thick; 0.32 m
in all) joined at their edges by damped hinges about x: a coarse cloth that folds only across its
length, which is all that draping over a bar parallel to x needs, and cheap to simulate (panels
with the hinges on their edges, not at their centres, so that friction on the bar cannot just spin
them). Its top panel is held at both ends from the start: one connect constraint per hand
(standing for the closed fingers' grip) ties each corner to the point between that gripper's
fingers. A hand lets go for good at the first command that opens its gripper past
`RELEASE_OPENING`; nothing ever grasps again, so no touch can. At the start the towel hangs from
the hands 0.13 m above the table, the lower part of it lying on the table.

The bar (a 3 cm thick rod along x, 0.28 m high at y = 0.52, jittered by 1-1.5 cm) stands in front
of the hands. The expert lifts the towel's top edge to 0.40 m, where the towel hangs free and its
whole weight is on the hands, carries it over the bar (the towel's lower part slides over the bar),
lowers it to the bar's height 12 cm beyond it and lets go: the top part falls on the far side and
the towel hangs over the bar. The towel's mass, 31-35 kg (the hidden difficulty; the benchmark's
arms are about ten times stronger than a real ViperX, and the towel is heavier in proportion),
loads each hand with 152-172 N straight down. The torque-limited elbow (59 N m) decides how much an
arm can lift there: with the gripper pitched steeply down (1.45-1.55 rad, the wrist above the
corner) its lever is about 0.29 m and an arm holds 196-237 N; with a level gripper (0-0.3 rad, the
wrist 0.15 m behind the corner) the lever is 0.46 m and an arm holds only 127-134 N. With a level
grip the elbows give way, the towel sinks and the hands pass below the bar, so the towel ends on
the table; with the torque limits raised tenfold the level expert hangs it too. The posture s maps
to the pitch: steep for s <= 0.25, level for s >= 0.75. Measured on seeds 10000+ (10 per s): the
expert succeeds always for s <= 0.2, 6 and 2 in 10 at s = 0.3 and 0.4 (pitch 1.3, 1.1: the band
that is neither), never for s = 0.5-0.8, and 2 in 10 at s = 0.9 (26% of 50 for s in [0.75, 1]).

Success: both corners released, the towel at rest (panel speeds below 5 cm/s) touching the bar,
off the table, its centre of mass below the bar's top and panels hanging at least `HANG_DEPTH`
below the bar's top on both sides of it.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.sim.ik import place_hand
from manidp.sim.scene import ARM_KP, OBJECT_BIT, TABLE_TOP_Z, gripper_to_fingers
from manidp.sim.tasks.base import Task, TaskInfo

SLATS = 8
SEGMENT = 0.04  # m: a panel's length, between its hinges
SLAT_HALF_THICKNESS = 0.006  # m
HALF_WIDTH = 0.20  # m: the towel spans x in [-0.2, 0.2]; the hands hold it at its ends
BAR_RADIUS = 0.015  # m
BAR_HALF_LENGTH = 0.32  # m
BAR_Y, BAR_Z = 0.52, 0.28  # m: the bar's axis (before jitter)
START_Y = 0.36  # m: the hands' y at the start
START_Z = TABLE_TOP_Z + SLAT_HALF_THICKNESS + 3 * SEGMENT  # m: top edge height at the start
LIFT_Z = 0.40  # m: the top edge's height while carried over the bar
FAR_Y = 0.12  # m beyond the bar's axis where the hands let go
RELEASE_DZ = 0.0  # m above the bar's axis where the hands let go
RELEASE_OPENING = 0.5  # a gripper commanded open beyond this lets go of its corner
HINGE_DAMPING = 1.0  # N m s / rad
TOWEL_FRICTION = 0.6
MEAN_MASS = 33.0  # kg, the middle of the difficulty range: the demand the TCI measures against
GRAVITY = 9.81
HANG_DEPTH = 0.06  # m below the bar's top, on both sides, for success
REST_SPEED = 0.05  # m/s
START_PITCH = 0.7  # rad: the start posture's gripper pitch (the expert then turns to its own)
# gripper pitch (rad) of the expert as a function of the posture s in [0, 1], piecewise linear:
# steep (wrist above the corner, high lifting capacity) for s <= 0.25, level for s >= 0.75
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (1.55, 1.45, 0.3, 0.0)


def _hand_point(side: int, y: float, z: float) -> np.ndarray:
    return np.array([(-1.0 if side == 0 else 1.0) * HALF_WIDTH, y, z])


class TowelHanging(Task):
    info = TaskInfo(
        name="towel_hanging",
        coordination="symmetric",
        representation="bam",
        directions=((0.0, 0.0, 1.0),),
        kinds=("force",),
        demands=(MEAN_MASS * GRAVITY,),  # N: both hands together lift the towel's weight
        episode_steps=80,
        difficulty=(31.0, 35.0),
        difficulty_name="towel mass [kg]",
        object_state=(
            "top edge centre (3) [m], towel centre of mass (3) [m], bar axis centre (3) [m], "
            "corners held (2) [0/1]"
        ),
        description="lift the towel held by its top corners, carry it over the bar and let it hang there",
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        bar = spec.worldbody.add_body(name="towel_bar", pos=[0.0, BAR_Y, BAR_Z], mocap=True)
        bar.add_geom(
            name="towel_bar",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[BAR_RADIUS, BAR_HALF_LENGTH, 0.0],
            quat=[np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0],  # along x
            rgba=[0.75, 0.75, 0.8, 1.0],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=3,
            friction=[TOWEL_FRICTION, 0.005, 0.0001],
        )
        for sign in (-1.0, 1.0):  # posts, for the eye only
            bar.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[0.01, BAR_Z / 2, 0.0],
                pos=[sign * BAR_HALF_LENGTH, 0.0, -BAR_Z / 2],
                rgba=[0.5, 0.5, 0.55, 1.0],
                contype=0,
                conaffinity=0,
            )
        parent = spec.worldbody
        mass = MEAN_MASS / SLATS
        for k in range(SLATS):
            body = parent.add_body(
                name=f"towel_{k}", pos=[0.0, START_Y, START_Z] if k == 0 else [0, 0, -SEGMENT]
            )
            if k == 0:
                body.add_freejoint(name="towel_free")
            else:
                body.add_joint(
                    name=f"towel_hinge_{k}",
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=[1.0, 0.0, 0.0],
                    damping=HINGE_DAMPING,
                    armature=1e-4,
                )
            body.mass, body.ipos, body.explicitinertial = mass, [0, 0, -SEGMENT / 2], True
            body.inertia = self._slat_inertia(mass)
            body.add_geom(
                name=f"towel_{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[HALF_WIDTH, SLAT_HALF_THICKNESS, SEGMENT / 2],
                pos=[0.0, 0.0, -SEGMENT / 2],
                rgba=[0.2, 0.45, 0.75, 1.0] if k % 2 else [0.25, 0.55, 0.85, 1.0],
                contype=OBJECT_BIT,
                conaffinity=OBJECT_BIT,
                condim=3,
                friction=[TOWEL_FRICTION, 0.005, 0.0001],
            )
            parent = body
        for side in ("left", "right"):
            for k in (0, 1):  # the part of the towel in the hand
                spec.add_exclude(bodyname1=f"vx300s_{side}/gripper_link", bodyname2=f"towel_{k}")
            spec.add_equality(
                name=f"{side}_corner",
                type=mujoco.mjtEq.mjEQ_CONNECT,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1=f"vx300s_{side}/gripper_link",
                name2="towel_0",
                active=True,
            )

    @staticmethod
    def _slat_inertia(mass: float) -> np.ndarray:
        w, t, h = 2 * HALF_WIDTH, 2 * SLAT_HALF_THICKNESS, SEGMENT
        return mass / 12.0 * np.array([t * t + h * h, w * w + h * h, w * w + t * t])

    def bind(self, model: mujoco.MjModel) -> None:
        self.slats = np.array([model.body(f"towel_{k}").id for k in range(SLATS)])
        self.slat_geoms = np.array([model.geom(f"towel_{k}").id for k in range(SLATS)])
        self.bar_body = model.body("towel_bar").id
        self.bar_mocap = model.body_mocapid[self.bar_body]
        self.bar_geom = model.geom("towel_bar").id
        self.free_qadr = model.jnt_qposadr[model.joint("towel_free").id]
        self.hinge_qadr = np.array(
            [model.jnt_qposadr[model.joint(f"towel_hinge_{k}").id] for k in range(1, SLATS)]
        )
        self.corners = np.array([model.equality(f"{side}_corner").id for side in ("left", "right")])
        for side, eq in zip(("left", "right"), self.corners, strict=True):
            # anchors: the point between the fingers (gripper frame) and the top slat's end (its
            # frame); set here because the compiler derives the second from the model's qpos0
            model.eq_data[eq, 0:3] = model.site_pos[model.site(f"{side}/ee").id]
            model.eq_data[eq, 3:6] = [(-1.0 if side == "left" else 1.0) * HALF_WIDTH, 0.0, 0.0]
        act_joint = [model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu)]
        self.finger_act = np.array([act_joint.index(f"vx300s_{s}/left_finger") for s in ("left", "right")])
        self.release_ctrl = gripper_to_fingers(RELEASE_OPENING)  # the left finger's slide command
        self.bar = np.array([0.0, BAR_Y, BAR_Z])

    def initial_arm_qpos(self, arm, rng: np.random.Generator) -> np.ndarray:
        home = arm.home.numpy()
        q = []
        for side in (0, 1):
            q_side = place_hand(
                arm,
                side,
                _hand_point(side, START_Y, START_Z),
                START_PITCH,
                torch.from_numpy(home[7 * side : 7 * side + 6]),
                0.0,
            )
            q.append(q_side.numpy())
        return np.concatenate(q)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> float:
        mass = float(rng.uniform(*self.info.difficulty))
        for body in self.slats:
            model.body_mass[body] = mass / SLATS
            model.body_inertia[body] = self._slat_inertia(mass / SLATS)
        self.bar = np.array([0.0, BAR_Y + rng.uniform(-0.015, 0.015), BAR_Z + rng.uniform(-0.01, 0.01)])
        data.mocap_pos[self.bar_mocap] = self.bar
        data.eq_active[self.corners] = 1
        # the top slat between the hands' grasp points, the towel hanging straight down to the table
        # and lying on it from there toward the arms' side (-y)
        data.qpos[self.free_qadr : self.free_qadr + 7] = [0.0, START_Y, START_Z, 1.0, 0.0, 0.0, 0.0]
        data.qpos[self.hinge_qadr] = 0.0
        data.qpos[self.hinge_qadr[2]] = -np.pi / 2  # the fourth slat's top edge is on the table
        return mass

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        for side in (0, 1):
            if data.eq_active[self.corners[side]] and data.ctrl[self.finger_act[side]] > self.release_ctrl:
                data.eq_active[self.corners[side]] = 0

    def _com(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        m = model.body_mass[self.slats]
        return (m[:, None] * data.xipos[self.slats]).sum(0) / m.sum()

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return np.concatenate(
            [
                data.xpos[self.slats[0]],
                self._com(model, data),
                self.bar,
                data.eq_active[self.corners].astype(float),
            ]
        )

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        if data.eq_active[self.corners].any():
            return False
        bar_top = self.bar[2] + BAR_RADIUS
        pos = data.geom_xpos[self.slat_geoms]
        vel = np.array([np.linalg.norm(data.cvel[b, 3:]) for b in self.slats])
        touching = any(
            {c.geom1, c.geom2} & {self.bar_geom} and {c.geom1, c.geom2} & set(self.slat_geoms.tolist())
            for c in data.contact[: data.ncon]
        )
        low = pos[:, 2] < bar_top - HANG_DEPTH
        near = low & (pos[:, 1] < self.bar[1])
        far = low & (pos[:, 1] > self.bar[1])
        return bool(
            touching
            and vel.max() < REST_SPEED
            and self._com(model, data)[2] < bar_top
            and near.any()
            and far.any()
            and pos[:, 2].min() > TABLE_TOP_Z + SEGMENT / 2 + 0.005
        )

    def expert_plan(self, arm, obs, s: float) -> list[tuple[int, np.ndarray]]:
        """Turn the grippers to the pitch of s, lift the top edge to LIFT_Z, carry it over the bar,
        lower it on the far side, open both grippers and back off.

        While the towel hangs from the hands each setpoint is offset by Kp^-1 J^T f with f the
        upward force of half the towel's mean weight, so the servos carry it without sagging (until
        their torque limits cut them)."""
        bar = obs["object_state"][6:9]
        pitch = float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))
        q0 = obs["qpos"].copy()
        q0[6] = q0[13] = 0.0  # keep the grippers closed on the corners
        hold = np.array([0.0, 0.0, MEAN_MASS * GRAVITY / 2, 0.0, 0.0, 0.0])
        far_y, release_z = bar[1] + FAR_Y, bar[2] + RELEASE_DZ
        waypoints = (  # step, y, z, load carried, gripper opening
            (10, START_Y, START_Z, False, 0.0),
            (30, START_Y + 0.03, LIFT_Z, True, 0.0),
            (50, far_y, LIFT_Z, True, 0.0),
            (56, far_y, release_z, True, 0.0),
            (58, far_y, release_z, True, 0.0),
            (61, far_y, release_z, True, 1.0),
            (68, far_y - 0.02, LIFT_Z, False, 1.0),
            (80, far_y - 0.02, LIFT_Z, False, 1.0),
        )
        q_prev = [torch.from_numpy(q0[:6]), torch.from_numpy(q0[7:13])]
        out = [(0, q0)]
        for step, y, z, loaded, opening in waypoints:
            q = q0.copy()
            for side in (0, 1):
                q_prev[side] = place_hand(
                    arm,
                    side,
                    _hand_point(side, y, z),
                    pitch,
                    q_prev[side],
                    0.0,
                    hold if loaded else None,
                    ARM_KP,
                )
                q[7 * side : 7 * side + 6] = q_prev[side].numpy()
            q[6] = q[13] = opening
            out.append((step, q))
        return out
