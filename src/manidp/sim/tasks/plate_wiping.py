"""Plate wiping (asymmetric, BRM): the left hand picks a plate up by its handle and holds it, the right
wipes a dirt strip on it.

The plate (its face vertical, 0.30 x 0.20 m) stands on its bottom edge on the table with a 0.24 m
handle sticking out toward the left arm, the handle's far end resting on a short leg: one free
body (nothing is attached to a hand at reset), placed per episode over +-6 cm in x and +-10 cm in
y with a yaw of +-25 deg about its centre (the handle's end then moves over about 12 x 40 cm).
The left gripper approaches the handle's end level and along the handle's axis, touches the end
with its palm pad and closes: only then does the grasp
(`WeldGrasp`) engage. It lifts the plate 0.20 m to a holding pose taken from where it grasped (x, y
drawn 30 % toward a nominal point, the gripper turned to point away from the arm's first joint),
and holds it against the press with a reaction force in its servo setpoints. The expert's IK for
the grasp falls back to a continuation from home (`_continued_ik`) where a warm start stalls; the
grasp approach was checked at all 27 corners and mid-points of the first, narrower range (+-6 cm,
+-15 deg; IK error < 0.2 mm), and the whole steady compatible expert at the hardest threshold
succeeds at the 8 corners (x, y, yaw extremes) of the present range and at 4 mid-points of its
edges (tuning seed 62900).

The dirt strip is a row of 8 cells (0.12 x 0.08 m); dirt comes off a cell as the right pad slides
over it (faster than 2 cm/s) while pressing with a normal force above a threshold, the hidden
difficulty (drawn per episode, never observed), and the cell is clean once the pad has slid
`WIPE_DISTANCE` (5 mm) over it under that force (every cell within the span of the pad's contact
points counts): wiping is rubbing, not a touch. The press is along
the plate's normal (near world x), the right arm's reach direction, where its torque-limited force
capacity depends on the gripper's pitch (the posture: s in [0, 1] -> pitch -0.05 .. 1.4 rad,
piecewise linear and continuous). The expert commands `PRESS_FORCE` (380 N) through its position
servos (Kp^-1 J^T f) and wipes back and forth along the face, every step re-planned from the
plate's observed pose. Success: at least `CLEAN_FRACTION` of the cells cleaned.

The demand: the threshold is drawn from 190-340 N (265 N x 0.72-1.28). Measured capacities (the
highest threshold one episode still cleans): about 350-590 N for s <= 0.5, 170-225 N for
s >= 0.75; so the compatible band clears the whole range with a margin of ~40 N at its worst
corner, the incompatible one only its easy end, and s in (0.5, 0.75) a good part of it. The range
is narrower than x0.6-1.4 because the incompatible capacity (~225 N) sits close to the compatible
one's floor (~350 N with the left's hold): a wider range would either fail compatible demos or let
the incompatible band pass too often. The deciding limit is the right arm's torque
(`TaskInfo.limit`): with torques x10 the incompatible expert cleans at the hardest threshold.
Measured on tuning seeds (operator style): compatible at the hardest threshold 30/30
(60260-60289); incompatible 5/24 (60300-60323); torque x10 8/8; idle 0/4, random walk 0/4; mixed
29/40 kept, posture std 0.27, 34 % with s > 0.5. The first validation (seeds 10000+, placement
+-6 cm x +-6 cm, yaw +-15 deg) failed one line: the per-step mean of 10 demonstrations cleaned on
7 of 20 seeds, since the palm still met the handle's end. The placement was widened to the present
range and rechecked on tuning seeds only: the mean of 10 demonstrations (61000-61009) cleans on
1/20 (61500-61519, 5/20 with the old range), single ones on other seeds 0/20, compatible 20/20
and incompatible 5/20 (62000-62019); it was then revalidated on fresh seeds (`seed_offset`).
An expert episode costs ~3-4 s of CPU on a loaded machine (half of it MuJoCo's own step).
The held plate is loaded by the press's moment about the grasp, so the strip is short along the
face (strokes +-4.5 cm) and the face slippery (friction 0.1): the left wrist then holds.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch

from manidp.sim.experts import Phase
from manidp.sim.ik import gripper_rotation, solve_ik
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS
from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.grasp import WeldGrasp

HANDLE_HALF = np.array([0.12, 0.02, 0.02])  # m
PLATE_HALF = np.array([0.01, 0.15, 0.10])  # m: thin along x, the face is y-z
LEG_HALF = np.array([0.01, 0.015, 0.04])  # m, under the handle, LEG_SETBACK from its end
LEG_SETBACK = 0.05  # m
FOOT_HALF = 0.003  # m, half height of the strip the plate stands on
FOOT_FRICTION = 1.2
FACE_FRICTION = 0.1  # the face is slippery: a stroke's drag on the held plate stays small
HANDLE_END = -(PLATE_HALF[0] + 2 * HANDLE_HALF[0])  # m, the handle's end along the plate's x
PLATE_AT = np.array([0.165, 0.5])  # m, world x, y of the plate's centre before the random offset
PLACE_HALF = np.array([0.06, 0.10])  # m, half ranges of the plate's x, y
YAW_HALF = math.radians(25.0)
LIFT = 0.20  # m, the left hand lifts the plate this much
# the holding pose's x, y is HOLD_AT + HOLD_GAIN * (grasp - HOLD_AT) [m]
HOLD_AT, HOLD_GAIN = np.array([-0.1, 0.5]), 0.3
LEFT_BASE = np.array([-0.469, 0.5])  # m, world x, y of the left arm's first joint
RIGHT_BASE = np.array([0.469, 0.5])
CELLS = (8, 1)  # columns along y, rows along z: a strip of dirt
PATCH_HALF = np.array([0.06, 0.04])  # m, y and z half extents of the dirt patch
MIN_SPEED = 0.02  # m/s sliding speed for cleaning
WIPE_DISTANCE = 0.005  # m slid over a cell under the needed force to clean it
CLEAN_FRACTION = 0.75
PRESS_FORCE = 380.0  # N, the expert's commanded press
STROKE = 0.045  # m, half amplitude of the wiping strokes along the face
ABOVE = 0.08  # m, the left pad comes down from this high above the approach point
APPROACH_GAP = 0.035  # m, left pad's distance from the handle's end before touching
TOUCH_DEPTH = 0.003  # m, the left pad's target past the handle's end when touching
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (-0.05, 0.06, 1.0, 1.4)  # rad, the right gripper's pitch
DIRT_RGBA = np.array([0.45, 0.3, 0.1, 1.0])
CLEAN_RGBA = np.array([0.9, 0.95, 1.0, 1.0])
RIGHT_START = np.array([0.34, 0.5, 0.26])  # m, the right pad's start, clear of the lifted plate
IK_ITERATIONS = 30
IK_TOL = 2e-4  # m and rad combined: 0.2 mm is well inside the servo's error
IK_RETRY_ABOVE, IK_RETRY_ITERATIONS, IK_CONTINUATION_STEPS = 0.005, 60, 6  # see _continued_ik
GRASP_SOLREF = (-1.0e5, -600.0)  # direct stiffness and damping of the grasp weld
GRASP_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)


def _yaw_of(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=np.float64), np.asarray(quat, dtype=np.float64))
    return out


def _site_target(
    side: int, pad_centre: np.ndarray, heading: float, pitch: float
) -> tuple[torch.Tensor, torch.Tensor]:
    yaw = torch.tensor(heading - (0.0 if side == 0 else math.pi), dtype=torch.float64)
    rot = gripper_rotation(side, yaw, torch.tensor(pitch, dtype=torch.float64))
    return torch.as_tensor(np.asarray(pad_centre), dtype=torch.float64) - PAD_RADIUS * rot[:, 0], rot


def _continued_ik(arm, side: int, pad_centre: np.ndarray, heading: float, pitch: float) -> torch.Tensor:
    """IK by continuation from home: first with the gripper pointing away from the arm's first joint
    (the easy heading), then turning it to `heading` in steps, each solve warm-started from the last
    (a direct solve from home can stall in a wrong branch at a heading well off the arm's plane)."""
    base = LEFT_BASE if side == 0 else RIGHT_BASE
    easy = math.atan2(pad_centre[1] - base[1], pad_centre[0] - base[0])
    turn = math.remainder(heading - easy, 2 * math.pi)
    q = arm.home[7 * side : 7 * side + 6].clone()
    for k in range(IK_CONTINUATION_STEPS + 1):
        site, rot = _site_target(side, pad_centre, easy + turn * k / IK_CONTINUATION_STEPS, pitch)
        q, _ = solve_ik(arm, side, site, rot, q, iterations=IK_RETRY_ITERATIONS, tol=IK_TOL)
    return q


def hand_setpoint(
    arm,
    side: int,
    pad_centre: np.ndarray,
    heading: float,
    pitch: float,
    q_start: np.ndarray,
    wrench: np.ndarray | None = None,
) -> np.ndarray:
    """Servo setpoint (6,) of arm `side` with its pad centre at `pad_centre` (world), the gripper's
    x axis pointing along the world azimuth `heading` and pitched down by `pitch` (rad); offset by
    Kp^-1 J^T wrench when a wrench (6,) is given (a force command through the position servos)."""
    site, rot = _site_target(side, pad_centre, heading, pitch)
    start = torch.from_numpy(np.asarray(q_start))
    q, err = solve_ik(arm, side, site, rot, start, iterations=IK_ITERATIONS, tol=IK_TOL)
    if float(err) > IK_RETRY_ABOVE:  # the warm start led astray: walk the heading in from the easy one
        q = _continued_ik(arm, side, pad_centre, heading, pitch)
    if wrench is not None:
        zeros = torch.zeros_like(q)
        jac = arm.jacobians(torch.cat([q, zeros] if side == 0 else [zeros, q]))[side]
        q = q + (jac.T @ torch.as_tensor(wrench, dtype=torch.float64)) / torch.tensor(
            ARM_KP, dtype=torch.float64
        )
    return q.numpy()


class PlateWiping(Task):
    info = TaskInfo(
        name="plate_wiping",
        coordination="asymmetric",
        representation="brm",
        directions=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        kinds=("force", "velocity"),
        demands=(265.0, MIN_SPEED),  # N (the middle of the pressing-threshold range), m/s
        episode_steps=230,  # ~1.35 x (150 nominal phase steps + 20 of waits)
        difficulty=(190.0, 340.0),  # N, see the module docstring
        difficulty_name="normal force needed to clean [N]",
        object_state="plate face centre (3) [m], plate quaternion w x y z (4), cleaned fraction (1)",
        description="lift the plate by its handle with the left hand, wipe its dirt patch with the right",
        limit="torque",
        fixtures=("plate",),
        yaw_range=YAW_HALF,
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        self.grasp = WeldGrasp("left_grasp", "left", "plate", ("plate_handle",), solref=GRASP_SOLREF)
        plate = spec.worldbody.add_body(name="plate", pos=[PLATE_AT[0], PLATE_AT[1], PLATE_HALF[2]])
        plate.add_freejoint(name="plate_joint")
        # the scene does not take inertia from geoms: the plate, handle and leg's (0.5, 0.2, 0.05 kg)
        plate.mass, plate.ipos, plate.inertia = 0.75, [-0.05, 0.0, -0.004], [0.006, 0.009, 0.011]
        plate.explicitinertial = True
        common = dict(contype=OBJECT_BIT, conaffinity=OBJECT_BIT, condim=3)
        plate.add_geom(
            name="plate",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=PLATE_HALF,
            mass=0.5,
            rgba=[0.95, 0.95, 0.95, 1],
            priority=1,
            friction=[FACE_FRICTION, 0.005, 0.0001],
            **common,
        )
        plate.add_geom(
            name="plate_handle",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=HANDLE_HALF,
            pos=[-(PLATE_HALF[0] + HANDLE_HALF[0]), 0.0, 0.0],
            mass=0.2,
            rgba=[0.6, 0.6, 0.6, 1],
            **common,
        )
        plate.add_geom(  # the plate stands on this strip: grippy on the table, unlike the face
            name="plate_foot",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[PLATE_HALF[0], PLATE_HALF[1], FOOT_HALF],
            pos=[0.0, 0.0, -PLATE_HALF[2] + FOOT_HALF - 0.001],
            mass=0.0,
            rgba=[0.5, 0.5, 0.5, 1],
            priority=2,
            friction=[FOOT_FRICTION, 0.005, 0.0001],
            **common,
        )
        plate.add_geom(
            name="plate_leg",
            priority=2,
            friction=[FOOT_FRICTION, 0.005, 0.0001],
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=LEG_HALF,
            pos=[HANDLE_END + LEG_SETBACK, 0.0, -HANDLE_HALF[2] - LEG_HALF[2] - 0.001],
            mass=0.05,
            rgba=[0.5, 0.5, 0.5, 1],
            **common,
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
        self.grasp.add(spec)
        # a hard grasp: the weld's stiffness acts through the plate's small inertia, so the press's
        # moments about the hand (up to ~40 N m) would twist a softer one
        next(e for e in spec.equalities if e.name == "left_grasp").solimp = list(GRASP_SOLIMP)

    def bind(self, model: mujoco.MjModel) -> None:
        self.plate_body, self.plate_geom = model.body("plate").id, model.geom("plate").id
        self.qadr = model.jnt_qposadr[model.joint("plate_joint").id]
        self.pad = model.geom("right/pad").id
        self.left_pad = model.geom("left/pad").id
        self.face = model.site("plate_face").id
        self.grasp.bind(model)
        ny, nz = CELLS
        self.cell_geoms = np.array([[model.geom(f"dirt_{i}_{j}").id for j in range(nz)] for i in range(ny)])
        self.cleaned = np.zeros(CELLS, dtype=bool)
        self.wiped = np.zeros(CELLS)  # m slid over each cell under the needed force
        self.threshold = float(np.mean(self.info.difficulty))

    def initial_arm_qpos(self, arm, rng: np.random.Generator) -> np.ndarray:
        """Left at home; right pulled back and up, clear of the plate as it is lifted."""
        home = arm.home.numpy()
        right = hand_setpoint(arm, 1, RIGHT_START, math.pi, 0.3, home[7:13])
        return np.concatenate([home[:6], right])

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        x, y = PLATE_AT + rng.uniform(-PLACE_HALF, PLACE_HALF)
        yaw = float(rng.uniform(-YAW_HALF, YAW_HALF))
        data.qpos[self.qadr : self.qadr + 7] = [
            x,
            y,
            PLATE_HALF[2] + 0.001,
            math.cos(yaw / 2),
            0,
            0,
            math.sin(yaw / 2),
        ]
        self.grasp.reset(data)
        self.cleaned[:] = False
        self.wiped[:] = 0.0
        model.geom_rgba[self.cell_geoms.reshape(-1)] = DIRT_RGBA

    def apply_difficulty(self, model: mujoco.MjModel, data: mujoco.MjData, value: float) -> None:
        self.threshold = float(value)

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        pairs = data.contact.geom  # (ncon, 2): find the pad-plate contacts without a Python loop
        if self.grasp.active(data) or (pairs == self.left_pad).any():
            self.grasp.update(model, data)
        else:  # what update does without a touch (its contact scan is the episode's costliest part)
            self.grasp.reset(data)
        if len(pairs) == 0:
            return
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
        # every cell under the contact patch (the span of its contact points along the face and up
        # it) is wiped by the distance slid in this physics step, once per cell
        to_plate = data.xmat[self.plate_body].reshape(3, 3).T
        local = (np.asarray(points) - data.xpos[self.plate_body]) @ to_plate.T
        spans = []
        for axis in (0, 1):  # along the face (columns), up it (rows)
            ends = np.floor((local[:, axis + 1] + PATCH_HALF[axis]) / (2 * PATCH_HALF[axis]) * CELLS[axis])
            spans.append(range(max(int(ends.min()), 0), min(int(ends.max()), CELLS[axis] - 1) + 1))
        under = [(i, j) for i in spans[0] for j in spans[1]]
        for i, j in under:
            self.wiped[i, j] += speed * model.opt.timestep
            if not self.cleaned[i, j] and self.wiped[i, j] >= WIPE_DISTANCE:
                self.cleaned[i, j] = True
                model.geom_rgba[self.cell_geoms[i, j]] = CLEAN_RGBA

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        quat = data.qpos[self.qadr + 3 : self.qadr + 7]
        return np.concatenate([data.site_xpos[self.face], quat, [self.cleaned.mean()]])

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(self.cleaned.mean() >= CLEAN_FRACTION)

    # ----------------------------------------------------------------- expert
    def expert_phases(self, arm, obs: dict, style) -> list[Phase]:
        """Left: approach the handle's end level and along its axis, touch it, close (grasp), lift
        0.20 m and hold against the press. Right (from the lift on): approach the patch's near end,
        press PRESS_FORCE along the plate's normal and wipe four strokes along the face, all
        re-planned from the plate's observed pose; then back off."""
        home = arm.home.numpy()
        q0 = np.asarray(obs["qpos"], dtype=np.float64).copy()
        memo_left, memo_right = "left_q", "right_q"

        def plate_frame(o: dict) -> tuple[np.ndarray, np.ndarray, float]:
            """(face centre, face normal (horizontal unit), heading of the normal) observed now."""
            state = o["object_state"]
            normal = _rotate(state[3:7], np.array([1.0, 0.0, 0.0]))
            normal[2] = 0.0
            normal /= np.linalg.norm(normal)
            return state[:3], normal, float(math.atan2(normal[1], normal[0]))

        def left_pad(st, gap: float) -> tuple[np.ndarray, float]:
            face, normal, heading = plate_frame(st.obs)
            end = face + (HANDLE_END - PLATE_HALF[0]) * normal
            return end - (PAD_RADIUS + gap) * normal, heading

        def left_ik(st, pad, heading, wrench=None) -> np.ndarray:
            q = hand_setpoint(arm, 0, pad, heading, 0.0, st.memo.get(memo_left, q0[:6]), None)
            st.memo[memo_left] = q
            if wrench is None:
                return q
            zeros = torch.zeros(6, dtype=torch.float64)
            jac = arm.jacobians(torch.cat([torch.from_numpy(q), zeros]))[0]
            return q + (jac.T @ torch.as_tensor(wrench)).numpy() / np.asarray(ARM_KP)

        def right_rest(st) -> np.ndarray:
            return st.memo.get("right_rest", q0[7:13])

        def compose(left: np.ndarray, left_open: float, right: np.ndarray, right_open: float) -> np.ndarray:
            out = np.empty(14)
            out[:6], out[6], out[7:13], out[13] = left, left_open, right, right_open
            return out

        def above(st) -> np.ndarray:
            pad, heading = left_pad(st, APPROACH_GAP)
            return compose(left_ik(st, pad + np.array([0.0, 0.0, ABOVE]), heading), 1.0, right_rest(st), 1.0)

        def approach(st) -> np.ndarray:
            pad, heading = left_pad(st, APPROACH_GAP)
            return compose(left_ik(st, pad, heading), 1.0, right_rest(st), 1.0)

        def touch(st) -> np.ndarray:
            """The pad TOUCH_DEPTH past the handle's end as observed now: it follows the plate if
            the touch pushes it along the table."""
            pad, heading = left_pad(st, -TOUCH_DEPTH)
            return compose(left_ik(st, pad, heading), 1.0, right_rest(st), 1.0)

        def close(st) -> np.ndarray:
            if "close_at" not in st.memo:  # hold the hand still where the touch ended
                st.memo["close_at"] = left_pad(st, -TOUCH_DEPTH)
            pad, heading = st.memo["close_at"]
            return compose(left_ik(st, pad, heading), 0.0, right_rest(st), 1.0)

        def closed(st) -> bool:
            return bool(st.obs["qpos"][6] < 0.1)

        def hold_pad(st) -> tuple[np.ndarray, float]:
            """The holding pose, from where the handle was grasped: LIFT higher, y drawn toward the
            middle, the gripper turned to point away from the arm's first joint (the plate turns
            with it), where the arm carries the press's moments best."""
            if "grasped_at" not in st.memo:  # the pad on the handle's end as the lift begins
                st.memo["grasped_at"] = left_pad(st, -TOUCH_DEPTH)
            pad, _ = st.memo["grasped_at"]
            hold = np.concatenate([HOLD_AT + HOLD_GAIN * (pad[:2] - HOLD_AT), [pad[2] + LIFT]])
            heading = float(math.atan2(hold[1] - LEFT_BASE[1], hold[0] - LEFT_BASE[0]))
            return hold, heading

        def lift(st) -> np.ndarray:
            pad, heading = hold_pad(st)
            return compose(left_ik(st, pad, heading), 0.0, right_rest(st), 1.0)

        def lifted(st) -> bool:
            return bool(st.obs["object_state"][2] > PLATE_HALF[2] + LIFT - 0.03)

        def left_holding(st, press: bool) -> np.ndarray:
            pad, heading = hold_pad(st)
            if memo_left + "_hold" not in st.memo:
                st.memo[memo_left + "_hold"] = left_ik(st, pad, heading)
            q = st.memo[memo_left + "_hold"]
            if not press:
                return q
            normal = np.array([math.cos(heading), math.sin(heading), 0.0])
            zeros = torch.zeros(6, dtype=torch.float64)
            jac = arm.jacobians(torch.cat([torch.from_numpy(q), zeros]))[0]
            wrench = np.concatenate([PRESS_FORCE * normal, np.zeros(3)])
            return q + (jac.T @ torch.from_numpy(wrench)).numpy() / np.asarray(ARM_KP)

        def right_pad(st, gap: float, along: float, press: bool) -> np.ndarray:
            face, normal, heading = plate_frame(st.obs)
            tangent = np.array([-normal[1], normal[0], 0.0])
            pad = face + (PAD_RADIUS + gap) * normal + along * tangent
            pitch = float(np.interp(st.s, POSTURE_KNOTS, PITCH_KNOTS))
            wrench = np.concatenate([-PRESS_FORCE * normal, np.zeros(3)]) if press else None
            q_start = st.memo.get(memo_right, home[7:13])
            q = hand_setpoint(arm, 1, pad, heading + math.pi, pitch, q_start, None)
            st.memo[memo_right] = q
            if wrench is not None:
                zeros = torch.zeros(6, dtype=torch.float64)
                jac = arm.jacobians(torch.cat([zeros, torch.from_numpy(q)]))[1]
                q = q + (jac.T @ torch.from_numpy(wrench)).numpy() / np.asarray(ARM_KP)
            return q

        def right_phase(gap: float, along: float, press: bool):
            def target(st) -> np.ndarray:
                return compose(left_holding(st, press), 0.0, right_pad(st, gap, along, press), 1.0)

            return target

        phases = [
            Phase("left_above", 16, above, correct=True),
            Phase("left_approach", 8, approach),
            # the operator steadies the hand while touching and closing (no setpoint noise): a grasp
            # needs the pad on the handle's end, still
            Phase("left_touch", 8, touch, max_wait=0, noise=False),
            Phase("left_close", 6, close, until=closed, max_wait=10, noise=False),
            Phase("left_lift", 16, lift, until=lifted, max_wait=10),
            Phase("right_approach", 16, right_phase(0.04, -STROKE, False), correct=True),
            Phase("press", 8, right_phase(0.0, -STROKE, True)),
        ]
        for k in range(4):
            phases.append(Phase(f"stroke_{k}", 16, right_phase(0.0, STROKE if k % 2 == 0 else -STROKE, True)))
        phases.append(Phase("back_off", 8, right_phase(0.05, -STROKE, False)))
        return phases
