"""The bimanual MuJoCo environment (gymnasium API) shared by all tasks.

Control at 10 Hz: each `step` holds the action for 50 physics steps of 0.002 s.
Action (14,): absolute joint targets [left joints 1..6, left gripper, right joints 1..6, right
gripper], radians and gripper opening in [0, 1] (1 = open). Targets outside the joint ranges are
clipped to them, grippers to [0, 1]. The environment enforces joint speed limits: the position
setpoint sent to each actuator moves toward the target at most at the joint's speed limit.
Observation (dict): qpos (14), qvel (14) in the same layout (gripper velocity in opening per
second), object_state (per task), bme (3, 3) — the task's BAM or BRM from `manidp.robot` — and
images/<camera> (H, W, 3) uint8 when cameras are asked for.
Info: success, tci (the capacity TCI: how much of the task's force / speed demands the posture covers,
see `manidp.manipulability.capacity_tci`), difficulty (the hidden parameter), phase (time / nominal
duration).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
import torch

from manidp.errors import InvalidInputError, ShapeError
from manidp.manipulability.tci import capacity_tci, transmission_ratios
from manidp.robot import DualArm
from manidp.robot.aloha import ARM_JOINTS, SIDES
from manidp.sim.scene import (
    ARM_KP,
    ARM_KV,
    CAMERAS,
    FINGER_RANGE,
    JOINT_ARMATURE,
    JOINT_FRICTION,
    build_scene_spec,
    fingers_to_gripper,
    gripper_to_fingers,
)
from manidp.sim.tasks import TASKS, Task

CONTROL_DT = 0.1
SUBSTEPS = 50
START_JITTER = 0.02  # rad, standard deviation of the start posture's noise per arm joint


class BimanualEnv(gym.Env):
    """One task on the ALOHA arms. Build it with `manidp.sim.make`."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str | Task,
        seed: int | None = None,
        cameras: tuple[str, ...] = (),
        image_size: tuple[int, int] = (240, 320),
        torque_scale: float = 1.0,
        speed_scale: float = 1.0,
        render_mode: str | None = None,
    ) -> None:
        """`torque_scale` / `speed_scale` multiply the arm joints' torque limits (actuator force
        ranges) and speed limits: the mechanism checks raise the limit a task blames (e.g. tenfold)
        and expect the incompatible posture to succeed. `render_mode` None or "rgb_array"
        (gymnasium's convention): `render()` returns the (H, W, 3) uint8 frame of the first camera
        asked for, or of "angle"."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidInputError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        for name, value in (("torque_scale", torque_scale), ("speed_scale", speed_scale)):
            if not (np.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be a finite number > 0, got {value}")
        if isinstance(task, str):
            if task not in TASKS:
                raise InvalidInputError(f"unknown task {task!r}; expected one of {sorted(TASKS)}")
            task = TASKS[task]()
        bad = [c for c in cameras if c not in CAMERAS]
        if bad:
            raise InvalidInputError(f"unknown camera(s) {bad}; expected some of {list(CAMERAS)}")
        self.task, self.cameras, self.image_size = task, tuple(cameras), tuple(image_size)
        spec = build_scene_spec()
        for act in spec.actuators:
            joint = act.target.split("/")[-1]
            if joint in ARM_JOINTS:
                k = ARM_JOINTS.index(joint)
                act.gainprm[0] = ARM_KP[k]
                act.biasprm[1:3] = [-ARM_KP[k], -ARM_KV[k]]
                act.forcerange = np.asarray(act.forcerange) * torque_scale
        for joint in spec.joints:
            if joint.name.split("/")[-1] in ARM_JOINTS:
                joint.frictionloss = JOINT_FRICTION
                joint.armature = JOINT_ARMATURE
        task.add_objects(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        task.bind(self.model)
        self.arm = DualArm.aloha()
        m = self.model
        self._arm_qadr = np.array(
            [m.jnt_qposadr[m.joint(f"vx300s_{s}/{j}").id] for s in SIDES for j in ARM_JOINTS]
        )
        self._arm_dadr = np.array(
            [m.jnt_dofadr[m.joint(f"vx300s_{s}/{j}").id] for s in SIDES for j in ARM_JOINTS]
        )
        self._finger_qadr = np.array([m.jnt_qposadr[m.joint(f"vx300s_{s}/left_finger").id] for s in SIDES])
        self._finger_dadr = np.array([m.jnt_dofadr[m.joint(f"vx300s_{s}/left_finger").id] for s in SIDES])
        # the mirrored finger of each gripper (its slide coordinate is the negative of the left one's)
        self._mirror_qadr = np.array([m.jnt_qposadr[m.joint(f"vx300s_{s}/right_finger").id] for s in SIDES])
        act_joint = [m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu)]
        self._arm_act = np.array([act_joint.index(f"vx300s_{s}/{j}") for s in SIDES for j in ARM_JOINTS])
        self._finger_act = np.array(
            [
                [act_joint.index(f"vx300s_{s}/left_finger"), act_joint.index(f"vx300s_{s}/right_finger")]
                for s in SIDES
            ]
        )
        self._lower = self.arm.limits.lower.reshape(-1).numpy()
        self._upper = self.arm.limits.upper.reshape(-1).numpy()
        self._vmax = self.arm.limits.velocity.reshape(-1).numpy() * speed_scale
        self.torque_scale, self.speed_scale = float(torque_scale), float(speed_scale)
        self._torque_limit = np.abs(self.model.actuator_forcerange[self._arm_act, 1])
        # with `record_peaks` set, each episode's largest |joint torque| (N m, the actuators' force)
        # and |joint speed| (rad/s) of the 12 arm joints over all physics steps (`peaks()`)
        self.record_peaks = False
        self._peak_torque, self._peak_speed = np.zeros(12), np.zeros(12)
        self._directions = torch.tensor(task.info.directions, dtype=torch.float64)
        self._demands = torch.tensor(task.info.demands, dtype=torch.float64)
        low = np.concatenate([self._lower[:6], [0.0], self._lower[6:], [0.0]])
        high = np.concatenate([self._upper[:6], [1.0], self._upper[6:], [1.0]])
        self.action_space = gym.spaces.Box(low=low, high=high, dtype=np.float64)
        n_obj = len(task.object_state(self.model, self.data))
        spaces = {
            "qpos": gym.spaces.Box(-np.inf, np.inf, (14,), np.float64),
            "qvel": gym.spaces.Box(-np.inf, np.inf, (14,), np.float64),
            "object_state": gym.spaces.Box(-np.inf, np.inf, (n_obj,), np.float64),
            "bme": gym.spaces.Box(-np.inf, np.inf, (3, 3), np.float64),
        }
        if self.cameras:
            h, w = self.image_size
            spaces["images"] = gym.spaces.Dict(
                {c: gym.spaces.Box(0, 255, (h, w, 3), np.uint8) for c in self.cameras}
            )
        self.observation_space = gym.spaces.Dict(spaces)
        self._renderer: mujoco.Renderer | None = None
        self._setpoint = np.zeros(12)
        self._step_count = 0
        self._difficulty = 0.0
        self._seed = seed
        self.np_random = np.random.default_rng(seed)

    # ----------------------------------------------------------------- state
    def _qpos14(self) -> np.ndarray:
        q = self.data.qpos[self._arm_qadr]
        g = fingers_to_gripper(self.data.qpos[self._finger_qadr])
        return np.concatenate([q[:6], g[:1], q[6:], g[1:]])

    def _qvel14(self) -> np.ndarray:
        v = self.data.qvel[self._arm_dadr]
        g = self.data.qvel[self._finger_dadr] / (FINGER_RANGE[1] - FINGER_RANGE[0])
        return np.concatenate([v[:6], g[:1], v[6:], g[1:]])

    def bme(self, qpos14: np.ndarray | None = None) -> np.ndarray:
        q = torch.from_numpy(self._qpos14() if qpos14 is None else qpos14)
        return (self.arm.bam(q) if self.task.info.representation == "bam" else self.arm.brm(q)).numpy()

    def transmission_ratios(self, qpos14: np.ndarray) -> torch.Tensor:
        """(k,) force (N) / speed (m/s) capacity along the task's directions at this posture, from
        the task's ellipsoid weighted by the inverse torque limits / the speed limits."""
        q = torch.from_numpy(np.asarray(qpos14, dtype=np.float64))
        info = self.task.info
        if info.load == "relative" and not any(info.load_point):
            ellipsoid = self.arm.bam if info.representation == "bam" else self.arm.brm
        else:
            ellipsoid = self._loaded_brm
        kinds = info.kinds
        m_torque = ellipsoid(q, w="inverse_torque_limits") if "force" in kinds else None
        m_speed = ellipsoid(q, w="speed_limits") if "velocity" in kinds else None
        m_torque = m_speed if m_torque is None else m_torque
        return transmission_ratios(
            m_torque, m_torque if m_speed is None else m_speed, self._directions, kinds
        )

    def _loaded_brm(self, q: torch.Tensor, w: str) -> torch.Tensor:
        """(..., 3, 3) translational BRM in the left end-effector frame at q (..., 14), for the
        task's `load` and `load_point` (see TaskInfo): the right reference point moved to the load
        point c (the right columns become v_r - S(c - p_r) w_r), and with load "right" the left
        arm's columns left out (they carry no load on the right hand). `w`:
        "inverse_torque_limits" or "speed_limits". With load "relative" at the site this is
        `DualArm.brm`."""
        (t_l, t_r), (j_l, j_r) = self.arm.fk(q), self.arm.jacobians(q)
        limits = self.arm.limits
        weights = 1.0 / limits.torque if w == "inverse_torque_limits" else limits.velocity  # (2, n)
        c = torch.tensor(self.task.info.load_point, dtype=torch.float64)
        offset = t_r[..., :3, :3] @ c  # (..., 3) world frame
        v_r = j_r[..., :3, :] - torch.linalg.cross(offset[..., None, :], j_r[..., 3:, :].mT, dim=-1).mT
        parts = v_r * weights[1]
        part = parts @ parts.mT
        if self.task.info.load == "relative":
            p = (t_r[..., :3, 3] + offset - t_l[..., :3, 3])[..., None, :]
            a_l = (j_l[..., :3, :] - torch.linalg.cross(p, j_l[..., 3:, :].mT, dim=-1).mT) * weights[0]
            part = part + a_l @ a_l.mT
        r2 = t_l[..., :3, :3]
        return r2.mT @ part @ r2

    def _observation(self) -> dict[str, Any]:
        obs = {
            "qpos": self._qpos14(),
            "qvel": self._qvel14(),
            "object_state": self.task.object_state(self.model, self.data),
            "bme": self.bme(),
        }
        if self.cameras:
            obs["images"] = {c: self.render_camera(c) for c in self.cameras}
        return obs

    def _info(self, obs: dict[str, Any]) -> dict[str, Any]:
        tci = float(capacity_tci(self.transmission_ratios(obs["qpos"]), self._demands))
        return {
            "success": self.task.success(self.model, self.data),
            "tci": tci,
            "difficulty": self._difficulty,
            "phase": self._step_count / self.task.info.episode_steps,
        }

    def render_camera(self, camera: str) -> np.ndarray:
        if self._renderer is None:
            h, w = self.image_size
            self._renderer = mujoco.Renderer(self.model, height=h, width=w)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render().copy()

    def render(self) -> np.ndarray:
        """The (H, W, 3) uint8 frame of the first camera asked for, or of "angle"."""
        return self.render_camera(self.cameras[0] if self.cameras else "angle")

    @property
    def torque_limits(self) -> np.ndarray:
        """(12,) the arm joints' torque limits [N m] (left, right), as scaled by `torque_scale`."""
        return self._torque_limit.copy()

    @property
    def speed_limits(self) -> np.ndarray:
        """(12,) the arm joints' speed limits [rad/s] (left, right), as scaled by `speed_scale`."""
        return self._vmax.copy()

    def peaks(self) -> dict[str, np.ndarray]:
        """This episode's peak |torque| (12,) [N m] and |speed| (12,) [rad/s] of the arm joints, over
        every physics step since `reset` (zeros unless `record_peaks` was set before it)."""
        return {"torque": self._peak_torque.copy(), "speed": self._peak_speed.copy()}

    # ----------------------------------------------------------------- control
    def _set_grippers(self, action14: np.ndarray) -> None:
        for side, g in enumerate((action14[6], action14[13])):
            x = gripper_to_fingers(g)
            self.data.ctrl[self._finger_act[side, 0]] = x
            self.data.ctrl[self._finger_act[side, 1]] = -x

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode: the start posture (the task's, or home) with `START_JITTER` rad of
        noise on every arm joint, the task's object placement, a settle of 0.1 s with the hidden
        difficulty at the middle of its range, and only then the episode's own difficulty, so that
        the first observation is the same whatever it is. `options={"difficulty": x}` replaces
        the drawn difficulty (the same random draws are made, so placement does not change)."""
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        options = options or {}
        unknown = set(options) - {"difficulty"}
        if unknown:
            raise InvalidInputError(f"unknown reset option(s) {sorted(unknown)}; expected 'difficulty'")
        rng = self.np_random
        self._peak_torque[:], self._peak_speed[:] = 0.0, 0.0
        mujoco.mj_resetData(self.model, self.data)
        difficulty = self.task.sample_difficulty(rng)
        if "difficulty" in options:
            difficulty = float(options["difficulty"])
            if not np.isfinite(difficulty):
                raise InvalidInputError(f"reset option difficulty must be finite, got {difficulty}")
        home = self.arm.home.numpy()
        start = self.task.initial_arm_qpos(self.arm, rng)
        arm_start = (
            np.concatenate([home[:6], home[7:13]]) if start is None else np.asarray(start, dtype=np.float64)
        )
        arm_start = np.clip(arm_start + rng.normal(0.0, START_JITTER, 12), self._lower, self._upper)
        self.data.qpos[self._arm_qadr] = arm_start
        self.data.qpos[self._finger_qadr] = [gripper_to_fingers(home[6]), gripper_to_fingers(home[13])]
        self.data.qpos[self._mirror_qadr] = -self.data.qpos[self._finger_qadr]
        self.task.apply_difficulty(self.model, self.data, float(np.mean(self.task.info.difficulty)))
        self.task.reset(self.model, self.data, rng)
        self._setpoint = arm_start.copy()
        self.data.ctrl[self._arm_act] = arm_start
        self._set_grippers(home)
        mujoco.mj_forward(self.model, self.data)
        for _ in range(SUBSTEPS):  # let objects settle on the table, at the nominal difficulty
            mujoco.mj_step(self.model, self.data)
        self.task.apply_difficulty(self.model, self.data, difficulty)
        mujoco.mj_forward(self.model, self.data)
        self._difficulty = difficulty
        self._step_count = 0
        obs = self._observation()
        return obs, self._info(obs)

    def check_action(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (14,):
            raise ShapeError(
                f"action has shape {a.shape}; expected shape (14,), the 14 values [left joints 1..6, "
                "left gripper, right joints 1..6, right gripper]"
            )
        if not np.isfinite(a).all():
            raise InvalidInputError(
                f"action contains NaN or inf at indices {np.flatnonzero(~np.isfinite(a)).tolist()}"
            )
        return np.clip(a, self.action_space.low, self.action_space.high)

    def step(self, action: Any):
        a = self.check_action(action)
        target = np.concatenate([a[:6], a[7:13]])
        self._set_grippers(a)
        max_delta = self._vmax * self.model.opt.timestep
        min_delta = -max_delta
        for _ in range(SUBSTEPS):
            # np.clip's own values, without its Python wrappers (called 50 times a control step)
            delta = np.minimum(np.maximum(target - self._setpoint, min_delta), max_delta)
            self._setpoint = self._setpoint + delta
            self.data.ctrl[self._arm_act] = self._setpoint
            mujoco.mj_step(self.model, self.data)
            self.task.physics_step(self.model, self.data)
            if self.record_peaks:
                np.maximum(
                    self._peak_torque, np.abs(self.data.actuator_force[self._arm_act]), out=self._peak_torque
                )
                np.maximum(self._peak_speed, np.abs(self.data.qvel[self._arm_dadr]), out=self._peak_speed)
        self._step_count += 1
        obs = self._observation()
        info = self._info(obs)
        truncated = self._step_count >= self.task.info.episode_steps
        return obs, float(info["success"]), False, truncated, info

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
