"""Box lifting (symmetric, BAM): both hands squeeze a heavy, slippery box from its sides and lift it.

The box (30 cm wide between the hands, 40 cm tall) stands on the table; the hands' flat palm pads
press its faces 0.30 m in front of the arms' first joints and 0.34 m above the table, where the
torque-limited arms' static force capacity along x (the line between the bases, their reach
direction) falls from about 550-670 N with level grippers to 210-240 N with steeply pitched ones
(pitch 1.0-1.4 rad). Each hand must press with at least m g / (2 mu), 260-360 N for the box's
mass m of 8-11 kg (the hidden difficulty) and mu = 0.15. The expert commands its squeeze as a
force (servo setpoints offset by Kp^-1 J^T f), so with a steep pitch the torque limits cut the
squeeze below what friction needs and the box stays down; with the torque limits raised tenfold
the steep expert lifts it too. At intermediate pitch (0.2-0.9 rad) the palms touch the faces on
an edge and the box tilts out of the grip: that range is neither compatible nor incompatible.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.sim.ik import place_hand
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks.base import Task, TaskInfo

HALF_SIZE = np.array([0.151, 0.06, 0.20])  # m, box half extents (x between the hands)
GRASP_Z = 0.34  # m above the table: where the expert presses the faces
FRICTION = 0.15
MEAN_MASS = 9.5  # kg, the middle of the difficulty range: the demand the TCI measures against
GRAVITY = 9.81
LIFT_HEIGHT = 0.06  # m above its start for success
# gripper pitch (rad) of the expert as a function of the posture s in [0, 1], piecewise linear:
# level hands (flush palms, high force capacity along x) for s <= 0.25, steep ones for s >= 0.75
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (-0.05, 0.12, 1.0, 1.4)
SQUEEZE_FORCE = 420.0  # N: the expert's commanded squeeze per hand (needed: m g / (2 mu), 262-360 N)
HOLD_FORCE = 30.0  # N: the expert's commanded upward force per hand
LIFT = 0.09  # m: how far the expert lifts (the box creeps about 1 cm in the pads)
REST_Z = TABLE_TOP_Z + HALF_SIZE[2]


class BoxLifting(Task):
    info = TaskInfo(
        name="box_lifting",
        coordination="symmetric",
        representation="bam",
        directions=((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        kinds=("force", "force"),
        # squeeze: both hands together m g / mu (each m g / (2 mu)); lift: m g; at the mean mass
        demands=(MEAN_MASS * GRAVITY / FRICTION, MEAN_MASS * GRAVITY),
        episode_steps=80,
        difficulty=(8.0, 11.0),
        difficulty_name="box mass [kg]",
        object_state="box position (3) [m] and orientation quaternion w, x, y, z (4)",
        description="squeeze the box between both hands along x and lift it by 6 cm",
        limit="torque",
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        body = spec.worldbody.add_body(name="box", pos=[0.0, 0.5, REST_Z])
        body.add_freejoint(name="box_joint")
        body.mass = 8.0
        body.ipos = [0.0, 0.0, 0.0]
        body.iquat = [1.0, 0.0, 0.0, 0.0]
        body.inertia = self._inertia(8.0)
        body.explicitinertial = True
        body.add_geom(
            name="box",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=HALF_SIZE,
            rgba=[0.3, 0.5, 0.8, 1.0],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=4,
            priority=1,  # its friction decides the pad contacts
            friction=[FRICTION, 0.005, 0.0001],
        )

    @staticmethod
    def _inertia(mass: float) -> np.ndarray:
        a, b, c = 2 * HALF_SIZE
        return mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])

    def bind(self, model: mujoco.MjModel) -> None:
        self.body = model.body("box").id
        self.qadr = model.jnt_qposadr[model.joint("box_joint").id]

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> float:
        mass = float(rng.uniform(*self.info.difficulty))
        model.body_mass[self.body] = mass
        model.body_inertia[self.body] = self._inertia(mass)
        x, y = rng.uniform(-0.01, 0.01), 0.5 + rng.uniform(-0.02, 0.02)
        data.qpos[self.qadr : self.qadr + 7] = [x, y, REST_Z, 1.0, 0.0, 0.0, 0.0]
        self.start_z = REST_Z
        return mass

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return data.qpos[self.qadr : self.qadr + 7].copy()

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(data.qpos[self.qadr + 2] - self.start_z > LIFT_HEIGHT)

    def expert_plan(self, arm, obs, s: float) -> list[tuple[int, np.ndarray]]:
        """Approach the box faces along x, squeeze, lift, hold; gripper pitch from s.

        The squeeze is commanded as a force: each hand's servo setpoint is the touching
        configuration plus Kp^-1 J^T f, so that the servos exert the joint torques J^T f of the
        wrench f = (inward SQUEEZE_FORCE, 0, HOLD_FORCE up), until the torque limits cut them.
        """
        centre = obs["object_state"][:3]
        pitch = float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))
        home = arm.home.numpy()
        out = [(0, obs["qpos"].copy())]
        q_prev = [torch.from_numpy(home[:6]), torch.from_numpy(home[7:13])]
        waypoints = (
            (20, 0.04, 0.0, False),
            (32, 0.0, 0.0, True),
            (60, 0.0, LIFT, True),
            (80, 0.0, LIFT, True),
        )
        for step, gap, lift, press in waypoints:
            q = home.copy()
            for side, sign in ((0, -1.0), (1, 1.0)):
                pad = centre + np.array(
                    [sign * (HALF_SIZE[0] + PAD_RADIUS + gap), 0.0, GRASP_Z - REST_Z + lift]
                )
                wrench = np.array([-sign * SQUEEZE_FORCE, 0.0, HOLD_FORCE, 0, 0, 0]) if press else None
                q_prev[side] = place_hand(arm, side, pad, pitch, q_prev[side], PAD_RADIUS, wrench, ARM_KP)
                q[7 * side : 7 * side + 6] = q_prev[side].numpy()
            q[6] = q[13] = 0.0
            out.append((step, q))
        return out
