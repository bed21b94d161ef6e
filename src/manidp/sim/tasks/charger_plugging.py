"""Charger plugging (asymmetric, BRM): the left hand holds a socket, the right pushes a charger into it.

The socket (a 16 x 6 x 6 cm block, 0.25 kg, with a 14 mm square bore 5 cm deep, its mouth facing
the right arm) is held rigidly by the left gripper, the bore along the left gripper's x axis. The
charger (0.18 kg, an 8 mm square prong 5 cm long) hangs from the start from a pin between the right
gripper's fingers, so it needs no grasp that could engage by accident: while the gripper is open
it pivots freely about the finger axis and its weight keeps the prong level whatever the hand's
pitch; closing the gripper (opening commanded below 0.25, the pin turning slower than 1 rad/s)
locks the pin at its angle, opening it (above 0.5) frees it again. The tight fit is a sleeve on a
slide joint along the bore with friction loss, the hidden difficulty (450-550 N). It engages, a
weld of the charger to the sleeve at their pose of that moment, only when the prong's tip is in the
bore (within 3 mm of its axis, as the bore's walls allow, 0-5 cm inside the mouth, the prong within
0.15 rad of the axis) and moves slowly relative to it (under 6 cm/s); then the prong stops
colliding with the walls. A prong pressed on the socket's face beside the bore never engages: only
a deliberate, aligned push inserts it. Success: the fit pushed 2.5 cm in.

Posture: the expert brings the socket onto the line between the arms' first joints, hangs the
prong 4 cm in front of the mouth, enters it, closes the gripper and pushes, commanding the push as
a force through its position servos (setpoint offset Kp^-1 J^T f) while the left arm holds
against it. The right gripper's pitch sets the right arm's torque-limited force capacity toward the
left arm: measured at the pre-push posture (seed 10002), about 480 N with a level gripper (pitch
-0.05 to 0.12 rad) and 200-225 N with a steep one (1.0-1.4 rad); the relative (BRM) capacity along
the bore's axis in the left end-effector frame falls from about 310 N to 180-195 N. The expert
overcomes about 620-650 N of friction when level and 350-400 N when steep (there the right
shoulder and wrist-angle servos sit at their torque limits), so the 450-550 N fit separates the
two; with the arm torque limits raised tenfold the steep expert inserts the charger too.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.robot import DualArm
from manidp.sim.ik import place_hand
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS, gripper_to_fingers
from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.left_hold import HeldByLeftHand
from manidp.sim.tasks.welds import weld_at_current_pose

SOCKET_HALF = np.array([0.08, 0.03, 0.03])  # m, the socket block (x along the bore)
PRONG_HALF = np.array([0.025, 0.004, 0.004])  # m
# engagement of the fit: tip in the mouth, aligned, slow
ENGAGE_LATERAL = 0.003  # m
ENGAGE_AXIAL = (0.0, 0.05)  # m inside the mouth: anywhere in the bore
ENGAGE_ANGLE = 0.15  # rad
ENGAGE_SPEED = 0.06  # m/s
NEAR_MOUTH = 0.03  # m: beyond this distance of the tip from the mouth nothing can engage
# half width of the square bore: a prong can enter it only within ENGAGE_LATERAL of its axis
BORE_HALF = PRONG_HALF[1] + ENGAGE_LATERAL
BORE_DEPTH = ENGAGE_AXIAL[1]  # m
# stiff contacts for the socket and the charger: MuJoCo's default ones let a prong pressed on the
# socket's face with 500 N sink 1 cm into it and slip into the bore
CONTACT_SOLREF = (0.004, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
HOUSING_HALF = np.array([0.02, 0.02, 0.025])  # m
PRONG_DROP = 0.06  # m: the prong's axis hangs this far below the pin
PRONG_TIP = HOUSING_HALF[0] + 2 * PRONG_HALF[0]  # m: the tip's distance in front of the pin
DEPTH = 0.025  # m of fit travel for success
FIT_TRAVEL = 0.04  # m, the sleeve's range
SOCKET_MASS = 0.25  # kg
CHARGER_MASS = 0.18  # kg
FIT_FRICTION = 500.0  # N, the fit's friction in the compiled model (each episode draws its own)
# the grip: closed fingers (opening below GRIP_CLOSED, normalised) lock the pin, opening above
# GRIP_OPEN frees it
GRIP_CLOSED, GRIP_OPEN = 0.25, 0.5
GRIP_PIN_SPEED = 1.0  # rad/s: the pin locks only if it turns slower
PUSH_FORCE = 460.0  # N, the expert's commanded push
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (-0.05, 0.12, 1.0, 1.4)  # rad, the right gripper's pitch


class ChargerPlugging(HeldByLeftHand, Task):
    info = TaskInfo(
        name="charger_plugging",
        coordination="asymmetric",
        representation="brm",
        directions=((1.0, 0.0, 0.0),),
        kinds=("force",),
        demands=(500.0,),  # N, the middle of the insertion-friction range
        episode_steps=80,
        difficulty=(450.0, 550.0),
        difficulty_name="insertion friction [N]",
        object_state="prong tip position (3) [m], socket mouth position (3) [m], insertion depth (1) [m], "
        "fit engaged (1)",
        description="hold the socket with the left hand and push the charger's prong 2.5 cm into it with "
        "the right",
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        # look both grippers up first: once a body is added to one, MjSpec's name lookup
        # (mujoco 3.8) returns a wrong body for the other
        grips = [spec.body(f"vx300s_{side}/gripper_link") for side in ("left", "right")]
        sites = [
            np.array(next(s for s in g.sites if s.name == f"{side}/ee").pos)
            for g, side in zip(grips, ("left", "right"), strict=True)
        ]
        self._add_socket(grips[0], sites[0])
        self._add_charger(spec, grips[1], sites[1])
        spec.add_equality(
            name="charger_fit",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1="socket_sleeve",
            name2="charger",
            active=False,
            solref=[0.004, 1.0],
        )
        spec.add_equality(  # the closed gripper's hold on the charger: the pin locked at its angle
            name="charger_grip",
            type=mujoco.mjtEq.mjEQ_JOINT,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            name1="charger_pin",
            active=False,
            solref=[0.004, 1.0],
        )

    @staticmethod
    def _add_socket(grip: mujoco.MjsBody, site: np.ndarray) -> None:
        socket = grip.add_body(name="socket", pos=site + np.array([2 * PAD_RADIUS + SOCKET_HALF[0], 0, 0]))
        sx, sy, sz = SOCKET_HALF
        wall_x = sx - BORE_DEPTH / 2  # centre of the bore section along x
        side = (sy - BORE_HALF) / 2
        blocks = (  # (name, half size, centre): the back block and four walls around the bore
            ("back", [sx - BORE_DEPTH / 2, sy, sz], [-BORE_DEPTH / 2, 0, 0]),
            (
                "top",
                [BORE_DEPTH / 2, sy, (sz - BORE_HALF) / 2],
                [wall_x, 0, BORE_HALF + (sz - BORE_HALF) / 2],
            ),
            (
                "bottom",
                [BORE_DEPTH / 2, sy, (sz - BORE_HALF) / 2],
                [wall_x, 0, -BORE_HALF - (sz - BORE_HALF) / 2],
            ),
            ("left", [BORE_DEPTH / 2, side, BORE_HALF], [wall_x, BORE_HALF + side, 0]),
            ("right", [BORE_DEPTH / 2, side, BORE_HALF], [wall_x, -BORE_HALF - side, 0]),
        )
        for name, half, pos in blocks:
            socket.add_geom(
                name=f"socket_{name}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=half,
                pos=pos,
                rgba=[0.95, 0.95, 0.9, 1],
                contype=OBJECT_BIT,
                conaffinity=OBJECT_BIT,
                solref=CONTACT_SOLREF,
                solimp=CONTACT_SOLIMP,
            )
        # the scene's compiler takes no inertia from geoms of added bodies: set it explicitly
        socket.mass, socket.ipos, socket.explicitinertial = SOCKET_MASS, [0, 0, 0], True
        socket.inertia = _box_inertia(SOCKET_MASS, SOCKET_HALF)
        socket.add_site(name="socket_mouth", pos=[sx, 0.0, 0.0], size=[0.004, 0, 0])
        sleeve = socket.add_body(name="socket_sleeve", pos=[sx, 0.0, 0.0])
        fit = sleeve.add_joint(
            name="socket_fit",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[-1, 0, 0],  # positive travel goes into the bore
            range=[0.0, FIT_TRAVEL],
            frictionloss=FIT_FRICTION,
            damping=20.0,
            armature=1.0,  # kg: the fit's inertia along the bore, no weight on the left arm
        )
        fit.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        sleeve.mass, sleeve.ipos, sleeve.inertia, sleeve.explicitinertial = 0.01, [0, 0, 0], [1e-6] * 3, True

    @staticmethod
    def _add_charger(spec: mujoco.MjSpec, grip: mujoco.MjsBody, site: np.ndarray) -> None:
        charger = grip.add_body(name="charger", pos=site)
        # a pendulum about the pin, about critically damped: stiffness m g d about 0.1 N m/rad,
        # inertia about 7e-4 kg m^2
        charger.add_joint(name="charger_pin", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], damping=0.015)
        charger.mass, charger.ipos, charger.explicitinertial = CHARGER_MASS, [0, 0, -PRONG_DROP], True
        charger.inertia = _box_inertia(CHARGER_MASS, HOUSING_HALF)  # the housing carries the mass
        parts = (  # (name, half size, centre, collides)
            ("stem", [0.003, 0.003, PRONG_DROP / 2 - 0.01], [0, 0, -PRONG_DROP / 2 + 0.01], False),
            ("housing", HOUSING_HALF, [0, 0, -PRONG_DROP], True),
            ("prong", PRONG_HALF, [HOUSING_HALF[0] + PRONG_HALF[0], 0, -PRONG_DROP], True),
        )
        for name, half, pos, collides in parts:
            charger.add_geom(
                name=f"charger_{name}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=half,
                pos=pos,
                rgba=[0.15, 0.15, 0.15, 1] if name != "prong" else [0.8, 0.7, 0.3, 1],
                contype=OBJECT_BIT if collides else 0,
                conaffinity=OBJECT_BIT if collides else 0,
                solref=CONTACT_SOLREF,
                solimp=CONTACT_SOLIMP,
            )
        charger.add_site(name="charger_tip", pos=[PRONG_TIP, 0, -PRONG_DROP], size=[0.003, 0, 0])
        # the charger is part of the right hand: it never collides with the hand's own pad
        spec.add_exclude(bodyname1="vx300s_right/gripper_link", bodyname2="charger")

    def bind(self, model: mujoco.MjModel) -> None:
        self.weld = model.equality("charger_fit").id
        self.lock = model.equality("charger_grip").id
        finger = model.joint("vx300s_right/left_finger").id
        self.finger_act = next(i for i in range(model.nu) if model.actuator_trnid[i, 0] == finger)
        self._closed_ctrl, self._open_ctrl = gripper_to_fingers(GRIP_CLOSED), gripper_to_fingers(GRIP_OPEN)
        fit = model.joint("socket_fit").id
        self.fit_qadr, self.fit_dof = model.jnt_qposadr[fit], model.jnt_dofadr[fit]
        pin = model.joint("charger_pin").id
        self.pin_qadr, self.pin_dof = model.jnt_qposadr[pin], model.jnt_dofadr[pin]
        self.tip, self.mouth = model.site("charger_tip").id, model.site("socket_mouth").id
        self.charger, self.grip = model.body("charger").id, model.body("vx300s_right/gripper_link").id
        self.prong = model.geom("charger_prong").id
        self.prong_collision = (model.geom_contype[self.prong], model.geom_conaffinity[self.prong])
        self.engaged = False

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> float:
        friction = float(rng.uniform(*self.info.difficulty))
        model.dof_frictionloss[self.fit_dof] = friction
        data.eq_active[self.weld] = data.eq_active[self.lock] = 0
        model.geom_contype[self.prong], model.geom_conaffinity[self.prong] = self.prong_collision
        data.qpos[self.fit_qadr] = 0.0
        # hang the charger level: turn it about the pin (the gripper's y axis) by the t in
        # (-pi/2, pi/2) that makes its x axis, x cos t - z sin t in the gripper's axes, horizontal
        mujoco.mj_kinematics(model, data)
        rot = data.xmat[self.grip].reshape(3, 3)
        data.qpos[self.pin_qadr] = np.arctan(rot[2, 0] / rot[2, 2])
        self.engaged = False
        return friction

    def _tip_in_mouth(self, data: mujoco.MjData) -> tuple[np.ndarray, float]:
        """Tip position in the mouth frame (x out of the bore) and the prong's angle to the bore axis."""
        rot = data.site_xmat[self.mouth].reshape(3, 3)
        local = rot.T @ (data.site_xpos[self.tip] - data.site_xpos[self.mouth])
        prong = data.xmat[self.charger].reshape(3, 3)[:, 0]
        return local, float(np.arccos(np.clip(-prong @ rot[:, 0], -1.0, 1.0)))

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self._grip(model, data)
        if not self.engaged:
            self._engage_fit(model, data)

    def _grip(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Lock the pin while the right gripper is closed (if the pin turns slowly then), free it
        once the gripper opens again. The gripper's opening is read from its finger servo's
        setpoint: the fingers do not collide with task objects, their position only lags it."""
        finger = data.ctrl[self.finger_act]
        if data.eq_active[self.lock]:
            if finger > self._open_ctrl:
                data.eq_active[self.lock] = 0
        elif finger < self._closed_ctrl and abs(data.qvel[self.pin_dof]) < GRIP_PIN_SPEED:
            model.eq_data[self.lock, :5] = [data.qpos[self.pin_qadr], 0.0, 0.0, 0.0, 0.0]
            data.eq_active[self.lock] = 1

    def _engage_fit(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        gap = data.site_xpos[self.tip] - data.site_xpos[self.mouth]
        if gap @ gap > NEAR_MOUTH**2:  # far from the mouth: skip the full test
            return
        local, angle = self._tip_in_mouth(data)
        inside = -local[0]
        if not (
            ENGAGE_AXIAL[0] <= inside <= ENGAGE_AXIAL[1]
            and np.abs(local[1:]).max() <= ENGAGE_LATERAL
            and angle <= ENGAGE_ANGLE
        ):
            return
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, self.tip, vel, 0)
        tip_v = vel[3:].copy()
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, self.mouth, vel, 0)
        if np.linalg.norm(tip_v - vel[3:]) > ENGAGE_SPEED:
            return
        # the fit takes over from the bore's walls: the prong stops colliding with them
        weld_at_current_pose(model, data, self.weld)
        model.geom_contype[self.prong] = model.geom_conaffinity[self.prong] = 0
        self.engaged = True

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return np.concatenate(
            [
                data.site_xpos[self.tip],
                data.site_xpos[self.mouth],
                [data.qpos[self.fit_qadr], float(self.engaged)],
            ]
        )

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(data.qpos[self.fit_qadr] > DEPTH)

    def expert_plan(self, arm: DualArm, obs, s: float) -> list[tuple[int, np.ndarray]]:
        """Left: bring the socket onto the line between the arms' first joints, then hold it against
        the push. Right, gripper open (the charger hangs level): bring the prong 4 cm in front of
        the mouth, let it settle, enter the mouth; close the gripper; push 6 cm in."""
        pitch = float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))
        q0 = obs["qpos"].copy()
        home = arm.home.numpy()
        left_pose = arm.fk(torch.from_numpy(q0))[0].numpy()
        pad = left_pose[:3, 3] + PAD_RADIUS * left_pose[:3, 0]
        line_y = _base_y(arm)
        pad[1] = line_y
        left = place_hand(arm, 0, pad, 0.0, torch.from_numpy(q0[:6]), PAD_RADIUS).numpy()
        q_left = q0.copy()
        q_left[:6] = left
        hold = self.left_hold_setpoint(arm, q_left, np.array([PUSH_FORCE, 0, 0, 0, 0, 0]))
        mouth = obs["object_state"][3:6] + np.array([0.0, line_y - obs["object_state"][4], 0.0])
        # the pin (the right end-effector site) when the tip is at the mouth
        pin_at_mouth = mouth + np.array([PRONG_TIP, 0.0, PRONG_DROP])
        q_prev = torch.from_numpy(home[7:13])
        out = [(0, q0)]
        plan = (  # (step, target beyond the mouth along -x [m], gripper, push)
            (25, 0.04, 1.0, False),
            (32, 0.04, 1.0, False),
            (44, -0.004, 1.0, False),
            (48, -0.004, 0.0, False),
            (68, -0.06, 0.0, True),
            (80, -0.06, 0.0, True),
        )
        for step, dx, gripper, push in plan:
            wrench = np.array([-PUSH_FORCE, 0, 0, 0, 0, 0]) if push else None
            q_prev = place_hand(
                arm, 1, pin_at_mouth + np.array([dx, 0.0, 0.0]), pitch, q_prev, 0.0, wrench, ARM_KP
            )
            q = q0.copy()
            q[:6] = hold if push else left
            q[7:13], q[13] = q_prev.numpy(), gripper
            out.append((step, q))
        return out


def _base_y(arm: DualArm) -> float:
    """World y of the left arm's first joint (both arms' first joints lie on this line)."""
    return float((arm.chain.base[0] @ arm.chain.fixed[0, 0])[1, 3])


def _box_inertia(mass: float, half: np.ndarray) -> np.ndarray:
    """Principal moments (3,) [kg m^2] of a solid box of half extents `half` [m]."""
    a, b, c = 2 * np.asarray(half)
    return mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
