"""Box lifting (symmetric, BAM): both hands squeeze a heavy, slippery box from its sides and lift it.

The box (30 cm between the hands' faces, 9 cm deep, 40 cm tall) stands on the table anywhere in
x +-5 cm, y 0.39-0.61 m (10 x 22 cm) with its yaw in +-30 deg. The hands' flat palm pads press its
two 9 x 40 cm faces along the box's own x axis (the squeeze axis follows the yaw: the hands head
along it, not along the azimuth from their bases, see `place_pad`), 0.34 m above the table, and
lift it. Each hand must press with at least m g / (2 mu) for the box's mass m (the hidden
difficulty, drawn per episode and applied only after the scene has settled, so that it never shows
in the observation) and mu = 0.15. The expert commands its squeeze as a force (servo setpoints
offset by Kp^-1 J^T f), so the torque limits cut the squeeze where the posture's force capacity
along the squeeze axis is small: level grippers (the compatible posture) press far harder than
steeply pitched ones (static capacity along the squeeze axis about 420-680 N level, 150-280 N at
pitch 1-1.3; the elbow or the wrist saturates first). The mass range, 3-7.5 kg (x0.57-1.43 of
its 5.25 kg middle; needed squeeze 98-245 N per hand, the expert commands 420 N), makes posture a
margin: light boxes (about 3-3.5 kg) lift in every posture, middle ones up to pitch about 0.5,
heavy ones only with level hands; with the torque limits raised tenfold the steep expert lifts
them too. The posture map s -> pitch is piecewise linear, continuous and increasing: -0.05 rad at
s = 0, 0.05 at 0.25, 0.25 at 0.5, 0.5 at 0.72, 0.95 at 0.8, 1.05 at 1 (flat over the compatible
and middle ranges, steep into the incompatible one, so that kept mixed demonstrations hold many
postures above 0.5 while the incompatible band fails on most masses).

The expert is closed loop: it re-plans the hands' faces from the box's observed pose at every
step while it clears, approaches (with the operator's corrections) and closes on them; then it
squeezes where the faces were when it closed on them (chasing a sliding box with a force offset
would push it out of the grip), waits until the box starts to rise in its grip or the arms have
stopped closing (the squeeze has built up), lifts it and holds it up.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch

from manidp.sim.ik import gripper_rotation, solve_ik
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_HALF_HEIGHT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks.base import Task, TaskInfo

HALF_SIZE = np.array([0.151, 0.045, 0.20])  # m, box half extents (x between the hands)
GRASP_Z = 0.34  # m above the table: where the expert presses the faces
FRICTION = 0.15
MASS_RANGE = (3.0, 7.5)  # kg, the hidden difficulty
MEAN_MASS = 0.5 * (MASS_RANGE[0] + MASS_RANGE[1])  # the demand the TCI measures against
GRAVITY = 9.81
LIFT_HEIGHT = 0.06  # m above its start for success
PLACE_X = (-0.05, 0.05)  # m, world x of the box centre
PLACE_Y = (0.39, 0.61)  # m, world y of the box centre
YAW_RANGE = math.radians(30.0)  # rad, half-range of the box's yaw
# gripper pitch (rad) of the expert as a function of the posture s in [0, 1], piecewise linear
# (continuous): level hands (high force capacity along the squeeze axis) at s = 0, steep ones at 1
POSTURE_KNOTS = (0.0, 0.25, 0.5, 0.72, 0.8, 1.0)
PITCH_KNOTS = (-0.05, 0.05, 0.25, 0.5, 0.95, 1.05)
SQUEEZE_FORCE = 420.0  # N: the expert's commanded squeeze per hand
HOLD_FORCE = 0.0  # N: the expert's commanded upward force per hand while pressing
CLEAR_GAP = 0.10  # m: the hands first come to this far out of the faces
APPROACH_GAP = 0.02  # m: then this far, before closing on them
START_PAD_X = 0.36  # m: the start posture's pads, level, this far out on both sides of x = 0
LIFT = 0.11  # m: how far the expert lifts (the box creeps about 1 cm in the pads)
HELD_RISE = 0.004  # m: the box has risen this much in the grip: it is held
SETTLED_SPEED = 0.02  # rad/s: or the arms' joints all move slower than this: the squeeze is built
REST_Z = TABLE_TOP_Z + HALF_SIZE[2]
STEEP_PITCH = 1.2  # rad: where `first_solution` starts its continuation


def box_yaw(quat: np.ndarray) -> float:
    """Yaw (rad) of the box's x axis from its quaternion (w, x, y, z), folded into [-pi/2, pi/2]
    (the box is symmetric under a half turn)."""
    w, x, y, z = quat
    ax = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z)])
    yaw = math.atan2(ax[1], ax[0])
    if yaw > math.pi / 2:
        yaw -= math.pi
    elif yaw < -math.pi / 2:
        yaw += math.pi
    return yaw


def place_pad(
    arm,
    side: int,
    pad_centre: np.ndarray,
    heading: float,
    pitch: float,
    q_start: np.ndarray,
    iterations: int = 15,
) -> np.ndarray:
    """Servo setpoint (6,) of arm `side` putting its pad's centre (world, m; the pad plate's centre,
    1.5 PAD_RADIUS in front of the end-effector site) at `pad_centre` with the
    gripper's x axis heading along the world azimuth `heading` (rad; the left hand's: it points
    toward +x at 0, the right hand's toward -x) and pitched down by `pitch`. Unlike
    `manidp.sim.ik.place_hand` the heading is free, so the pads can face a yawed box's faces."""
    rot = gripper_rotation(
        side, torch.tensor(heading, dtype=torch.float64), torch.tensor(pitch, dtype=torch.float64)
    )
    site = torch.as_tensor(np.asarray(pad_centre), dtype=torch.float64) - 1.5 * PAD_RADIUS * rot[:, 0]
    q, err = solve_ik(
        arm, side, site, rot, torch.as_tensor(q_start, dtype=torch.float64), iterations=iterations, tol=1e-4
    )
    if float(err) > 1e-3 and iterations < 100:  # lost the branch (a joint limit): start afresh
        return first_solution(arm, side, pad_centre, heading, pitch)
    return q.numpy()


def first_solution(arm, side: int, pad_centre: np.ndarray, heading: float, pitch: float) -> np.ndarray:
    """The hand's first IK solution in an episode (later ones warm-start from it): of many starts,
    the exact solution nearest to the unyawed hand's (heading 0, which the home posture reaches),
    so that the arm's configuration varies continuously with the posture and the box's pose."""
    home = arm.home.numpy()[7 * side : 7 * side + 6]
    # the reference, by continuation from a steep, unyawed hand with the wrist bent down (forearm
    # roll near 0): pitched to `pitch`, then turned to `heading`; so the wrist never takes its
    # flipped branch (roll near pi, wrist angle negated), which a level hand reaches just as well
    ref = home.copy()
    ref[4] = STEEP_PITCH
    for p in np.linspace(STEEP_PITCH, pitch, 4):
        ref = place_pad(arm, side, pad_centre, 0.0, float(p), ref, iterations=150)
    for h in np.linspace(0.0, heading, 4)[1:]:
        ref = place_pad(arm, side, pad_centre, float(h), pitch, ref, iterations=150)
    rng = np.random.default_rng(17 + side)
    lower, upper = arm.limits.lower[side].numpy(), arm.limits.upper[side].numpy()
    # the reference and its neighbours (the wrist's roll and rotation turned to follow the yaw),
    # the home posture, and random starts
    near = ref[None] + np.outer(np.linspace(-1.0, 1.0, 6), [0.0, 0.0, 0.0, 1.0, 0.0, -1.0]) * abs(heading)
    # (and, where the unflipped branch cannot reach, the unyawed hand's solution from home)
    from_home = place_pad(arm, side, pad_centre, 0.0, pitch, home, iterations=300)
    starts = np.concatenate(
        [ref[None], near, home[None], from_home[None], rng.uniform(lower, upper, (16, 6))]
    )
    rot = gripper_rotation(
        side, torch.tensor(heading, dtype=torch.float64), torch.tensor(pitch, dtype=torch.float64)
    )
    site = torch.as_tensor(np.asarray(pad_centre), dtype=torch.float64) - 1.5 * PAD_RADIUS * rot[:, 0]
    q, err = solve_ik(arm, side, site.expand(len(starts), 3), rot, torch.from_numpy(starts), iterations=200)
    q, err = q.numpy(), err.numpy()
    cost = np.abs(q - ref).sum(-1) + 1e3 * (err > 1e-4) + 1e3 * err
    best = int(np.argmin(cost))
    if err[best] > 1e-3 and pitch > 0.3:  # none reached it: continue from a less steep hand
        q0 = first_solution(arm, side, pad_centre, heading, pitch - 0.3)
        for p in np.linspace(pitch - 0.3, pitch, 4)[1:]:
            q0 = place_pad(arm, side, pad_centre, heading, float(p), q0, iterations=150)
        return q0
    return q[best]


def pad_target(
    side: int, centre: np.ndarray, yaw: float, pitch: float, gap: float, lift: float = 0.0
) -> np.ndarray:
    """World position (3,) [m] of arm `side`'s pad centre for a box at `centre` (m) with its yaw
    (rad): on the box's x axis, the pad's edge nearest the face (its top edge once pitched by
    `pitch`) `gap` m out of the face, `lift` m above the grasp height."""
    sign = -1.0 if side == 0 else 1.0
    normal = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    reach = 0.5 * PAD_RADIUS * math.cos(pitch) + PAD_HALF_HEIGHT * abs(math.sin(pitch))
    pad = np.asarray(centre, dtype=np.float64) + sign * (HALF_SIZE[0] + gap + reach) * normal
    pad[2] = TABLE_TOP_Z + GRASP_Z + lift
    return pad


def posture_pitch(s: float) -> float:
    """The expert's gripper pitch (rad) at posture s in [0, 1]."""
    return float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))


class BoxLifting(Task):
    info = TaskInfo(
        name="box_lifting",
        coordination="symmetric",
        representation="bam",
        directions=((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        kinds=("force", "force"),
        # squeeze: both hands together m g / mu (each m g / (2 mu)); lift: m g; at the mean mass
        demands=(MEAN_MASS * GRAVITY / FRICTION, MEAN_MASS * GRAVITY),
        episode_steps=100,
        difficulty=MASS_RANGE,
        difficulty_name="box mass [kg]",
        object_state="box position (3) [m] and orientation quaternion w, x, y, z (4)",
        description="squeeze the box between both hands along its x axis and lift it by 6 cm",
        limit="torque",
        loose_objects=("box",),
        yaw_range=YAW_RANGE,
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        body = spec.worldbody.add_body(name="box", pos=[0.0, 0.5, REST_Z])
        body.add_freejoint(name="box_joint")
        body.mass = MEAN_MASS
        body.ipos = [0.0, 0.0, 0.0]
        body.iquat = [1.0, 0.0, 0.0, 0.0]
        body.inertia = self._inertia(MEAN_MASS)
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

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        x, y = rng.uniform(*PLACE_X), rng.uniform(*PLACE_Y)
        yaw = rng.uniform(-YAW_RANGE, YAW_RANGE)
        data.qpos[self.qadr : self.qadr + 7] = [x, y, REST_Z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        self.start_z = REST_Z

    def initial_arm_qpos(self, arm, rng: np.random.Generator) -> np.ndarray:
        """Both hands level, wide apart (pads at x = -+START_PAD_X, y = 0.5, 0.30 m up): clear of
        every placement of the box."""
        home = arm.home.numpy()
        out = []
        for side, sign in ((0, -1.0), (1, 1.0)):
            pad = np.array([sign * START_PAD_X, 0.5, TABLE_TOP_Z + 0.30])
            out.append(place_pad(arm, side, pad, 0.0, 0.3, home[7 * side : 7 * side + 6], iterations=300))
        return np.concatenate(out)

    def sample_difficulty(self, rng: np.random.Generator) -> float:
        """The mass, uniform over `info.difficulty`, from the episode generator's SECOND draw (the
        first one is discarded: it once tied the mass to the expert's posture draw; kept so that
        the tuning seeds' masses stay as they were measured)."""
        rng.uniform()
        return float(rng.uniform(*self.info.difficulty))

    def apply_difficulty(self, model: mujoco.MjModel, data: mujoco.MjData, value: float) -> None:
        model.body_mass[self.body] = value
        model.body_inertia[self.body] = self._inertia(value)

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return data.qpos[self.qadr : self.qadr + 7].copy()

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(data.qpos[self.qadr + 2] - self.start_z > LIFT_HEIGHT)

    def expert_phases(self, arm, obs, style) -> list:
        """Approach the box's faces along its observed squeeze axis, close on them, press (a force
        command) until the box rises in the grip, lift from where it was held, hold; the gripper
        pitch comes from the posture s at each step."""
        from manidp.sim.experts import Phase  # here: experts imports the task registry

        home = arm.home.numpy()
        start_z = float(obs["object_state"][2])

        def hands(state, gap: float, lift: float, press: bool, pose=None) -> np.ndarray:
            box = state.obs["object_state"] if pose is None else pose
            centre, yaw = np.asarray(box[:3], dtype=np.float64), box_yaw(box[3:7])
            normal = np.array([math.cos(yaw), math.sin(yaw), 0.0])  # box x: from the left face to the right
            pitch = posture_pitch(state.s)
            target = home.copy()
            for side, sign in ((0, -1.0), (1, 1.0)):
                pad = pad_target(side, centre, yaw, pitch, gap, lift)
                wrench = None
                if press:
                    force = -sign * SQUEEZE_FORCE * normal + np.array([0.0, 0.0, HOLD_FORCE])
                    wrench = np.concatenate([force, np.zeros(3)])
                key = f"q{side}"
                if key not in state.memo:  # the episode's first plan: a posture of the family
                    state.memo[key] = first_solution(arm, side, pad, yaw, pitch)
                q = place_pad(arm, side, pad, yaw, pitch, state.memo[key])
                state.memo[key] = q  # warm start for the next step (without the force offset)
                if wrench is not None:
                    q = _force_offset(arm, side, q, wrench)
                target[7 * side : 7 * side + 6] = q
            target[6] = target[13] = 0.0  # grippers closed: the pads do the work
            return target

        def clear(state):
            return hands(state, CLEAR_GAP, 0.0, False)

        def approach(state):
            return hands(state, APPROACH_GAP, 0.0, False)

        def close(state):
            return hands(state, 0.0, 0.0, False)

        def press(state):
            # squeeze where the faces were when the hands closed on them: chasing the box's observed
            # pose with a force offset would push a box that slides a little further out of the grip
            pose = state.memo.setdefault("grip", state.obs["object_state"].copy())
            return hands(state, 0.0, 0.0, True, pose)

        def risen(state):
            # held: the box has started to rise in the grip, or the hands have stopped closing
            # on it (the squeeze has built up)
            rise = float(state.obs["object_state"][2]) - start_z
            arms = np.abs(np.asarray(state.obs["qvel"])[np.r_[0:6, 7:13]])
            return rise > HELD_RISE or float(arms.max()) < SETTLED_SPEED

        def lift(state):
            # from where the hands squeeze it (the faces as they closed on them)
            pose = state.memo.get("grip")
            if pose is None:
                pose = state.memo.setdefault("grip", state.obs["object_state"].copy())
            return hands(state, 0.0, LIFT, True, pose)

        def lifted(state):
            return float(state.obs["object_state"][2]) - start_z > LIFT_HEIGHT + 0.01

        return [
            Phase("clear", 12, clear, max_wait=0),
            Phase("approach", 10, approach, correct=True, max_wait=0),
            Phase("close", 8, close, max_wait=0),
            Phase("press", 8, press, until=risen, max_wait=12),
            Phase("lift", 16, lift, until=lifted, max_wait=10),
            Phase("hold", 8, lift, max_wait=0),
        ]


def _force_offset(arm, side: int, q: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """q + Kp^-1 J^T wrench: the setpoint whose servos exert the wrench's joint torques."""
    qt = torch.as_tensor(q, dtype=torch.float64)
    zeros = torch.zeros_like(qt)
    jac = arm.jacobians(torch.cat([qt, zeros] if side == 0 else [zeros, qt]))[side]
    tau = jac.T @ torch.as_tensor(wrench, dtype=torch.float64)
    return (qt + tau / torch.tensor(ARM_KP, dtype=torch.float64)).numpy()
