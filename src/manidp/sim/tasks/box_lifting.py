"""Box lifting (symmetric, BAM): both hands squeeze a heavy, slippery box from its sides and lift it.

The box (30 cm wide between the hands) stands on a pedestal, so that the hands press its faces
0.30 m in front of the arms' first joints and 0.28 m above the table. Each hand must press with a
normal force of at least m g / (2 mu) along the world x axis (the line between the arms' bases,
their reach direction). The box's mass m is the hidden difficulty and the pad-box friction mu is
low, so the squeeze needed (about 300-390 N) lies between the torque-limited arms' force capacity
along x with a near-horizontal gripper (about 500-800 N) and with a steeply pitched one (about
220-260 N): posture decides success through the joint torque limits.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.sim.ik import gripper_rotation, solve_ik
from manidp.sim.scene import OBJECT_BIT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks.base import Task, TaskInfo

HALF_SIZE = np.array([0.151, 0.06, 0.06])  # m, box half extents (x between the hands)
PEDESTAL_HALF = np.array([0.08, 0.08, 0.11])  # m; its top carries the box
FRICTION = 0.15
LIFT_HEIGHT = 0.06  # m above its start for success
PITCH_RANGE = (0.0, 1.4)  # rad: gripper pitch of the expert at posture 0 (compatible) and 1
SQUEEZE_DEPTH = 0.05  # m: how far past the box faces the expert aims its pads
REST_Z = TABLE_TOP_Z + 2 * PEDESTAL_HALF[2] + HALF_SIZE[2]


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
        description="squeeze the box between both hands along x and lift it off its pedestal by 6 cm",
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(
            name="pedestal",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=PEDESTAL_HALF,
            pos=[0.0, 0.5, TABLE_TOP_Z + PEDESTAL_HALF[2]],
            rgba=[0.55, 0.5, 0.45, 1.0],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
        )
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
        """Approach the box faces along x, squeeze, lift 10 cm, hold; gripper pitch from s."""
        centre = obs["object_state"][:3]
        pitch = PITCH_RANGE[0] + s * (PITCH_RANGE[1] - PITCH_RANGE[0])
        home = arm.home.numpy()
        bases = (arm.chain.base @ arm.chain.fixed[:, 0])[:, :3, 3].numpy()  # first joint of each arm
        out = [(0, obs["qpos"].copy())]
        q_prev = [torch.from_numpy(home[:6]), torch.from_numpy(home[7:13])]
        for step, gap, lift in (
            (20, 0.04, 0.0),
            (32, -SQUEEZE_DEPTH, 0.0),
            (60, -SQUEEZE_DEPTH, 0.10),
            (80, -SQUEEZE_DEPTH, 0.10),
        ):
            q = home.copy()
            for side, sign in ((0, -1.0), (1, 1.0)):
                pad = centre + np.array([sign * (HALF_SIZE[0] + PAD_RADIUS + gap), 0.0, lift])
                rel = pad - bases[side]
                yaw_world = np.arctan2(rel[1], rel[0])
                yaw = torch.tensor(yaw_world - (0.0 if side == 0 else np.pi), dtype=torch.float64)
                rot = gripper_rotation(side, yaw, torch.tensor(pitch, dtype=torch.float64))
                site = torch.from_numpy(pad) - PAD_RADIUS * rot[:, 0]
                sol, _ = solve_ik(arm, side, site, rot, q_prev[side])
                q_prev[side] = sol
                q[7 * side : 7 * side + 6] = sol.numpy()
            q[6] = q[13] = 0.0
            out.append((step, q))
        return out
