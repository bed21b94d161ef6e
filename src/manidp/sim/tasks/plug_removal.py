"""Plug removal (asymmetric, BRM): the left hand picks up a power strip, the right pulls a plug out of it.

The strip (a 26 x 8 x 13 cm block, 0.3 kg) lies free on the table at a random pose: its centre over
10 x 20 cm (x -0.02..0.08, y 0.40..0.60 m) and its yaw over +-30 deg. The plug sits on a slide
joint in the strip's +x end, along the strip, held by friction loss: the holding force is the
hidden difficulty (`HOLD_RANGE`). Both hands grasp only by closing their gripper on the object
while their pad touches it and barely moves (`WeldGrasp`, one per hand; a touch, a bump or a
strike never grasps). Success: the plug pulled 3 cm out of the strip (its slide travel).

The closed-loop expert (re-planning every control step from the observed strip and plug):
the left hand approaches the strip's -x end face with a level gripper yawed along the strip, touches
it, closes (grasp), lifts it and brings it to a holding pose chosen from where it was grasped (half
way from the grasp point to a nominal one, 28 cm high, the strip's axis turned toward the right
arm's first joint, so that the pull runs along the right arm's reach direction); the right hand
then approaches the plug's end with an open gripper, touches it, closes on it and pulls along the
observed strip axis, commanding `PULL_FORCE` through its position servos (setpoint offset
Kp^-1 J^T f plus 6 cm of travel) while the left servos push back with the same force. The right
gripper's pitch (posture map `POSTURE_KNOTS` -> `PITCH_KNOTS`, continuous) sets the right arm's
torque-limited force capacity toward its own base, so that posture decides through the torque
limits, not the servo stiffness.

Demand: the holding force spans 440-740 N (about 0.75-1.25 of its 590 N middle). Measured (steady
expert, tuning seeds 60000+) the pull capacity falls from about 830-850 N at s <= 0.25 to about
570 N at s = 0.5 and 450-530 N at s >= 0.9: at the easy end all but the steepest postures pull the
plug out, at the hard end only the compatible band (the 8 corners of the placement range at 740 N
with s = 0.15: 8/8). The pull setpoint is fixed at the grasp (PULL_TRAVEL beyond the plug): one that
follows the plug out lets every posture pull it (18/20 incompatible; 0.065 m of lead: 10/20), so
the force left after the travel decides, through the torque limits and the posture's Jacobian.
Measured (operator style, full horizon) on tuning seeds: compatible 35/36 (60200-60235; the failure,
60217 at 726 N, stalls at 2.5 cm travel), incompatible 11/32 (60200-60231), incompatible with torque
x10 30/30 (60100-60111: 12/12, 9/12 before the IK fix below; 60200-60217: 18/18);
idle 0/5, random walk 0/5 (60400-60404); a compatible demonstration replayed on another seed 4/16
(60300-60315 on 60350-60365, above the 20 % target), the per-step mean of 60300-60307 0/4;
mixed demonstrations (60500-60519) kept 12/20, posture std 0.18, 17 % with s > 0.5 (below target).
The IK re-solves (at most IK_RESEEDS per target key and episode) when a warm start misses by more
than IK_RESEED_ERROR or flips the wrist, from two continuation seeds: a steep reach close to the
right arm's base otherwise ends 0.4 off against the wrist-angle limit (the torque x10 failures).
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.sim.ik import rotation_y, rotation_z, solve_ik
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.grasp import WeldGrasp

STRIP_HALF = np.array(
    [0.13, 0.04, 0.065]
)  # m: a block standing 13 cm tall, so that a level pad reaches its end face
STRIP_MASS = 0.3  # kg
PLUG_HALF = np.array([0.03, 0.025, 0.02])  # m
PLUG_INSET = 0.01  # m of the plug inside the strip at zero travel
PULL_OUT = 0.03  # m of slide travel for success
PULL_FORCE = 860.0  # N, the expert's commanded pull
PULL_TRAVEL = 0.06  # m, the pull setpoint's lead beyond the plug at the grasp
HOLD_RANGE = (440.0, 740.0)  # N, the plug's holding force (the hidden difficulty)
STRIP_CENTRE = np.array([0.03, 0.5])  # m, nominal strip centre on the table
STRIP_SPREAD = np.array([0.05, 0.10])  # m, half-ranges of the strip centre
STRIP_YAW = np.pi / 6  # rad, half-range of the strip's yaw
HOLD_PAD = np.array([-0.17, 0.5, 0.28])  # m, the nominal left pad centre when holding
HOLD_FOLLOW = 0.5  # the holding point moves this fraction of the grasp point's offset
LIFT = 0.12  # m, the first lift above the grasp point
RIGHT_BASE = np.array([0.469, 0.5])  # m, the right arm's first joint (x, y)
TOUCH_DEPTH = 0.012  # m: the left pad is aimed this far into the strip's end face (the servos sag a few mm)
TOUCH_NOMINAL = 8  # control steps of the left touch
TOUCH_STEP = (
    0.004  # m: while the strip has not moved after the touch, the pad presses this much deeper per step
)
PUSHED = 0.002  # m: the strip has moved this much, so the pad touches it
CLOSED = 0.2  # measured gripper opening under which the expert takes the gripper as closed
# the posture map s -> the right gripper's pitch (rad), piecewise linear; knots placed so that the
# measured pull capacity falls about linearly from s = 0.25 (about 830 N) to s = 1 (about 450 N)
POSTURE_KNOTS = (0.0, 0.25, 0.5, 0.75, 1.0)
PITCH_KNOTS = (-0.05, 0.12, 0.33, 0.62, 1.5)
IK_ITERATIONS = 40  # warm-started every control step
IK_TOL = 1e-5  # m and rad
IK_RESEED_ERROR = 1e-3  # m and rad: a warm-started solution further off than this is solved again
IK_RESEEDS = 3  # at most this many re-solves per IK key and episode
ROLL_LIMIT = 2.2  # rad: |forearm roll| and |wrist rotate| of the expert's natural wrist branch


def _hand_rotation(heading: float, pitch: float) -> torch.Tensor:
    """World rotation of a gripper whose x axis points along world azimuth `heading`, tilted down by
    `pitch` (rad)."""
    return rotation_z(torch.tensor(heading, dtype=torch.float64)) @ rotation_y(
        torch.tensor(pitch, dtype=torch.float64)
    )


BASES = (np.array([-0.469, 0.5]), RIGHT_BASE)  # m, the arms' first joints (x, y)
SEED_STEPS = 15


def _seed(
    arm, side: int, pad: np.ndarray, heading: float, pitch: float, start_pitch: float = 0.3
) -> torch.Tensor:
    """A good IK start for a first target: continue from the home posture through poses that move
    from 20 cm above the target, the gripper along the arm's azimuth pitched by `start_pitch`, to the
    target pose (a direct solve from home may end in a joint-limit corner for low, yawed targets)."""
    home = arm.home.numpy()
    q = torch.from_numpy(home[:6] if side == 0 else home[7:13])
    rel = pad[:2] - BASES[side]
    h0 = float(np.arctan2(rel[1], rel[0]))
    turn = float(np.angle(np.exp(1j * (heading - h0))))
    for t in np.linspace(0.0, 1.0, SEED_STEPS):
        rot = _hand_rotation(h0 + t * turn, start_pitch + t * (pitch - start_pitch))
        p = np.asarray(pad, dtype=np.float64) + np.array([0.0, 0.0, 0.2 * (1.0 - t)])
        q, _ = solve_ik(arm, side, torch.from_numpy(p) - PAD_RADIUS * rot[:, 0], rot, q)
    return q


def _fresh_solve(arm, side: int, pad, heading: float, pitch: float, site, rot):
    """Solve from the continuation seeds (the path pitched at 0.3 rad, then at the target's own
    pitch: a steep target close to the right arm's base is missed by the first, which ends against
    the wrist-angle limit), keeping the best; (q, error)."""
    best = None
    for start_pitch in (0.3, pitch):
        q0 = _seed(arm, side, np.asarray(pad, dtype=np.float64), heading, pitch, start_pitch)
        q, err = solve_ik(arm, side, site, rot, q0, iterations=IK_ITERATIONS, tol=IK_TOL)
        if float(q[[3, 5]].abs().max()) > ROLL_LIMIT:
            err = err + 1.0  # the flipped wrist branch: only if nothing else
        if best is None or float(err) < float(best[1]):
            best = (q, err)
        if float(best[1]) < IK_RESEED_ERROR:
            break
    return best


def place_pad(
    arm,
    side: int,
    pad: np.ndarray,
    heading: float,
    pitch: float,
    memo: dict,
    key: str,
    wrench: np.ndarray | None = None,
) -> np.ndarray:
    """Servo setpoint (6,) of arm `side` with its pad centre at `pad` (world, m), the gripper pointing
    along world azimuth `heading`, pitched down by `pitch`; IK warm-started from memo[key] (and the
    solution stored there). With `wrench` (6,), the setpoint is offset by Kp^-1 J^T wrench (a force
    command through the position servos)."""
    rot = _hand_rotation(heading, pitch)
    site = torch.as_tensor(pad, dtype=torch.float64) - PAD_RADIUS * rot[:, 0]
    q, err = None, None
    if key in memo:
        q, err = solve_ik(
            arm, side, site, rot, torch.as_tensor(memo[key]), iterations=IK_ITERATIONS, tol=IK_TOL
        )
    flipped = q is not None and float(q[[3, 5]].abs().max()) > ROLL_LIMIT
    missed = q is not None and float(err) > IK_RESEED_ERROR
    tries = memo.get(f"{key}_reseeds", 0)
    if q is None or ((flipped or missed) and tries < IK_RESEEDS):
        # a first target, or the warm start slid over the wrist singularity onto the flipped wrist
        # branch (forearm roll and wrist rotate near +-pi), which the arm cannot follow near the
        # table, or it is stuck in a joint-limit corner: solve again from the continuation seeds
        # (a few times per episode at most: each costs 15-30 solves), keeping the better solution
        if q is not None:
            memo[f"{key}_reseeds"] = tries + 1
        q_new, err_new = _fresh_solve(arm, side, pad, heading, pitch, site, rot)
        if q is None or flipped or float(err_new) < float(err):
            q = q_new
    memo[key] = q.numpy()
    if wrench is None:
        return q.numpy()
    zeros = torch.zeros_like(q)
    jac = arm.jacobians(torch.cat([q, zeros] if side == 0 else [zeros, q]))[side]
    offset = (jac.T @ torch.as_tensor(wrench, dtype=torch.float64)) / torch.tensor(
        ARM_KP, dtype=torch.float64
    )
    return (q + offset).numpy()


def strip_frame(object_state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The strip's +x end (3,) and its unit axis (3,) toward the plug, from the observation."""
    plug, end = object_state[:3], object_state[4:7]
    axis = plug - end
    return end, axis / max(np.linalg.norm(axis), 1e-9)


def heading_of(axis: np.ndarray) -> float:
    return float(np.arctan2(axis[1], axis[0]))


def right_pitch(s: float) -> float:
    """The posture map: s in [0, 1] -> the right gripper's pitch (rad), piecewise linear."""
    return float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))


class PlugRemoval(Task):
    info = TaskInfo(
        name="plug_removal",
        coordination="asymmetric",
        representation="brm",
        directions=((1.0, 0.0, 0.0),),
        kinds=("force",),
        demands=(float(np.mean(HOLD_RANGE)),),  # N, the middle of the holding-force range
        episode_steps=180,
        difficulty=HOLD_RANGE,
        difficulty_name="plug holding force [N]",
        object_state="plug position (3) [m], plug slide travel (1) [m], strip end position (3) [m]",
        description="pick up the strip with the left hand, grasp the plug with the right, pull it 3 cm out",
        limit="torque",
        loose_objects=("strip",),
        yaw_range=STRIP_YAW,
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        self.grasp = WeldGrasp("right_grasp", "right", "plug", ("plug",))
        self.left_grasp = WeldGrasp("left_grasp", "left", "strip", ("strip",))
        strip = spec.worldbody.add_body(name="strip", pos=[*STRIP_CENTRE, TABLE_TOP_Z + STRIP_HALF[2]])
        strip.add_freejoint(name="strip_joint")
        a, b, c = STRIP_HALF**2
        strip.mass, strip.ipos, strip.explicitinertial = STRIP_MASS, [0, 0, 0], True
        strip.inertia = [STRIP_MASS / 3 * (b + c), STRIP_MASS / 3 * (a + c), STRIP_MASS / 3 * (a + b)]
        strip.add_geom(
            name="strip",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=STRIP_HALF,
            rgba=[0.9, 0.9, 0.85, 1],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            condim=4,
            friction=[1.0, 0.02, 0.001],
        )
        strip.add_site(name="strip_end", pos=[STRIP_HALF[0], 0.0, 0.0], size=[0.005, 0, 0])
        plug = strip.add_body(name="plug", pos=[STRIP_HALF[0] + PLUG_HALF[0] - PLUG_INSET, 0.0, 0.0])
        slide = plug.add_joint(
            name="plug_slide",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[1, 0, 0],
            range=[0.0, 0.06],
            frictionloss=float(np.mean(HOLD_RANGE)),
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
        self.left_grasp.add(spec)

    def bind(self, model: mujoco.MjModel) -> None:
        self.plug_body = model.body("plug").id
        self.plug_geom = model.geom("plug").id
        joint = model.joint("plug_slide").id
        self.qadr, self.dof = model.jnt_qposadr[joint], model.jnt_dofadr[joint]
        free = model.joint("strip_joint").id
        self.strip_qadr, self.strip_dadr = model.jnt_qposadr[free], model.jnt_dofadr[free]
        self.grasp.bind(model)
        self.left_grasp.bind(model)
        self.strip_end = model.site("strip_end").id

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        xy = STRIP_CENTRE + rng.uniform(-1.0, 1.0, 2) * STRIP_SPREAD
        yaw = float(rng.uniform(-STRIP_YAW, STRIP_YAW))
        quat = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        data.qpos[self.strip_qadr : self.strip_qadr + 7] = [*xy, TABLE_TOP_Z + STRIP_HALF[2], *quat]
        data.qvel[self.strip_dadr : self.strip_dadr + 6] = 0.0
        data.qpos[self.qadr] = 0.0
        data.qvel[self.dof] = 0.0
        self.grasp.reset(data)
        self.left_grasp.reset(data)

    def apply_difficulty(self, model: mujoco.MjModel, data: mujoco.MjData, value: float) -> None:
        model.dof_frictionloss[self.dof] = value

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.left_grasp.update(model, data)
        self.grasp.update(model, data)

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return np.concatenate(
            [data.xpos[self.plug_body], [data.qpos[self.qadr]], data.site_xpos[self.strip_end]]
        )

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(data.qpos[self.qadr] > PULL_OUT)

    # ------------------------------------------------------------------ expert
    def expert_phases(self, arm, obs: dict, style) -> list:
        """Left: approach the strip's -x end face (level gripper along the strip), touch, close, lift,
        bring it to the holding pose. Right: approach the plug's end (open), touch, close, pull."""
        from manidp.sim.experts import Phase  # here: experts imports the task registry

        home = arm.home.numpy()

        def left_face(state, dx: float, rise: float = 0.0, key: str = "left") -> np.ndarray:
            """Left setpoint with its pad centre `dx` behind touching the strip's -x end face (as
            observed now), 3 cm (+ `rise`) higher while dx > 0.02, level, along the strip."""
            end, axis = strip_frame(state.obs["object_state"])
            face = end - 2 * STRIP_HALF[0] * axis
            pad = face - (PAD_RADIUS + dx) * axis
            pad[2] = max(pad[2], TABLE_TOP_Z + STRIP_HALF[2]) + (0.03 if dx > 0.02 else 0.0) + rise
            heading = heading_of(axis)
            state.memo["grasp_pad"], state.memo["grasp_heading"] = pad, heading
            return place_pad(arm, 0, pad, heading, 0.0, state.memo, key)

        def hold_pose(memo) -> tuple[np.ndarray, float]:
            """The holding pad centre and heading, chosen once from where the strip was grasped."""
            if "hold_pad" not in memo:
                grasp = memo["grasp_pad"]
                nominal = STRIP_CENTRE - (PAD_RADIUS + STRIP_HALF[0]) * np.array([1.0, 0.0])
                xy = HOLD_PAD[:2] + HOLD_FOLLOW * (grasp[:2] - nominal)
                memo["hold_pad"] = np.array([*xy, HOLD_PAD[2]])
                memo["hold_heading"] = float(np.arctan2(*(RIGHT_BASE - xy)[::-1]))
            return memo["hold_pad"], memo["hold_heading"]

        def right_home() -> np.ndarray:
            return home[7:14].copy()

        def compose(left6: np.ndarray, left_open: float, right7: np.ndarray) -> np.ndarray:
            out = np.empty(14)
            out[:6], out[6], out[7:14] = left6, left_open, right7
            return out

        def hover(state):
            """Above the approach pose, on the same wrist branch (warm-started from it)."""
            if "left_hover" not in state.memo:
                left_face(state, 0.06)
                state.memo["left_hover"] = state.memo["left"].copy()
            return compose(left_face(state, 0.06, 0.12, "left_hover"), 1.0, right_home())

        def approach(state):
            return compose(left_face(state, 0.06), 1.0, right_home())

        def touch(state):
            """Press into the end face, deeper while the strip has not yet moved (no contact)."""
            memo = state.memo
            memo.setdefault("strip_at_start", state.obs["object_state"][4:7].copy())
            if "touch_q" not in memo and strip_pushed(state):
                # contact: press TOUCH_DEPTH into the face where it is now, then stop re-planning
                # (following the pushed face would push the strip along the table)
                memo["touch_q"] = left_face(state, -TOUCH_DEPTH)
            if "touch_q" in memo:  # and close at once, while the pad still presses on the face
                return compose(memo["touch_q"], 0.0, right_home())
            memo["touch_steps"] = memo.get("touch_steps", 0) + 1
            extra = TOUCH_STEP * max(0, memo["touch_steps"] - TOUCH_NOMINAL)
            return compose(left_face(state, -TOUCH_DEPTH - extra), 1.0, right_home())

        def strip_pushed(state) -> bool:
            moved = state.obs["object_state"][4:7] - state.memo["strip_at_start"]
            return bool(np.linalg.norm(moved[:2]) > PUSHED)

        def close(state):
            memo = state.memo
            if "left_close" not in memo:
                memo["left_close"] = memo["touch_q"] if "touch_q" in memo else left_face(state, -TOUCH_DEPTH)
            return compose(memo["left_close"], 0.0, right_home())

        def lift(state):
            pad = state.memo["grasp_pad"] + np.array([0.0, 0.0, LIFT])
            left = place_pad(arm, 0, pad, state.memo["grasp_heading"], 0.0, state.memo, "left")
            return compose(left, 0.0, right_home())

        def present(state):
            pad, heading = hold_pose(state.memo)
            left = place_pad(arm, 0, pad, heading, 0.0, state.memo, "left")
            state.memo["left_hold"] = left
            return compose(left, 0.0, right_home())

        def left_held(state) -> np.ndarray:
            return state.memo["left_hold"]

        def right_plug(state, dx: float, opening: float, rise: float = 0.0, key: str = "right") -> np.ndarray:
            """Right setpoint (7,) with its pad centre `dx` outside touching the plug's end (as
            observed now), the gripper along the strip axis, pitched by the posture."""
            plug, axis = state.obs["object_state"][:3], strip_frame(state.obs["object_state"])[1]
            pad = plug + (PLUG_HALF[0] + PAD_RADIUS + dx) * axis
            if key == "right":
                state.memo["plug_pad"], state.memo["plug_axis"] = pad, axis
            else:
                pad = pad + np.array([0.0, 0.0, rise])
            q = place_pad(arm, 1, pad, heading_of(-axis), right_pitch(state.s), state.memo, key)
            state.memo.setdefault("right", state.memo[key].copy())  # the same wrist branch
            return np.concatenate([q, [opening]])

        def r_reach(state):
            """12 cm out along the strip's axis and 4 cm higher: the way in keeps clear of the strip."""
            right = right_plug(state, 0.12, 1.0, rise=0.04, key="right_reach")
            return compose(left_held(state), 0.0, right)

        def r_approach(state):
            return compose(left_held(state), 0.0, right_plug(state, 0.04, 1.0))

        def r_touch(state):
            return compose(left_held(state), 0.0, right_plug(state, -0.005, 1.0))

        def r_close(state):
            memo = state.memo
            if "right_close" not in memo:
                memo["right_close"] = right_plug(state, -0.005, 0.0)
            return compose(left_held(state), 0.0, memo["right_close"])

        def pull(state):
            memo = state.memo
            axis = memo["plug_axis"]
            if "pull_left" not in memo:
                pad, heading = hold_pose(memo)
                reaction = np.concatenate([-PULL_FORCE * axis, np.zeros(3)])
                memo["pull_left"] = place_pad(arm, 0, pad, heading, 0.0, memo, "left", reaction)
            # a fixed setpoint PULL_TRAVEL beyond the plug at the grasp (a setpoint that follows the
            # plug out lets every posture pull it: the force left after the travel decides)
            pad = memo["plug_pad"] + PULL_TRAVEL * axis
            wrench = np.concatenate([PULL_FORCE * axis, np.zeros(3)])
            right = place_pad(arm, 1, pad, heading_of(-axis), right_pitch(state.s), memo, "right", wrench)
            return compose(memo["pull_left"], 0.0, np.concatenate([right, [0.0]]))

        def left_closed(state) -> bool:
            return bool(state.obs["qpos"][6] < CLOSED)

        def right_closed(state) -> bool:
            return bool(state.obs["qpos"][13] < CLOSED)

        def lifted(state) -> bool:
            return bool(state.obs["object_state"][6] > TABLE_TOP_Z + STRIP_HALF[2] + 0.5 * LIFT)

        def pulled(state) -> bool:
            return bool(state.obs["object_state"][3] > PULL_OUT + 0.005)

        return [
            Phase("over_strip", 12, hover, correct="left"),
            Phase("approach_strip", 8, approach),
            Phase("touch_strip", TOUCH_NOMINAL, touch, until=strip_pushed, max_wait=8),
            Phase("close_left", 5, close, until=left_closed, max_wait=8),
            Phase("lift", 10, lift, until=lifted, max_wait=6),
            Phase("present", 14, present, max_wait=4),
            Phase("reach_plug", 10, r_reach, correct="right"),
            Phase("approach_plug", 8, r_approach),
            Phase("touch_plug", 8, r_touch, max_wait=4),
            Phase("close_right", 5, r_close, until=right_closed, max_wait=8),
            Phase("pull", 20, pull, until=pulled, max_wait=10),
        ]
