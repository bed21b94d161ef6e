"""A small task for testing the simulation tools independently of any benchmark task's tuning:
touch a ball resting on the table with the left pad. The expert reaches it by IK; success is a
pad-ball contact at the end of the episode, read from the simulator's contacts."""

import mujoco
import numpy as np
import pytest
import torch

from manidp.sim.experts import Phase
from manidp.sim.ik import gripper_rotation, solve_ik
from manidp.sim.scene import OBJECT_BIT, PAD_RADIUS, TABLE_TOP_Z
from manidp.sim.tasks import TASKS, Task, TaskInfo

BALL_RADIUS = 0.03


class TouchBall(Task):
    info = TaskInfo(
        name="touch_ball",
        coordination="symmetric",
        representation="bam",
        directions=((1.0, 0.0, 0.0),),
        kinds=("velocity",),
        demands=(0.5,),
        episode_steps=30,
        difficulty=(0.1, 0.2),
        difficulty_name="ball mass [kg]",
        object_state="ball position (3) [m]",
        description="touch the ball with the left pad",
    )

    def add_objects(self, spec):
        body = spec.worldbody.add_body(name="ball", pos=[-0.15, 0.5, TABLE_TOP_Z + BALL_RADIUS])
        body.add_freejoint(name="ball_joint")
        body.mass, body.ipos, body.inertia, body.explicitinertial = 0.1, [0, 0, 0], [4e-5] * 3, True
        body.add_geom(
            name="ball",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[BALL_RADIUS, 0, 0],
            contype=OBJECT_BIT,
            conaffinity=OBJECT_BIT,
        )

    def bind(self, model):
        self.body, self.geom = model.body("ball").id, model.geom("ball").id
        self.pad = model.geom("left/pad").id
        self.qadr = model.jnt_qposadr[model.joint("ball_joint").id]

    def reset(self, model, data, rng):
        x, y = -0.15 + rng.uniform(-0.05, 0.05), 0.5 + rng.uniform(-0.05, 0.05)
        data.qpos[self.qadr : self.qadr + 7] = [x, y, TABLE_TOP_Z + BALL_RADIUS, 1, 0, 0, 0]

    def apply_difficulty(self, model, data, value):
        model.body_mass[self.body] = value

    def object_state(self, model, data):
        return data.qpos[self.qadr : self.qadr + 3].copy()

    def success(self, model, data):
        return any({c.geom1, c.geom2} == {self.geom, self.pad} for c in data.contact[: data.ncon])

    def expert_phases(self, arm, obs, style):
        home = arm.home.numpy()

        def touch(state):
            """The left pad on the ball as it is now (re-planned every step), pitch from s."""
            ball = state.obs["object_state"]
            rot = gripper_rotation(
                0, torch.tensor(0.0, dtype=torch.float64), torch.tensor(0.2 + state.s, dtype=torch.float64)
            )
            pad = torch.from_numpy(ball - np.array([BALL_RADIUS + PAD_RADIUS - 0.01, 0.0, 0.0]))
            q0 = torch.from_numpy(state.memo.get("left", home[:6]))
            sol, _ = solve_ik(arm, 0, pad - PAD_RADIUS * rot[:, 0], rot, q0)
            state.memo["left"] = sol.numpy()
            target = home.copy()
            target[:6] = sol.numpy()
            return target

        return [Phase("reach", 20, touch, correct=True), Phase("hold", 10, touch)]


@pytest.fixture
def touch_ball_task():
    TASKS["touch_ball"] = TouchBall
    yield "touch_ball"
    TASKS.pop("touch_ball", None)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """The simulation tests run in one torch thread (tests/conftest.py gives the suite two): their
    linear algebra is on 3x3 and 6x6 matrices, where a second MKL / OpenMP thread cannot help, and
    on a 2-core machine shared with another busy process every hand-off to it can wait for a
    scheduler slice (measured: box lifting's quick validity check 8.6 s in one thread, 50 s in
    two). The numbers do not depend on it: validation workers already run in one thread."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
