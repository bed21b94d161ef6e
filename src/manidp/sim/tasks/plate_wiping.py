"""Plate wiping (asymmetric, BRM): the left hand holds a plate up, the right wipes a dirt patch on it.

The plate hangs at the end of a 0.30 m handle held rigidly by the left gripper, its face vertical
and facing the right arm (its normal along world +x). The dirt patch is a
grid of cells; dirt comes off a cell as the right pad slides over it (faster than 2 cm/s) while
pressing with a normal force above a threshold, the hidden difficulty (drawn per episode), and the
cell is clean once the pad has slid `WIPE_DISTANCE` (5 mm) over it under that force: wiping is
rubbing, not a touch. (With a cell cleaned by any single instant of force and sliding, a random walk
of the setpoints cleaned the patch in 1 of 50 validation seeds, 10044: a strike of the pad spreads
its contact points over six of the eight cells but slides only 1.7-3.5 mm over them under force.
The compatible expert's force exceeds the threshold only in its peaks when the threshold is high,
so its strokes wipe its sixth-best cell by 5.4 mm at the least, usually 2-9 cm: the margin is thin
on both sides.) The
press is along world x, the right arm's reach direction 0.33 m in front of its first joint, where
its torque-limited force capacity depends on the gripper's pitch; the expert commands the press as
a force through its position servos and wipes back and forth along y. Success: at least
`CLEAN_FRACTION` of the cells cleaned.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.sim.ik import place_hand
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS
from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.left_hold import HeldByLeftHand

HANDLE_HALF = np.array([0.15, 0.02, 0.02])  # m
PLATE_HALF = np.array([0.01, 0.15, 0.10])  # m: thin along x, the face is y-z
CELLS = (4, 2)  # columns along y, rows along z
PATCH_HALF = np.array([0.10, 0.04])  # m, y and z half extents of the dirt patch
MIN_SPEED = 0.02  # m/s sliding speed for cleaning
WIPE_DISTANCE = 0.005  # m slid over a cell under the needed force to clean it
CLEAN_FRACTION = 0.75
PRESS_FORCE = 450.0  # N, the expert's commanded press
STROKE = 0.09  # m, half amplitude of the wiping strokes along y
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (-0.05, 0.12, 1.0, 1.4)  # rad, the right gripper's pitch
DIRT_RGBA = np.array([0.45, 0.3, 0.1, 1.0])
CLEAN_RGBA = np.array([0.9, 0.95, 1.0, 1.0])


class PlateWiping(HeldByLeftHand, Task):
    info = TaskInfo(
        name="plate_wiping",
        coordination="asymmetric",
        representation="brm",
        directions=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        kinds=("force", "velocity"),
        demands=(340.0, MIN_SPEED),  # N (the middle of the pressing-threshold range), m/s
        episode_steps=90,
        difficulty=(300.0, 380.0),
        difficulty_name="normal force needed to clean [N]",
        object_state="plate face centre (3) [m], cleaned fraction (1)",
        description="hold the plate with the left hand and wipe its dirt patch clean with the right",
        limit="torque",
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        grip = spec.body("vx300s_left/gripper_link")
        site = next(s for s in grip.sites if s.name == "left/ee")
        handle = grip.add_body(
            name="plate_handle", pos=site.pos + np.array([2 * PAD_RADIUS + HANDLE_HALF[0], 0, 0])
        )
        handle.add_geom(
            name="plate_handle",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=HANDLE_HALF,
            mass=0.2,
            rgba=[0.6, 0.6, 0.6, 1],
            contype=0,
            conaffinity=0,
        )
        plate = handle.add_body(name="plate", pos=[HANDLE_HALF[0] + PLATE_HALF[0], 0.0, 0.0])
        plate.add_geom(
            name="plate",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=PLATE_HALF,
            mass=0.5,
            rgba=[0.95, 0.95, 0.95, 1],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=3,
            priority=1,
            friction=[0.2, 0.005, 0.0001],
        )
        ny, nz = CELLS
        cy, cz = 2 * PATCH_HALF[0] / ny, 2 * PATCH_HALF[1] / nz
        for i in range(ny):
            for j in range(nz):
                plate.add_geom(
                    name=f"dirt_{i}_{j}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.0005, cy / 2 - 0.001, cz / 2 - 0.001],
                    pos=[
                        PLATE_HALF[0] + 0.0005,
                        -PATCH_HALF[0] + (i + 0.5) * cy,
                        -PATCH_HALF[1] + (j + 0.5) * cz,
                    ],
                    rgba=DIRT_RGBA,
                    contype=0,
                    conaffinity=0,
                    mass=0.0,
                )
        plate.add_site(name="plate_face", pos=[PLATE_HALF[0], 0.0, 0.0], size=[0.005, 0, 0])

    def bind(self, model: mujoco.MjModel) -> None:
        self.plate_body, self.plate_geom = model.body("plate").id, model.geom("plate").id
        self.pad = model.geom("right/pad").id
        self.face = model.site("plate_face").id
        ny, nz = CELLS
        self.cell_geoms = np.array([[model.geom(f"dirt_{i}_{j}").id for j in range(nz)] for i in range(ny)])
        self.cleaned = np.zeros(CELLS, dtype=bool)
        self.wiped = np.zeros(CELLS)  # m slid over each cell under the needed force
        self.threshold = self.info.difficulty[0]

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> float:
        self.threshold = float(rng.uniform(*self.info.difficulty))
        self.cleaned[:] = False
        self.wiped[:] = 0.0
        model.geom_rgba[self.cell_geoms.reshape(-1)] = DIRT_RGBA
        return self.threshold

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        pairs = data.contact.geom  # (ncon, 2): find the pad-plate contacts without a Python loop
        hits = np.flatnonzero(
            ((pairs[:, 0] == self.plate_geom) & (pairs[:, 1] == self.pad))
            | ((pairs[:, 0] == self.pad) & (pairs[:, 1] == self.plate_geom))
        )
        if len(hits) == 0:
            return
        force = np.zeros(6)
        total, points, normal = 0.0, [], None
        for k in hits:
            mujoco.mj_contactForce(model, data, int(k), force)
            total += force[0]
            points.append(data.contact.pos[k].copy())
            normal = data.contact.frame[k, :3].copy()
        if total < self.threshold:
            return
        # sliding speed of the pad over the plate, tangential to the contact
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_GEOM, self.pad, vel, 0)
        pad_v = vel[3:].copy()
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, self.plate_body, vel, 0)
        slide = pad_v - vel[3:]
        slide -= slide.dot(normal) * normal
        speed = float(np.linalg.norm(slide))
        if speed < MIN_SPEED:
            return
        # every cell under the contact patch (its corner points and their centre) is wiped by the
        # distance slid in this physics step, once per cell
        points.append(np.mean(points, axis=0))
        to_plate = data.xmat[self.plate_body].reshape(3, 3).T
        under = set()
        for point in points:
            local = to_plate @ (point - data.xpos[self.plate_body])
            i = int(np.floor((local[1] + PATCH_HALF[0]) / (2 * PATCH_HALF[0]) * CELLS[0]))
            j = int(np.floor((local[2] + PATCH_HALF[1]) / (2 * PATCH_HALF[1]) * CELLS[1]))
            if 0 <= i < CELLS[0] and 0 <= j < CELLS[1]:
                under.add((i, j))
        for i, j in under:
            self.wiped[i, j] += speed * model.opt.timestep
            if not self.cleaned[i, j] and self.wiped[i, j] >= WIPE_DISTANCE:
                self.cleaned[i, j] = True
                model.geom_rgba[self.cell_geoms[i, j]] = CLEAN_RGBA

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return np.concatenate([data.site_xpos[self.face], [self.cleaned.mean()]])

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(self.cleaned.mean() >= CLEAN_FRACTION)

    def expert_plan(self, arm, obs, s: float) -> list[tuple[int, np.ndarray]]:
        """Left: hold the plate still against the press. Right: approach the patch, press, wipe along y."""
        pitch = float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))
        q0 = obs["qpos"].copy()
        face = obs["object_state"][:3]
        home = arm.home.numpy()
        left_hold = self.left_hold_setpoint(arm, q0, np.array([PRESS_FORCE, 0, 0, 0, 0, 0]))
        q_prev = torch.from_numpy(home[7:13])
        out = [(0, q0)]
        touch = face + np.array([PAD_RADIUS, 0.0, 0.0])  # right pad centre touching the face
        plan = (
            (20, 0.04, -STROKE, False),
            (28, 0.0, -STROKE, True),
            (45, 0.0, STROKE, True),
            (62, 0.0, -STROKE, True),
            (79, 0.0, STROKE, True),
            (90, 0.04, STROKE, False),
        )
        for step, gap, y, press in plan:
            wrench = np.array([-PRESS_FORCE, 0, 0, 0, 0, 0]) if press else None
            target = touch + np.array([gap, y, 0.0])
            q_prev = place_hand(arm, 1, target, pitch, q_prev, PAD_RADIUS, wrench, ARM_KP)
            q = q0.copy()
            q[:6] = left_hold
            q[7:13] = q_prev.numpy()
            out.append((step, q))
        return out
