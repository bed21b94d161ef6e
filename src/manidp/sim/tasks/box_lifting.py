"""Box lifting (symmetric, BAM): both hands squeeze a heavy, slippery box from its sides and lift it.

The box (30 cm wide between the hands, 40 cm tall) stands on the table; the hands press its faces
0.30 m in front of the arms' first joints and 0.28 m above the table, where the torque-limited
arms' static force capacity along x (the line between the bases, their reach direction) falls
from about 600-790 N with a near-horizontal gripper to 220-260 N with a steeply pitched one.
Each hand must press with at least m g / (2 mu); the mass m is the hidden difficulty.

STATUS: not yet a valid benchmark task. With the force-commanded squeeze of `expert_plan` the
box slips and tilts during the lift at every posture (see the README); the parameters below are
the current state of that tuning, not a validated design.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.sim.ik import gripper_rotation, solve_ik
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks.base import Task, TaskInfo

HALF_SIZE = np.array([0.151, 0.06, 0.20])  # m, box half extents (x between the hands)
GRASP_Z = 0.28  # m above the table: where the expert presses the faces
FRICTION = 0.15
LIFT_HEIGHT = 0.06  # m above its start for success
PITCH_RANGE = (0.0, 1.4)  # rad: gripper pitch of the expert at posture 0 (compatible) and 1
SQUEEZE_FORCE = 450.0  # N: the expert's commanded squeeze per hand (needed: m g / (2 mu))
HOLD_FORCE = 30.0  # N: the expert's commanded upward force per hand
LIFT = 0.08  # m: how far the expert lifts
REST_Z = TABLE_TOP_Z + HALF_SIZE[2]


class BoxLifting(Task):
    info = TaskInfo(
        name="box_lifting",
        coordination="symmetric",
        representation="bam",
        directions=((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        kinds=("force", "force"),
        episode_steps=80,
        difficulty=(9.0, 12.0),
        difficulty_name="box mass [kg]",
        object_state="box position (3) [m] and orientation quaternion w, x, y, z (4)",
        description="squeeze the box between both hands along x and lift it by 6 cm",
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
        pitch = PITCH_RANGE[0] + s * (PITCH_RANGE[1] - PITCH_RANGE[0])
        home = arm.home.numpy()
        bases = (arm.chain.base @ arm.chain.fixed[:, 0])[:, :3, 3].numpy()  # first joint of each arm
        kp_inv = 1.0 / torch.tensor(ARM_KP, dtype=torch.float64)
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
                offset = np.array([sign * (HALF_SIZE[0] + PAD_RADIUS + gap), 0.0, GRASP_Z - REST_Z + lift])
                pad = centre + offset
                rel = pad - bases[side]
                yaw = torch.tensor(
                    np.arctan2(rel[1], rel[0]) - (0.0 if side == 0 else np.pi), dtype=torch.float64
                )
                rot = gripper_rotation(side, yaw, torch.tensor(pitch, dtype=torch.float64))
                site = torch.from_numpy(pad) - PAD_RADIUS * rot[:, 0]
                sol, _ = solve_ik(arm, side, site, rot, q_prev[side])
                q_prev[side] = sol
                if press:
                    zeros = torch.zeros(6, dtype=torch.float64)
                    jac = arm.jacobians(torch.cat([sol, zeros] if side == 0 else [zeros, sol]))[side]
                    wrench = torch.tensor(
                        [-sign * SQUEEZE_FORCE, 0.0, HOLD_FORCE, 0, 0, 0], dtype=torch.float64
                    )
                    sol = sol + kp_inv * (jac.T @ wrench)
                q[7 * side : 7 * side + 6] = sol.numpy()
            q[6] = q[13] = 0.0
            out.append((step, q))
        return out
