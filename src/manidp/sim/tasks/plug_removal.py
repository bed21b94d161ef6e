"""Plug removal (asymmetric, BRM): the left hand holds a power strip, the right pulls a plug out of it.

The strip is held rigidly by the left gripper (a body attached to it). The plug sits on a slide
joint in the strip's far end, along the strip (the world x axis, toward the right arm), held by
friction loss: the holding force, 660-740 N, is the hidden difficulty. The right hand grasps the
plug only by closing its gripper on it while its pad touches the plug's end and barely moves
(`WeldGrasp`: a stiff weld made at the pose of that moment; a touch, a bump or a strike never
grasps), and must pull it 3 cm out against the holding force. The expert touches the end with an
open gripper, closes it, and commands a 700 N pull through its position servos (setpoint offset
Kp^-1 J^T f, plus 6 cm of travel), so the right arm's torque-limited force capacity toward its own
base decides, not the servo stiffness. Measured on seed 0 (pull travel after the episode): a level
right gripper (s <= 0.25) pulls the plug out up to about 780 N; pitched by 1.0-1.4 rad (s >= 0.75)
only up to about 580-640 N, its shoulder and wrist-angle joints on their torque limits; with the torque
limits raised tenfold the steep expert pulls it out at 800 N too. The bimanual coordination enters
through the left arm, which must hold the strip against the same force.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.sim.ik import place_hand
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS
from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.grasp import WeldGrasp
from manidp.sim.tasks.left_hold import HeldByLeftHand

STRIP_HALF = np.array([0.13, 0.04, 0.025])  # m
PLUG_HALF = np.array([0.03, 0.025, 0.02])  # m
PULL_OUT = 0.03  # m of slide travel for success
PULL_FORCE = 700.0  # N, the expert's commanded pull
CLOSE_STEP = 36  # the expert has closed its gripper on the plug
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (-0.05, 0.12, 1.0, 1.4)  # rad, the right gripper's pitch


class PlugRemoval(HeldByLeftHand, Task):
    info = TaskInfo(
        name="plug_removal",
        coordination="asymmetric",
        representation="brm",
        directions=((1.0, 0.0, 0.0),),
        kinds=("force",),
        demands=(700.0,),  # N, the middle of the holding-force range
        episode_steps=70,
        difficulty=(660.0, 740.0),
        difficulty_name="plug holding force [N]",
        object_state="plug position (3) [m], plug slide travel (1) [m], strip end position (3) [m]",
        description="hold the strip with the left hand, grasp the plug with the right and pull it 3 cm out",
        limit="torque",
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        self.grasp = WeldGrasp("right_grasp", "right", "plug", ("plug",))
        grip = spec.body("vx300s_left/gripper_link")
        site = next(s for s in grip.sites if s.name == "left/ee")
        strip_centre = site.pos + np.array([2 * PAD_RADIUS + STRIP_HALF[0], 0.0, 0.0])
        strip = grip.add_body(name="strip", pos=strip_centre)
        strip.add_geom(
            name="strip",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=STRIP_HALF,
            rgba=[0.9, 0.9, 0.85, 1],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            mass=0.3,
        )
        strip.add_site(name="strip_end", pos=[STRIP_HALF[0], 0.0, 0.0], size=[0.005, 0, 0])
        plug = strip.add_body(name="plug", pos=[STRIP_HALF[0] + PLUG_HALF[0] - 0.01, 0.0, 0.0])
        slide = plug.add_joint(
            name="plug_slide",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[1, 0, 0],
            range=[0.0, 0.06],
            frictionloss=300.0,
            damping=20.0,
        )
        slide.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        plug.mass, plug.ipos, plug.inertia, plug.explicitinertial = 1.0, [0, 0, 0], [1e-3] * 3, True
        plug.add_geom(
            name="plug",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=PLUG_HALF,
            rgba=[0.2, 0.2, 0.2, 1],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=4,
            friction=[1.0, 0.02, 0.001],
        )
        self.grasp.add(spec)

    def bind(self, model: mujoco.MjModel) -> None:
        self.plug_body = model.body("plug").id
        self.plug_geom = model.geom("plug").id
        joint = model.joint("plug_slide").id
        self.qadr, self.dof = model.jnt_qposadr[joint], model.jnt_dofadr[joint]
        self.grasp.bind(model)
        self.strip_end = model.site("strip_end").id

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> float:
        force = float(rng.uniform(*self.info.difficulty))
        model.dof_frictionloss[self.dof] = force
        self.grasp.reset(data)
        data.qpos[self.qadr] = 0.0
        return force

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.grasp.update(model, data)

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return np.concatenate(
            [data.xpos[self.plug_body], [data.qpos[self.qadr]], data.site_xpos[self.strip_end]]
        )

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(data.qpos[self.qadr] > PULL_OUT)

    def expert_plan(self, arm, obs, s: float) -> list[tuple[int, np.ndarray]]:
        """Left: hold still (resisting the pull). Right: approach the plug's end with an open gripper,
        touch it, close the gripper on it (grasp), pull 6 cm with PULL_FORCE."""
        pitch = float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))
        q0 = obs["qpos"].copy()
        plug = obs["object_state"][:3]
        end = plug + np.array(
            [PLUG_HALF[0] + PAD_RADIUS, 0.0, 0.0]
        )  # right pad centre touching the plug's end
        home = arm.home.numpy()
        left_hold = self.left_hold_setpoint(arm, q0, np.array([-PULL_FORCE, 0, 0, 0, 0, 0]))
        q_prev = torch.from_numpy(home[7:13])
        out = [(0, q0)]
        # (step, pad x offset from touching the end, right gripper opening, pull): approach open,
        # touch (the pad 5 mm into the end, standing still), close on the plug (grasp), pull
        plan = (
            (20, 0.04, 1.0, False),
            (30, -0.005, 1.0, False),
            (CLOSE_STEP, -0.005, 0.0, False),
            (55, 0.06, 0.0, True),
            (70, 0.06, 0.0, True),
        )
        for step, dx, opening, pull in plan:
            wrench = np.array([PULL_FORCE, 0, 0, 0, 0, 0]) if pull else None
            q_prev = place_hand(
                arm, 1, end + np.array([dx, 0.0, 0.0]), pitch, q_prev, PAD_RADIUS, wrench, ARM_KP
            )
            q = q0.copy()
            q[:6] = left_hold if pull else q0[:6]
            q[7:13] = q_prev.numpy()
            q[13] = opening
            out.append((step, q))
        return out
