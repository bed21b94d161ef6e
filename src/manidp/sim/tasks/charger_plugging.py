"""Charger plugging (asymmetric, BRM): the left hand picks up a socket, the right picks up a charger
and pushes its prong into the socket.

Both objects start free on the table. The socket (a 10 x 6 x 6 cm block with a 14 mm square bore
5 cm deep, its mouth facing the right arm, on a 7 x 8 x 11 cm rubber-soled foot that raises the
block's centre to 14 cm; 1 kg, so a pad's touch does not slide it away) is a fixture-like object
placed over +-5 cm in x and y (no yaw); the charger (0.4 kg: an upright cylinder housing, radius 3
cm, 14 cm tall, an 8 mm square prong 5 cm long sticking out of it 4 cm above the housing's centre)
is a loose object placed over 10 x 20 cm (x +-5, y +-10 cm) with yaw +-30 deg. Nothing is attached
at reset. Each hand grasps its object by a real closing grasp (`WeldGrasp`: the palm pad touches
the object, the gripper closes, the pad barely moves): the left with a level gripper on the
socket's back face, the right on the housing's top rim (the side facing the right arm) with its
gripper pitched by its posture habit (`posture_pitch`, -0.05 .. 1.4 rad, continuous). The grasp
keeps that pitch: when the prong is later aligned with the bore (horizontal), the right gripper is
pitched by the same angle, so the posture is the hand's pitch about the prong's cross axis.

The left lifts the socket straight up from where it stood until the block's centre is at 31 cm
and holds it there; the right lifts the charger, brings the prong 4 cm in front of the mouth,
aligned with the bore as observed (the object state holds the prong tip's and the mouth's poses),
corrects the remaining tip error from what it sees, enters the mouth and pushes, commanding the
push as a force through its position servos (setpoint offset Kp^-1 J^T f) while the left servos
push back. The tight fit is a sleeve on a slide joint along the
bore with friction loss, the hidden difficulty. It engages (a weld of the charger to the sleeve)
only when the prong's tip is in the bore (within 3 mm of its axis, 0-5 cm inside the mouth, within
0.15 rad of the axis) and moves slowly relative to it (under 6 cm/s); then the prong stops
colliding with the walls. Success: the fit pushed 2.5 cm in.

Feedback the expert needs (besides the objects' observed poses): each pad creeps in until it
feels its object, presses 3 mm on while the gripper closes, and retries a missed grasp (opens,
backs off, comes in again); the prong's lateral error to the bore is corrected from the observed
tip (an integral correction), and a tip that is off the axis when entering backs out 1 cm and
realigns. The operator's setpoint noise is left out while aligning and entering (an operator
holds still there), not elsewhere. The housing and the socket's back face find contacts 4 mm
early (margin, gap): a pad pressed on the housing's rim otherwise flickers in and out of touch
every physics step and the grasp, which needs a touch that began open, never engages. The IK is
warm-started each control step (15 iterations) and restarts from home when it ends more than
1 cm / 0.01 rad off (a warm start can run into a joint limit); an episode costs ~1-2 s of CPU.

The push: the position part of the right setpoint follows the prong 1 cm ahead of its depth and
holds the mouth's pose as seen when the push began (a far setpoint adds the servos' anisotropic
stiffness force, mostly off the axis, and a setpoint following the sagging socket gives the pair
no support: both made the held pair sink 10 cm); the push is the force offset Kp^-1 J^T f
(460 N along the bore's axis, fixed at the push's start), the left pushing back the same way.

Posture as a margin: the right gripper's grasp pitch sets the right arm's torque-limited push
capacity along the bore (measured with the steady expert, seeds 60000-60012: level s = 0 inserts
against 300 N and mostly 380 N, s = 0.5 against 200 N not 300 N, s = 1 against 150 N not 200 N;
the elbows sit at their 59 N m limit when it stalls). The fit's friction is drawn from 100-300 N
(0.5-1.5 x the nominal 200 N), chosen from those capacities: at the easy end every posture
inserts, at the hard end only the compatible band. With the torque limits raised tenfold the
steep posture inserts against 260 N; at 320 N it still stalls (another limit, not torque, caps
it near 300 N there: not examined). Measured (operator style, tuning seeds 60100-60555): see the
lead's validation; the kept mixed demonstrations' spread is the weak point (about 0.2 of them
with s > 0.5, posture std about 0.18-0.21: the capacity falls steeply between s = 0.5 and 0.75).
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from manidp.robot import DualArm
from manidp.sim.experts import ExpertState, Phase
from manidp.sim.ik import gripper_rotation, solve_ik
from manidp.sim.scene import ARM_KP, OBJECT_BIT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks.base import Task, TaskInfo
from manidp.sim.tasks.grasp import WeldGrasp
from manidp.sim.tasks.welds import weld_at_current_pose

SOCKET_HALF = np.array([0.05, 0.03, 0.03])  # m, the socket block (x along the bore)
FOOT_HALF = np.array([0.035, 0.04, 0.055])  # m, the socket's foot under the block
FOOT_X = -0.015  # m, the foot's centre along the bore (set back from the mouth)
SOCKET_Z = TABLE_TOP_Z + 2 * FOOT_HALF[2] + SOCKET_HALF[2]  # block centre height when standing
PRONG_HALF = np.array([0.025, 0.004, 0.004])  # m
HOUSING_RADIUS = 0.03  # m, the charger's housing: an upright cylinder
HOUSING_HALF = np.array([HOUSING_RADIUS, HOUSING_RADIUS, 0.07])  # m
PRONG_Z = 0.04  # m, the prong's axis above the housing's centre
PRONG_TIP = np.array([HOUSING_HALF[0] + 2 * PRONG_HALF[0], 0.0, PRONG_Z])  # charger frame
GRASP_EDGE = np.array([-HOUSING_HALF[0], 0.0, HOUSING_HALF[2]])  # back-top edge, charger frame
# engagement of the fit: tip in the mouth, aligned, slow
ENGAGE_LATERAL = 0.003  # m
ENGAGE_AXIAL = (0.0, 0.05)  # m inside the mouth: anywhere in the bore
ENGAGE_ANGLE = 0.15  # rad
ENGAGE_SPEED = 0.06  # m/s
NEAR_MOUTH = 0.03  # m: beyond this distance of the tip from the mouth nothing can engage
BORE_HALF = PRONG_HALF[1] + ENGAGE_LATERAL
BORE_DEPTH = ENGAGE_AXIAL[1]  # m
CONTACT_SOLREF = (0.004, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
HOUSING_SOLREF = (0.01, 1.0)
TOUCH_MARGIN = 0.004  # m
DEPTH = 0.025  # m of fit travel for success
FIT_TRAVEL = 0.04  # m, the sleeve's range
SOCKET_MASS = 1.0  # kg: a charging dock, heavy enough not to slide away from a pad's touch
CHARGER_MASS = 0.4  # kg
FIT_FRICTION = 200.0  # N, nominal: the middle of the range
FRICTION_RANGE = (100.0, 300.0)  # N, 0.5-1.5 x nominal (see the module docstring)
GRASP_SOLREF = (-3.0e4, -4.0e2)  # stiff grasps: the push load (up to ~650 N) stretches them ~3 mm
# placement (world, m): the socket block's centre and the charger housing's centre
SOCKET_AT = np.array([-0.10, 0.5])
SOCKET_RANGE = np.array([0.05, 0.05])  # +-
CHARGER_AT = np.array([0.12, 0.5])
CHARGER_RANGE = np.array([0.05, 0.10])  # +- (10 x 20 cm)
CHARGER_YAW = np.deg2rad(30.0)  # +-
HOLD_Z = 0.31  # m, the socket block's centre height while held
PUSH_FORCE = 460.0  # N, the expert's commanded push
PUSH_LEAD = 0.01  # m, the push's position setpoint ahead of the prong's depth
SOCKET_GEOMS = tuple(f"socket_{n}" for n in ("back", "top", "bottom", "left", "right", "foot"))
# approach stages of the grasps: (distance behind the grasped face, height above it) [m]
APPROACH = {"reach": (0.08, 0.08), "descend": (0.03, 0.0), "touch": (0.0, 0.0)}
CREEP_FROM, CREEP_STEP, CREEP_MAX = 0.012, 0.0015, 0.008  # m: the final approach, felt (see creep)
CORRECT_GAIN = 0.25  # per control step: the integral correction of the tip's observed lateral error
ENTER_LATERAL = 0.0025  # m: a tip further off the bore's axis than this backs out while entering
ENTER_BACKOFF = 0.01  # m in front of the mouth, where it realigns
REGRIP_AFTER, REGRIP_OPEN = 8, 3  # control steps: a missed grasp is retried (see regrip)
REGRIP_BACK = 0.012  # m the pad backs off when it retries
CREEP_PRESS = 0.003  # m pressed on past the felt touch while the gripper closes
IK_ITERATIONS = 15  # warm-started every control step: a few iterations converge
IK_RETRY_ERROR = 0.01  # IK error (m / rad) above which the solve restarts from the home posture
POSTURE_KNOTS = (0.0, 0.25, 0.75, 1.0)
PITCH_KNOTS = (-0.05, 0.12, 1.0, 1.4)  # rad, the right gripper's pitch at the grasp


def posture_pitch(s: float) -> float:
    """The right gripper's grasp pitch (rad) for posture s in [0, 1] (continuous, increasing)."""
    return float(np.interp(s, POSTURE_KNOTS, PITCH_KNOTS))


class ChargerPlugging(Task):
    info = TaskInfo(
        name="charger_plugging",
        coordination="asymmetric",
        representation="brm",
        directions=((1.0, 0.0, 0.0),),
        kinds=("force",),
        demands=(FIT_FRICTION,),  # N, the middle of the insertion-friction range
        episode_steps=170,
        difficulty=FRICTION_RANGE,
        difficulty_name="insertion friction [N]",
        object_state="prong tip position (3) [m], charger orientation quaternion w x y z (4), socket mouth "
        "position (3) [m], socket orientation quaternion (4), insertion depth (1) [m], fit engaged (1), "
        "left grasp (1), right grasp (1), left pad touches the socket (1), right pad touches the charger (1)",
        description="pick up the socket with the left hand, the charger with the right, and push the "
        "charger's prong 2.5 cm into the socket",
        loose_objects=("charger",),
        fixtures=("socket",),
        yaw_range=float(CHARGER_YAW),
    )

    def __init__(self) -> None:
        self.grasps = (
            WeldGrasp("socket_grasp", "left", "socket", SOCKET_GEOMS, solref=GRASP_SOLREF),
            WeldGrasp(
                "charger_grasp", "right", "charger", ("charger_housing", "charger_prong"), solref=GRASP_SOLREF
            ),
        )

    # ------------------------------------------------------------------ model
    def add_objects(self, spec: mujoco.MjSpec) -> None:
        self._add_socket(spec)
        self._add_charger(spec)
        spec.add_equality(
            name="charger_fit",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1="socket_sleeve",
            name2="charger",
            active=False,
            solref=[0.004, 1.0],
        )
        for grasp in self.grasps:
            grasp.add(spec)

    @staticmethod
    def _geom(body, name, half, pos, rgba=(0.95, 0.95, 0.9, 1), collides=True) -> None:
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(half),
            pos=list(pos),
            rgba=list(rgba),
            contype=OBJECT_BIT if collides else 0,
            conaffinity=OBJECT_BIT if collides else 0,
            solref=CONTACT_SOLREF,
            solimp=CONTACT_SOLIMP,
        )

    def _add_socket(self, spec: mujoco.MjSpec) -> None:
        socket = spec.worldbody.add_body(name="socket", pos=[SOCKET_AT[0], SOCKET_AT[1], SOCKET_Z])
        socket.add_freejoint(name="socket_joint")
        sx, sy, sz = SOCKET_HALF
        wall_x = sx - BORE_DEPTH / 2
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
            ("foot", FOOT_HALF, [FOOT_X, 0, -sz - FOOT_HALF[2]]),
        )
        for name, half, pos in blocks:
            ChargerPlugging._geom(socket, f"socket_{name}", half, pos)
            if name == "back":  # the face the left pad grasps: its touch must not flicker either
                socket.geoms[-1].margin, socket.geoms[-1].gap = TOUCH_MARGIN, TOUCH_MARGIN - 0.001
        socket.geoms[-1].friction = [1.5, 0.005, 0.0001]  # the foot: a rubber base
        socket.mass, socket.explicitinertial = SOCKET_MASS, True
        socket.ipos = [0.0, 0.0, -0.03]
        socket.inertia = _box_inertia(SOCKET_MASS, np.array([0.08, 0.04, 0.07]))
        socket.add_site(name="socket_mouth", pos=[sx, 0.0, 0.0], size=[0.004, 0, 0])
        sleeve = socket.add_body(name="socket_sleeve", pos=[sx, 0.0, 0.0])
        fit = sleeve.add_joint(
            name="socket_fit",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[-1, 0, 0],  # positive travel goes into the bore
            range=[0.0, FIT_TRAVEL],
            frictionloss=FIT_FRICTION,
            damping=20.0,
            armature=1.0,
        )
        fit.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        sleeve.mass, sleeve.ipos, sleeve.inertia, sleeve.explicitinertial = 0.01, [0, 0, 0], [1e-6] * 3, True

    def _add_charger(self, spec: mujoco.MjSpec) -> None:
        charger = spec.worldbody.add_body(
            name="charger", pos=[CHARGER_AT[0], CHARGER_AT[1], TABLE_TOP_Z + HOUSING_HALF[2]]
        )
        charger.add_freejoint(name="charger_joint")
        charger.mass, charger.ipos, charger.explicitinertial = CHARGER_MASS, [0, 0, -0.03], True
        charger.inertia = _box_inertia(CHARGER_MASS, HOUSING_HALF)
        charger.add_geom(
            name="charger_housing",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[HOUSING_RADIUS, HOUSING_HALF[2], 0],
            rgba=[0.15, 0.15, 0.15, 1],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
            solref=HOUSING_SOLREF,  # softer than the prong's: a pressed pad keeps touching, no chatter
            margin=TOUCH_MARGIN,  # contacts are found 3 mm before they push: a pressing pad's touch
            gap=TOUCH_MARGIN - 0.001,  # does not flicker on the rim (a cylinder edge contact)
        )
        self._geom(
            charger,
            "charger_prong",
            PRONG_HALF,
            [HOUSING_HALF[0] + PRONG_HALF[0], 0, PRONG_Z],
            (0.8, 0.7, 0.3, 1),
        )
        charger.add_site(name="charger_tip", pos=list(PRONG_TIP), size=[0.003, 0, 0])

    def bind(self, model: mujoco.MjModel) -> None:
        self.weld = model.equality("charger_fit").id
        fit = model.joint("socket_fit").id
        self.fit_qadr, self.fit_dof = model.jnt_qposadr[fit], model.jnt_dofadr[fit]
        self.socket_qadr = model.jnt_qposadr[model.joint("socket_joint").id]
        self.charger_qadr = model.jnt_qposadr[model.joint("charger_joint").id]
        self.tip, self.mouth = model.site("charger_tip").id, model.site("socket_mouth").id
        self.charger, self.socket = model.body("charger").id, model.body("socket").id
        self.prong = model.geom("charger_prong").id
        self.prong_collision = (model.geom_contype[self.prong], model.geom_conaffinity[self.prong])
        for grasp in self.grasps:
            grasp.bind(model)
        self.engaged = False

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        data.eq_active[self.weld] = 0
        for grasp in self.grasps:
            grasp.reset(data)
        model.geom_contype[self.prong], model.geom_conaffinity[self.prong] = self.prong_collision
        data.qpos[self.fit_qadr] = 0.0
        sxy = SOCKET_AT + rng.uniform(-SOCKET_RANGE, SOCKET_RANGE)
        data.qpos[self.socket_qadr : self.socket_qadr + 7] = [sxy[0], sxy[1], SOCKET_Z, 1, 0, 0, 0]
        cxy = CHARGER_AT + rng.uniform(-CHARGER_RANGE, CHARGER_RANGE)
        heading = np.pi + rng.uniform(-CHARGER_YAW, CHARGER_YAW)  # the prong points toward the left arm
        quat = [np.cos(heading / 2), 0.0, 0.0, np.sin(heading / 2)]
        data.qpos[self.charger_qadr : self.charger_qadr + 7] = [cxy[0], cxy[1], HOUSING_HALF[2], *quat]
        self.engaged = False

    def apply_difficulty(self, model: mujoco.MjModel, data: mujoco.MjData, value: float) -> None:
        model.dof_frictionloss[self.fit_dof] = value

    # ------------------------------------------------------------------ physics
    def _tip_in_mouth(self, data: mujoco.MjData) -> tuple[np.ndarray, float]:
        """Tip position in the mouth frame (x out of the bore) and the prong's angle to the bore axis."""
        rot = data.site_xmat[self.mouth].reshape(3, 3)
        local = rot.T @ (data.site_xpos[self.tip] - data.site_xpos[self.mouth])
        prong = data.xmat[self.charger].reshape(3, 3)[:, 0]
        return local, float(np.arccos(np.clip(-prong @ rot[:, 0], -1.0, 1.0)))

    def physics_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        for grasp in self.grasps:
            grasp.update(model, data)
        if not self.engaged:
            self._engage_fit(model, data)

    def _engage_fit(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        gap = data.site_xpos[self.tip] - data.site_xpos[self.mouth]
        if gap @ gap > NEAR_MOUTH**2:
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
        weld_at_current_pose(model, data, self.weld)
        model.geom_contype[self.prong] = model.geom_conaffinity[self.prong] = 0
        self.engaged = True

    def object_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        c, s = self.charger_qadr, self.socket_qadr
        return np.concatenate(
            [
                data.site_xpos[self.tip],
                data.qpos[c + 3 : c + 7],
                data.site_xpos[self.mouth],
                data.qpos[s + 3 : s + 7],
                [data.qpos[self.fit_qadr], float(self.engaged)],
                [float(g.active(data)) for g in self.grasps],
                [float(g.touching(data)) for g in self.grasps],
            ]
        )

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(data.qpos[self.fit_qadr] > DEPTH)

    # ------------------------------------------------------------------ expert
    def expert_phases(self, arm: DualArm, obs: dict, style) -> list[Phase]:
        """Both hands reach behind their objects, touch, close (until both grasps hold), lift; the
        right brings the prong 4 cm in front of the mouth, aligned with the bore as observed, and
        settles (correcting the tip's observed error) until the tip is on the bore's axis, enters
        (until the fit engages) and pushes (until the depth is reached)."""
        home = arm.home.numpy()
        q_start = np.asarray(obs["qpos"], dtype=np.float64).copy()
        right_base = (arm.chain.base[1] @ arm.chain.fixed[1, 0])[:3, 3].numpy()

        def ik(state: ExpertState, side: int, site: np.ndarray, rot: np.ndarray) -> np.ndarray:
            key = ("ik", side)
            q0 = state.memo.get(key, home[7 * side : 7 * side + 6])
            target = (torch.from_numpy(site), torch.from_numpy(rot))
            q, err = solve_ik(arm, side, *target, torch.from_numpy(q0), iterations=IK_ITERATIONS)
            if float(err.max()) > IK_RETRY_ERROR:  # the warm start ran into a limit: start afresh
                q2, err2 = solve_ik(
                    arm, side, *target, torch.from_numpy(home[7 * side : 7 * side + 6]), iterations=150
                )
                if float(err2.max()) < float(err.max()):
                    q = q2
            state.memo[key] = q.numpy()
            return q.numpy()

        def pushed(q: np.ndarray, side: int, force: np.ndarray) -> np.ndarray:
            full = np.zeros(14)
            full[7 * side : 7 * side + 6] = q
            jac = arm.jacobians(torch.from_numpy(full))[side].numpy()
            return q + jac[:3].T @ force / np.asarray(ARM_KP)

        def pitch_of(state: ExpertState) -> float:
            if "pitch" not in state.memo or not state.memo.get("grasped_r", False):
                state.memo["pitch"] = posture_pitch(state.s)
            return state.memo["pitch"]

        def frozen(state: ExpertState) -> np.ndarray:
            """The object state the grasp aims at: re-planned until the pads touch, then the pose
            seen as the touch began (the pads press there instead of chasing a pushed object)."""
            if state.phase in ("touch", "close"):
                return state.memo.setdefault("touch_obs", state.obs["object_state"].copy())
            return state.obs["object_state"]

        def creep(state: ExpertState, side: int) -> float:
            """The pad's aim behind the face it grasps: from CREEP_FROM it creeps CREEP_STEP in per
            control step until the pad is felt touching the object, then stays."""
            key = ("creep", side)
            if state.phase == "close":  # press a little on while closing: the touch must last;
                # backed off (the touch ends) while a missed grasp is retried
                back = REGRIP_BACK if state.memo.get(("backed", side), False) else -CREEP_PRESS
                return state.memo.get(key, CREEP_FROM) + back
            done = state.memo.setdefault(("creep_step", side), -1)
            if key not in state.memo:
                state.memo[key] = CREEP_FROM
            elif done != state.step and state.obs["object_state"][18 + side] < 0.5:
                state.memo[key] = max(state.memo[key] - CREEP_STEP, -CREEP_MAX)
            state.memo[("creep_step", side)] = state.step
            return state.memo[key]

        def push_axis(state: ExpertState) -> np.ndarray:
            """The bore's axis (world, out of the mouth) as observed when the push began."""
            if "push_axis" not in state.memo:
                state.memo["push_axis"] = _quat_mat(state.obs["object_state"][10:14])[:, 0].copy()
            return state.memo["push_axis"]

        def touched(state: ExpertState) -> bool:
            return bool(state.obs["object_state"][18] > 0.5 and state.obs["object_state"][19] > 0.5)

        # ---- left: the socket
        def left_grasp_site(state: ExpertState, back: float) -> tuple[np.ndarray, np.ndarray]:
            o = frozen(state)
            rot_s = _quat_mat(o[10:14])
            face = o[7:10] + rot_s @ np.array([-2 * SOCKET_HALF[0], 0.0, 0.01])  # back face, 1 cm up
            yaw = float(np.arctan2(rot_s[1, 0], rot_s[0, 0]))
            rot = gripper_rotation(0, _t(yaw), _t(0.0)).numpy()
            return face - (2 * PAD_RADIUS + back) * rot[:, 0], rot

        def left_q(state: ExpertState, stage: str) -> np.ndarray:
            if stage in APPROACH:
                back, up = APPROACH[stage]
                if stage == "touch":
                    back = creep(state, 0)
                site, rot = left_grasp_site(state, back)
                return ik(state, 0, site + np.array([0.0, 0.0, up]), rot)
            if "hold_site" not in state.memo:
                pose = arm.fk(torch.from_numpy(state.obs["qpos"]))[0].numpy()
                lift = HOLD_Z - state.obs["object_state"][9]
                state.memo["hold_site"] = (pose[:3, 3] + np.array([0.0, 0.0, lift]), pose[:3, :3].copy())
            site, rot = state.memo["hold_site"]
            q = ik(state, 0, site, rot)
            if stage == "push":
                q = pushed(q, 0, PUSH_FORCE * push_axis(state))
            return q

        # ---- right: the charger
        def right_grasp_site(state: ExpertState, back: float) -> tuple[np.ndarray, np.ndarray]:
            o = frozen(state)
            rot_c = _quat_mat(o[3:7])
            centre = o[:3] - rot_c @ PRONG_TIP
            rel = centre[:2] - right_base[:2]
            h = np.array([*(rel / np.linalg.norm(rel)), 0.0])  # from the right base toward it
            edge = centre - HOUSING_RADIUS * h + np.array([0.0, 0.0, HOUSING_HALF[2]])  # top rim
            heading = float(np.arctan2(h[1], h[0])) - np.pi
            rot = gripper_rotation(1, _t(heading), _t(pitch_of(state))).numpy()
            return edge - (2 * PAD_RADIUS + back) * rot[:, 0], rot

        def charger_rel(state: ExpertState) -> tuple[np.ndarray, np.ndarray]:
            """The charger's pose in the right end-effector frame, as observed now."""
            o = state.obs["object_state"]
            hand = arm.fk(torch.from_numpy(state.obs["qpos"]))[1].numpy()
            rot_c = _quat_mat(o[3:7])
            origin = o[:3] - rot_c @ PRONG_TIP
            return hand[:3, :3].T @ (origin - hand[:3, 3]), hand[:3, :3].T @ rot_c

        def right_at_mouth(state: ExpertState, ahead: float, correct: bool) -> np.ndarray:
            o = state.obs["object_state"]
            if "rel" not in state.memo or state.phase in ("lift", "present"):
                state.memo["rel"] = charger_rel(state)
            p_rel, r_rel = state.memo["rel"]
            mouth, rot_s = o[7:10], _quat_mat(o[10:14])
            if state.phase == "push":  # the mouth as seen when the push began: the servos hold the
                # pair's height and tilt against the push instead of following a sagging socket
                mouth, rot_s = state.memo.setdefault("push_mouth", (mouth.copy(), rot_s))
            rot_c = rot_s @ np.diag([-1.0, -1.0, 1.0])  # the prong along -x of the socket
            tip_goal = mouth + ahead * rot_s[:, 0]
            corr = state.memo.setdefault("corr", np.zeros(3))
            if correct and state.memo.get("last_step") != state.step:
                err = tip_goal - o[:3]
                err -= (err @ rot_s[:, 0]) * rot_s[:, 0]  # lateral error only
                corr += CORRECT_GAIN * err
                np.clip(corr, -0.02, 0.02, out=corr)
            state.memo["last_step"] = state.step
            origin = tip_goal - rot_c @ PRONG_TIP
            rot_h = rot_c @ r_rel.T
            site = origin - rot_h @ p_rel + corr
            return ik(state, 1, site, rot_h)

        def right_q(state: ExpertState, stage: str) -> np.ndarray:
            if stage in APPROACH:
                back, up = APPROACH[stage]
                if stage == "touch":
                    back = creep(state, 1)
                site, rot = right_grasp_site(state, back)
                return ik(state, 1, site + np.array([0.0, 0.0, up]), rot)
            if stage == "lift":
                if "lift_site" not in state.memo:
                    pose = arm.fk(torch.from_numpy(state.obs["qpos"]))[1].numpy()
                    state.memo["lift_site"] = (pose[:3, 3] + np.array([0.0, 0.0, 0.10]), pose[:3, :3].copy())
                return ik(state, 1, *state.memo["lift_site"])
            if stage == "present":
                return right_at_mouth(state, 0.04, False)
            if stage == "align":
                return right_at_mouth(state, 0.04, True)
            if stage == "enter":  # in while the tip is on the bore's axis; off it, back out and realign
                o = state.obs["object_state"]
                local = _quat_mat(o[10:14]).T @ (o[:3] - o[7:10])
                off = np.abs(local[1:]).max() > ENTER_LATERAL and local[0] > -0.001
                return right_at_mouth(state, ENTER_BACKOFF if off else -0.006, True)
            # the position part follows the prong PUSH_LEAD ahead of where it is in the bore (a far
            # setpoint would add the servos' anisotropic stiffness force, mostly off the axis); the
            # push itself is the force offset along the bore's axis as seen when the push began
            o = state.obs["object_state"]
            axis = push_axis(state)
            inside = float((state.memo.get("push_mouth", (o[7:10],))[0] - o[:3]) @ axis)
            q = right_at_mouth(state, -(inside + PUSH_LEAD), False)
            return pushed(q, 1, -PUSH_FORCE * axis)

        def target(left_stage: str, right_stage: str, grip_l: float, grip_r: float):
            def f(state: ExpertState) -> np.ndarray:
                q = q_start.copy()
                q[:6] = left_q(state, left_stage)
                q[7:13] = right_q(state, right_stage)
                q[6], q[13] = grip_l, grip_r
                if state.phase == "close":
                    q[6], q[13] = regrip(state, 0), regrip(state, 1)
                if state.obs["object_state"][17] > 0.5:
                    state.memo["grasped_r"] = True
                return q

            return f

        def regrip(state: ExpertState, side: int) -> float:
            """The gripper command while closing: closed; a gripper that has been closed for
            REGRIP_AFTER steps without its grasp holding opens again for REGRIP_OPEN steps, its pad
            pressed CREEP_STEP further in, and closes again (as an operator retries a missed grasp)."""
            if state.obs["object_state"][16 + side] > 0.5:
                state.memo[("backed", side)] = False
                return 0.0
            key = ("closing", side)
            since = state.memo.setdefault(key, state.step)
            if state.step - since >= REGRIP_AFTER + 2 * REGRIP_OPEN:
                state.memo[key] = since = state.step
                state.memo[("creep", side)] = state.memo.get(("creep", side), CREEP_FROM) - CREEP_STEP
            k = state.step - since - REGRIP_AFTER  # >= 0: open; the first REGRIP_OPEN steps backed off
            state.memo[("backed", side)] = 0 <= k < REGRIP_OPEN
            return 1.0 if k >= 0 else 0.0

        def grasped(state: ExpertState) -> bool:
            return bool(state.obs["object_state"][16] > 0.5 and state.obs["object_state"][17] > 0.5)

        def aligned(state: ExpertState) -> bool:
            o = state.obs["object_state"]
            rot_s = _quat_mat(o[10:14])
            local = rot_s.T @ (o[:3] - o[7:10])
            return bool(np.abs(local[1:]).max() < 0.0015)

        def engaged(state: ExpertState) -> bool:
            return bool(state.obs["object_state"][15] > 0.5)

        def deep(state: ExpertState) -> bool:
            return bool(state.obs["object_state"][14] > DEPTH + 0.003)

        return [
            Phase("reach", 15, target("reach", "reach", 1.0, 1.0), correct=True),
            Phase("descend", 10, target("descend", "descend", 1.0, 1.0)),
            Phase("touch", 5, target("touch", "touch", 1.0, 1.0), until=touched, max_wait=20),
            Phase("close", 5, target("touch", "touch", 0.0, 0.0), until=grasped, max_wait=30),
            Phase("lift", 15, target("hold", "lift", 0.0, 0.0)),
            Phase("present", 20, target("hold", "present", 0.0, 0.0), correct=True),
            Phase("align", 6, target("hold", "align", 0.0, 0.0), until=aligned, max_wait=20, noise=False),
            Phase("enter", 12, target("hold", "enter", 0.0, 0.0), until=engaged, max_wait=15, noise=False),
            Phase("push", 20, target("push", "push", 0.0, 0.0), until=deep, max_wait=20),
        ]


def _t(x: float) -> torch.Tensor:
    return torch.tensor(x, dtype=torch.float64)


def _quat_mat(quat: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=np.float64))
    return out.reshape(3, 3)


def _box_inertia(mass: float, half: np.ndarray) -> np.ndarray:
    """Principal moments (3,) [kg m^2] of a solid box of half extents `half` [m]."""
    a, b, c = 2 * np.asarray(half)
    return mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
