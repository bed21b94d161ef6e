"""Towel hanging (symmetric, BAM): both hands grasp a heavy wet towel lying on the table by the two
ends of its top panel, lift it and drape it over a bar.

The towel is a chain of `SLATS` rigid panels (0.40 m wide along the panel's x, 4 cm long, 1.2 cm
thick; 0.32 m in all) joined at their edges by damped hinges about x: a coarse cloth that folds
only across its length, which is all that draping over a bar parallel to x needs. It starts free:
its top panel lies flat on a low rest (a 7 cm high rail, shorter than the panel, so that both of
the panel's end faces stand free in the air), the rest of the towel slopes down from it onto the
table toward the arms' side (-y). Towel and rest are placed together at random: the top panel's
centre over x in +-5 cm, y in 0.28-0.48 m (10 x 20 cm); yaw is 0 for now (`YAW_RANGE`: a yawed
panel needs the level gripper's heading off the arm's azimuth, not yet made to work). Nothing holds it
at the start; each hand grasps it by a real closing grasp (`WeldGrasp`, one per hand, object body
the top panel): the pad's leading edge is pressed onto the panel's end face, the gripper closes,
and the weld engages only then.

The bar (a 3 cm thick rod along x, its axis 0.28 m high) is a fixture placed over x in +-5 cm and y
in 0.55-0.65 m. The closed-loop expert re-plans every step from the observed top panel (centre and
long axis) while it approaches and grasps, then from the pose at the grasp and the observed bar: it
lifts the top edge to `LIFT_Z`, where the towel hangs free and its whole weight is on the hands,
carries it `FAR_Y` beyond the bar (the lower part drags over the bar), lowers it below the bar's
axis while moving `OUT_Y` farther out (so the part beyond the bar keeps its length: about half the
towel ends on each side) and lets go. The bar's friction is high (`BAR_FRICTION`, a wet towel), so
the drape holds even when its sides are unequal. The towel lies on its own floor plane at the table
top (the table's collision box misses thin flat panels lying on it, which then sank through it).

Posture and demand. The gripper's pitch is the posture: steep (1.45-1.40 rad, the wrist above the
corner) for s <= 0.25, flatter (0.8-0.7 rad, the wrist behind it) for s >= 0.75, piecewise linear in
between (continuous over [0, 1]). Flatter pitches (< 0.6 rad, level grips) are not used: keeping a
level gripper along the panel's axis, off the arm's azimuth, needs a wrist-flipped IK branch that
changes between grasp and carry, which made posture a kinematic gate rather than a torque margin.
The hand grasps at that pitch and keeps it (both hands weld to one rigid panel). The torque-limited
elbow (59 N m) decides how much weight an arm can lift and carry beyond the bar: its lever on the
corner's load is short with a steep grip and long with a flatter one. Measured (steady expert): the
0.7-0.8 rad grip carries up to about 35 kg, the 1.4-1.45 rad grip about 41 kg. The towel's mass
(the hidden difficulty) is drawn from `MASS_RANGE`, 31-40 kg (x0.94-1.21 of the nominal 33 kg):
only this band lies between the two capacities; at its easy end most postures succeed, at its hard
end only steep ones. A weak arm's elbow gives way, the towel sinks or is not carried far enough, and
it ends on the table. After letting go the open hands slide `SLIDE_OUT` out of the end faces before
rising (rising at once dragged the top panel up and off the bar).

STATUS (v1). Measured on tuning seeds (operator style, mass drawn from 31-40 kg unless said):
compatible 59/60 (60900-60929 at 30-40 kg: 30/30; 61030-61059: 29/30, the miss at 39.8 kg);
incompatible 11/40 (61010-61029: 8/20, 61060-61079: 3/20; at 32-41 kg 5/20, 60960-60979); tenfold
torque, incompatible 10/10 (60950-60959, at 30-40 kg) and 19/20 (60740-60759,
at 32-44 kg); idle 0/3, random walk 0/3 (60300-60312); a compatible demonstration replayed on other
seeds 0/6, the mean of 6 demonstrations' actions 0/3 (60400-60422); mixed demonstrations (s uniform,
60800-60819): 15/20 kept, posture std 0.27, 60 % of the kept with s > 0.5. Incompatible (steady, s 0.75
and 1.0, 60614-60617) at 27 kg 8/8, at 34 kg 7/8, at 38 and 42 kg 0/8. Yaw is not varied (see above).

Success: both grasps released, the towel at rest (panel speeds below 5 cm/s) touching the bar, off
the table, its centre of mass below the bar's top and panels hanging at least `HANG_DEPTH` below
the bar's top on both sides of it.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch

from manidp.sim.experts import Phase
from manidp.sim.ik import gripper_rotation, place_hand, solve_ik
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.grasp import WeldGrasp

SLATS = 8
SEGMENT = 0.04  # m: a panel's length, between its hinges
SLAT_HALF_THICKNESS = 0.006  # m
HALF_WIDTH = 0.20  # m: the towel's half-width along its x; the hands hold the top panel's ends
BAR_RADIUS = 0.015  # m
BAR_HALF_LENGTH = 0.32  # m
BAR_X_RANGE = (-0.05, 0.05)  # m, the bar's centre
BAR_Y_RANGE = (0.55, 0.65)  # m, the bar's axis
BAR_Z = 0.28  # m, the bar's axis
TOWEL_X_RANGE = (-0.05, 0.05)  # m, the top panel's centre
TOWEL_Y_RANGE = (0.28, 0.48)  # m
YAW_RANGE = math.radians(0.0)  # rad, half-range of the towel's yaw
REST_HEIGHT = 0.07  # m: the rest's top, under the top panel
REST_HALF = (0.12, 0.012)  # m: the rest's half-length (panel x) and half-width
SLOPE_PANELS = 3  # panels sloping from the rest down to the table
LIFT_IN = 0.12  # m the top panel moves toward the bar (and the arms' bases) while lifted
BAR_CLEAR = 0.06  # m short of the bar's axis at the end of the lift
LIFT_Z = 0.40  # m: the top edge's height while carried over the bar
FAR_Y = 0.13  # m beyond the bar's axis where the hands carry the top panel
OUT_Y = 0.015  # m farther out while lowering: the far side keeps its length over the bar
RELEASE_DZ = -0.03  # m above the bar's axis where the hands let go (below it: the far side hangs)
SLIDE_OUT = 0.05  # m: open hands slide out of the end faces along the panel's axis before rising
PRESS = 0.004  # m: how far the pad's leading edge is pressed into the end face
APPROACH = 0.03  # m: the pre-grasp stand-off outside the end face
CONTACT_Z = 0.028  # m: the pad's leading point, along the gripper's z from its face centre
HINGE_DAMPING = 1.0  # N m s / rad
TOWEL_FRICTION = 0.6
BAR_FRICTION = 1.0  # a wet towel on a bar: high friction, so the drape holds even when unbalanced
NOMINAL_MASS = 33.0  # kg: the demand the TCI measures against
MASS_RANGE = (31.0, 40.0)  # kg, the hidden difficulty
GRAVITY = 9.81
HANG_DEPTH = 0.045  # m below the bar's top, on both sides, for success
REST_SPEED = 0.05  # m/s
START_PITCH = 0.7  # rad: the start posture's gripper pitch
# gripper pitch (rad) of the expert as a function of the posture s in [0, 1], piecewise linear:
# steep (wrist above the corner, high lifting capacity) for s <= 0.25, level for s >= 0.75
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (1.45, 1.40, 0.8, 0.7)
SIDES = ("left", "right")
MIRROR = np.array([-1.0, 1.0, 1.0, -1.0, 1.0, -1.0])  # left joints -> right joints of the mirror pose


def posture_pitch(s: float) -> float:
    return float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))


def _rot(side: int, yaw: float, pitch: float) -> np.ndarray:
    """Gripper rotation pointing along the panel's axis inward (yaw in world, relative to +x for the
    left hand and -x for the right one), pitched down by `pitch`."""
    return gripper_rotation(
        side, torch.tensor(yaw, dtype=torch.float64), torch.tensor(pitch, dtype=torch.float64)
    ).numpy()


def _leading_point(rot: np.ndarray, pitch: float) -> np.ndarray:
    """The pad's leading point (world offset from the site): on its face, up its z by CONTACT_Z
    for a pitched gripper (its upper edge leads), its face's centre for a level one (flush)."""
    return rot @ np.array([2 * PAD_RADIUS, 0.0, CONTACT_Z * min(1.0, pitch / 0.3)])


BASES = (np.array([-0.469, 0.5]), np.array([0.469, 0.5]))  # m: the arms' first joints (x, y)
STARTS = (
    (-0.96, 1.16, 0.0, -0.3, 0.0),
    (-0.3, 0.3, 0.0, 0.8, 0.0),
    (0.2, 0.2, 0.0, 1.2, 0.0),
    (-0.6, 1.4, 0.0, 0.6, 0.0),
)


def _solve(arm, side, site, rot, q0, iterations):
    q, err = solve_ik(
        arm,
        side,
        torch.from_numpy(np.asarray(site, dtype=np.float64)),
        torch.from_numpy(rot),
        torch.from_numpy(np.asarray(q0, dtype=np.float64)),
        iterations=iterations,
        tol=1e-5,
    )
    return q.numpy(), float(err)


FLIPPED_ROLL = 2.3  # rad: a forearm roll this large is a flipped wrist (level grips need about +-pi/2)


def _unflip(arm, side, site, rot, q: np.ndarray) -> np.ndarray:
    """The same hand pose with the wrist not flipped: R_x(a) R_y(b) R_x(c) = R_x(a+pi) R_y(-b)
    R_x(c+pi), so a forearm roll beyond `FLIPPED_ROLL` is turned back by pi (polished by a few IK steps).
    Different IK calls then land on one branch, and the joint-space blend between two setpoints
    never swings the wrist through half a turn."""
    if abs(q[3]) <= FLIPPED_ROLL:
        return q
    flipped = q.copy()
    flipped[3] -= math.copysign(math.pi, q[3])
    flipped[4] = -q[4]
    flipped[5] -= math.copysign(math.pi, q[5])
    polished, err = _solve(arm, side, site, rot, flipped, 20)
    return polished if err < 1e-3 else q


def _ik(arm, side: int, site: np.ndarray, rot: np.ndarray, q0: np.ndarray | None) -> np.ndarray:
    """IK of the site pose, warm-started from q0; from several canonical starts (the waist turned
    toward the target) when q0 is None or does not converge; the wrist unflipped (`_unflip`)."""
    return _unflip(arm, side, site, rot, _ik_raw(arm, side, site, rot, q0))


def _ik_raw(arm, side: int, site: np.ndarray, rot: np.ndarray, q0: np.ndarray | None) -> np.ndarray:
    best = (None, np.inf)
    if q0 is not None:
        best = _solve(arm, side, site, rot, q0, 40)
        if best[1] < 1e-3:
            return best[0]
    rel = np.asarray(site[:2]) - BASES[side]
    waist = math.atan2(rel[1], rel[0]) - (0.0 if side == 0 else math.pi)
    waist = (waist + math.pi) % (2 * math.pi) - math.pi
    for start in STARTS:
        q, err = _solve(arm, side, site, rot, np.array([waist, *start]), 150)
        if err < best[1]:
            best = (q, err)
        if err < 1e-3:
            break
    return best[0]


def _force_offset(arm, side: int, q: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Kp^-1 J^T f: the setpoint offset making the position servos push with `force` (3,) [N]."""
    zeros = np.zeros(6)
    full = np.concatenate([q, zeros] if side == 0 else [zeros, q])
    jac = arm.jacobians(torch.from_numpy(full))[side].numpy()
    return (jac[:3].T @ force) / np.asarray(ARM_KP)


def _panel_quat(yaw: float) -> np.ndarray:
    """The top panel's body quaternion lying flat: its x along the yawed world x, its y down, its z
    (away from the rest of the towel) along the yawed +y."""
    c, s = math.cos(yaw), math.sin(yaw)
    mat = np.array([[c, 0.0, -s], [s, 0.0, c], [0.0, -1.0, 0.0]])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


class TowelHanging(Task):
    info = TaskInfo(
        name="towel_hanging",
        coordination="symmetric",
        representation="bam",
        directions=((0.0, 0.0, 1.0),),
        kinds=("force",),
        demands=(NOMINAL_MASS * GRAVITY,),  # N: both hands together lift the towel's weight
        episode_steps=160,
        difficulty=MASS_RANGE,
        difficulty_name="towel mass [kg]",
        object_state=(
            "top panel centre (3) [m], top panel long axis (3) [unit], towel centre of mass (3) [m], "
            "bar axis centre (3) [m], ends grasped (2) [0/1]"
        ),
        description="grasp the towel lying on the table by its top panel's ends, carry it over the bar "
        "and let it hang there",
        loose_objects=("towel_0",),
        fixtures=("towel_bar", "towel_rest"),
        yaw_range=YAW_RANGE,
    )

    def __init__(self) -> None:
        self.grasps = [WeldGrasp(f"{side}_towel_grasp", side, "towel_0", ("towel_0",)) for side in SIDES]

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        bar = spec.worldbody.add_body(name="towel_bar", pos=[0.0, np.mean(BAR_Y_RANGE), BAR_Z], mocap=True)
        bar.add_geom(
            name="towel_bar",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[BAR_RADIUS, BAR_HALF_LENGTH, 0.0],
            quat=[np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0],  # along x
            rgba=[0.75, 0.75, 0.8, 1.0],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=3,
            friction=[BAR_FRICTION, 0.005, 0.0001],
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
        rest = spec.worldbody.add_body(name="towel_rest", pos=[0.0, 0.43, REST_HEIGHT / 2], mocap=True)
        rest.add_geom(
            name="towel_rest",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[REST_HALF[0], REST_HALF[1], REST_HEIGHT / 2],
            rgba=[0.55, 0.4, 0.3, 1.0],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=3,
            friction=[TOWEL_FRICTION, 0.005, 0.0001],
        )
        # the towel's own floor: a plane at the table top (the table's box misses flat thin panels
        # lying on it, which then sink through it)
        spec.worldbody.add_geom(
            name="towel_floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.61, 0.381, 0.01],
            pos=[0.0, 0.0, TABLE_TOP_Z],
            rgba=[0, 0, 0, 0],
            contype=0,
            conaffinity=OBJECT_BIT,
            group=3,
            friction=[TOWEL_FRICTION, 0.005, 0.0001],
        )
        parent = spec.worldbody
        mass = NOMINAL_MASS / SLATS
        for k in range(SLATS):
            body = parent.add_body(name=f"towel_{k}", pos=[0.0, 0.45, 0.1] if k == 0 else [0, 0, -SEGMENT])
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
        for grasp in self.grasps:
            grasp.add(spec)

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
        self.rest_mocap = model.body_mocapid[model.body("towel_rest").id]
        self.free_qadr = model.jnt_qposadr[model.joint("towel_free").id]
        self.hinge_qadr = np.array(
            [model.jnt_qposadr[model.joint(f"towel_hinge_{k}").id] for k in range(1, SLATS)]
        )
        for grasp in self.grasps:
            grasp.bind(model)
        self.bar = np.array([0.0, np.mean(BAR_Y_RANGE), BAR_Z])

    def initial_arm_qpos(self, arm, rng: np.random.Generator) -> np.ndarray:
        home = arm.home.numpy()
        q = []
        for side in (0, 1):
            sign = -1.0 if side == 0 else 1.0
            hand = np.array([sign * (HALF_WIDTH + 0.05), 0.40, 0.15])
            start = torch.from_numpy(home[7 * side : 7 * side + 6])
            q.append(place_hand(arm, side, hand, START_PITCH, start, 0.0).numpy())
        return np.concatenate(q)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self.bar = np.array([rng.uniform(*BAR_X_RANGE), rng.uniform(*BAR_Y_RANGE), BAR_Z])
        data.mocap_pos[self.bar_mocap] = self.bar
        x0, y0 = rng.uniform(*TOWEL_X_RANGE), rng.uniform(*TOWEL_Y_RANGE)
        yaw = rng.uniform(-YAW_RANGE, YAW_RANGE)
        c, s = math.cos(yaw), math.sin(yaw)
        across = np.array([-s, c, 0.0])  # the panel's width direction, toward its top edge
        centre = np.array([x0, y0, REST_HEIGHT + SLAT_HALF_THICKNESS])
        data.mocap_pos[self.rest_mocap] = [x0, y0, REST_HEIGHT / 2]
        data.mocap_quat[self.rest_mocap] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        top_edge = centre + across * SEGMENT / 2
        data.qpos[self.free_qadr : self.free_qadr + 3] = top_edge
        data.qpos[self.free_qadr + 3 : self.free_qadr + 7] = _panel_quat(yaw)
        slope = math.asin(REST_HEIGHT / (SLOPE_PANELS * SEGMENT))
        data.qpos[self.hinge_qadr] = 0.0
        data.qpos[self.hinge_qadr[0]] = slope  # the next panels slope down onto the table
        data.qpos[self.hinge_qadr[SLOPE_PANELS]] = -slope  # and lie flat on it from there
        for grasp in self.grasps:
            grasp.reset(data)

    def apply_difficulty(self, model: mujoco.MjModel, data: mujoco.MjData, value: float) -> None:
        for body in self.slats:
            model.body_mass[body] = value / SLATS
            model.body_inertia[body] = self._slat_inertia(value / SLATS)

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        for grasp in self.grasps:
            grasp.update(model, data)

    def _com(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        # the slats weigh the same (apply_difficulty): their mean position, which, unlike the
        # mass-weighted sum, does not round differently with the hidden mass
        return data.xipos[self.slats].mean(0)

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        top = self.slats[0]
        return np.concatenate(
            [
                data.geom_xpos[self.slat_geoms[0]],
                data.xmat[top].reshape(3, 3)[:, 0],
                self._com(model, data),
                self.bar,
                [float(g.active(data)) for g in self.grasps],
            ]
        )

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        if any(g.active(data) for g in self.grasps):
            return False
        bar_top = self.bar[2] + BAR_RADIUS
        pos = data.geom_xpos[self.slat_geoms]
        vel = np.array([np.linalg.norm(data.cvel[b, 3:]) for b in self.slats])
        slats = set(self.slat_geoms.tolist())
        touching = any(
            {c.geom1, c.geom2} & {self.bar_geom} and {c.geom1, c.geom2} & slats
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

    # ----------------------------------------------------------------- expert
    def expert_phases(self, arm, obs, style) -> list:
        """Approach both ends of the top panel at the posture's pitch (re-planned each step from the
        observed panel), press the pads' leading edges on the end faces, close (until both grasps
        hold), lift the top edge to LIFT_Z, carry it FAR_Y beyond the observed bar, lower it to the
        bar's height, open, back off.

        While the towel hangs from the hands each setpoint is offset by Kp^-1 J^T f with f the
        upward force of half the towel's nominal weight, so the servos carry it without sagging
        (until their torque limits cut them). After the grasp the hands keep the orientation they
        grasped with (both are welded to one rigid panel) and move by the panel's planned
        translation."""
        lift_force = np.array([0.0, 0.0, NOMINAL_MASS * GRAVITY / 2])

        def solve(state, sites, rots, grip, force=None):
            target = state.obs["qpos"].copy()
            for side in (0, 1):
                key = f"q{side}"
                if key in state.memo:
                    q0 = state.memo[key]
                elif side == 1:  # the mirror image of the left arm's solution: the same IK branch
                    q0 = state.memo["q0"] * MIRROR
                else:
                    q0 = state.obs["qpos"][:6]
                q = _ik(arm, side, sites[side], rots[side], q0)
                state.memo[key] = q
                if force is not None:
                    q = q + _force_offset(arm, side, q, force)
                target[7 * side : 7 * side + 6] = q
                target[7 * side + 6] = grip
            return target

        def ends(state, out: float):
            """Site targets of both hands at the observed panel's end faces, `out` metres outside
            them along the panel's axis (negative: pressed in), at the posture's pitch."""
            o = state.obs["object_state"]
            centre, axis = o[0:3], o[3:6]
            axis = axis / np.linalg.norm(axis)
            yaw = math.atan2(axis[1], axis[0])
            pitch = state.memo.setdefault("pitch", posture_pitch(state.s))
            sites, rots = [], []
            for side in (0, 1):
                inward = axis if side == 0 else -axis
                face = centre - inward * HALF_WIDTH
                rot = _rot(side, yaw, pitch)
                sites.append(face - inward * out - _leading_point(rot, pitch))
                rots.append(rot)
            return sites, rots

        def pre(state):
            state.memo["pitch"] = posture_pitch(state.s)  # the operator's habit until the grasp
            sites, rots = ends(state, APPROACH)
            sites = [p + np.array([0.0, 0.0, 0.03]) for p in sites]
            return solve(state, sites, rots, 1.0)

        def align(state):
            return solve(state, *ends(state, APPROACH), 1.0)

        def touch(state):
            return solve(state, *ends(state, -PRESS), 1.0)

        def close(state):
            sites, rots = ends(state, -PRESS)
            state.memo["grasp"] = (sites, rots, state.obs["object_state"][0:3].copy())
            state.memo["axis"] = state.obs["object_state"][3:6] / np.linalg.norm(
                state.obs["object_state"][3:6]
            )
            return solve(state, sites, rots, 0.0)

        def held(state):
            return bool(state.obs["object_state"][12:14].all())

        def moved(state, centre, force=True, out=0.0):
            sites, rots, c0 = state.memo["grasp"]
            d = np.asarray(centre) - c0
            axis = state.memo["axis"]
            sites = [p + d + (-axis if k == 0 else axis) * out for k, p in enumerate(sites)]
            return solve(state, sites, rots, 0.0, lift_force if force else None)

        def lift(state):
            c0, bar = state.memo["grasp"][2], state.obs["object_state"][9:12]
            # toward the arms' bases (shorter levers) as it rises, but short of the bar
            return moved(state, [c0[0], min(c0[1] + LIFT_IN, bar[1] - BAR_CLEAR), LIFT_Z])

        def carry(state):
            c0, bar = state.memo["grasp"][2], state.obs["object_state"][9:12]
            return moved(state, [c0[0], bar[1] + FAR_Y, LIFT_Z])

        def lower(state):
            c0, bar = state.memo["grasp"][2], state.obs["object_state"][9:12]
            return moved(state, [c0[0], bar[1] + FAR_Y + OUT_Y, bar[2] + RELEASE_DZ])

        def release(state):
            target = lower(state)
            target[[6, 13]] = 1.0
            return target

        def slide(state):
            """Open hands slide out of the end faces along the panel's axis (rising from there
            would drag the top panel up and off the bar)."""
            c0, bar = state.memo["grasp"][2], state.obs["object_state"][9:12]
            target = moved(state, [c0[0], bar[1] + FAR_Y + OUT_Y, bar[2] + RELEASE_DZ], False, SLIDE_OUT)
            target[[6, 13]] = 1.0
            return target

        def back(state):
            c0, bar = state.memo["grasp"][2], state.obs["object_state"][9:12]
            target = moved(state, [c0[0], bar[1] + FAR_Y - 0.02, LIFT_Z], False, SLIDE_OUT)
            target[[6, 13]] = 1.0
            return target

        return [
            Phase("pre", 15, pre, correct=True),
            Phase("align", 8, align),
            Phase("touch", 6, touch, noise=False),
            Phase("close", 5, close, until=held, max_wait=10, noise=False),
            Phase("lift", 20, lift),
            Phase("carry", 20, carry),
            Phase("lower", 6, lower),
            Phase("settle", 2, lower),
            Phase("release", 3, release),
            Phase("slide", 6, slide, noise=False),
            Phase("back", 8, back),
            Phase("wait", 15, back, noise=False),
        ]
