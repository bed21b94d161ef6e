"""A grasp made only where one is meant to happen: a weld that engages when a gripper closes on an
object it touches, slowly, and lets go when the gripper opens.

The hands touch task objects through their palm pads (the fingers do not collide with objects), so
a grasp is modelled as a stiff weld between the gripper body and the object, made at their relative
pose of the moment. It engages only when the gripper closes on the object it touches:
- the pad touches the object (a contact between the pad geom and one of the object's geoms), and
  the gripper was open (opening >= `closed_below`) when this touch began;
- the gripper has closed during the touch: its measured opening (0 closed .. 1 open) is below
  `closed_below`;
- the pad barely moves relative to the object: the relative linear speed of their centres is
  below `max_speed` (m/s), so a pad that brushes or strikes the object does not catch it.
It releases when the gripper opens beyond `open_above`. A touch with an open gripper, a closed
gripper that bumps into or rests on the object, or a strike never grasps.
"""

from __future__ import annotations

import mujoco
import numpy as np

from manidp.sim.scene import FINGER_RANGE
from manidp.sim.tasks.welds import weld_at_current_pose

CLOSED_BELOW = 0.25  # gripper opening (0 closed .. 1 open) under which a touching gripper grasps
OPEN_ABOVE = 0.5  # opening above which it lets go
MAX_SPEED = 0.03  # m/s: the pad's speed relative to the object at which a grasp can still be made


class WeldGrasp:
    """The weld grasp of one gripper on one object body; `add` before compiling, `bind` after,
    `reset` per episode and `update` after every physics step."""

    def __init__(
        self,
        name: str,
        side: str,
        object_body: str,
        object_geoms: tuple[str, ...],
        solref: tuple[float, float] = (-3.0e4, -400.0),
        closed_below: float = CLOSED_BELOW,
        open_above: float = OPEN_ABOVE,
        max_speed: float = MAX_SPEED,
    ) -> None:
        self.name, self.side, self.object_body, self.object_geoms = name, side, object_body, object_geoms
        self.solref = solref
        self.closed_below, self.open_above, self.max_speed = closed_below, open_above, max_speed

    def add(self, spec: mujoco.MjSpec) -> None:
        """Add the (inactive) weld between the gripper body and the object body.

        `solref` negative: direct stiffness (N/m) and damping (N s/m); the default time-constant
        form scales with a light object's mass and would let the grasp stretch under large loads."""
        spec.add_equality(
            name=self.name,
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1=f"vx300s_{self.side}/gripper_link",
            name2=self.object_body,
            active=False,
            solref=list(self.solref),
        )

    def bind(self, model: mujoco.MjModel) -> None:
        self.weld = model.equality(self.name).id
        self.grip = model.body(f"vx300s_{self.side}/gripper_link").id
        self.body = model.body(self.object_body).id
        self.pad = model.geom(f"{self.side}/pad").id
        self._geom_ids = np.array([model.geom(g).id for g in self.object_geoms])
        self._is_object = np.zeros(model.ngeom, dtype=bool)  # geom id -> one of the object's
        self._is_object[self._geom_ids] = True
        self.finger_qadr = model.jnt_qposadr[model.joint(f"vx300s_{self.side}/left_finger").id]
        self._vel = np.zeros(6)
        self._open_at_touch = None

    def reset(self, data: mujoco.MjData) -> None:
        data.eq_active[self.weld] = 0
        self._open_at_touch: bool | None = None  # None: not touching

    def active(self, data: mujoco.MjData) -> bool:
        return bool(data.eq_active[self.weld])

    def opening(self, data: mujoco.MjData) -> float:
        """The gripper's measured opening, 0 closed .. 1 open."""
        lo, hi = FINGER_RANGE
        return float((data.qpos[self.finger_qadr] - lo) / (hi - lo))

    def touching(self, data: mujoco.MjData) -> bool:
        pairs = data.contact.geom  # (ncon, 2) geom ids of the active contacts
        if len(pairs) == 0:
            return False
        first, second = pairs[:, 0], pairs[:, 1]
        pad_first = first == self.pad  # a contact's other geom: the second if the pad is first
        other = self._is_object[second] & pad_first
        return bool(other.any() or (self._is_object[first] & (second == self.pad) & ~pad_first).any())

    def relative_speed(self, model: mujoco.MjModel, data: mujoco.MjData) -> float:
        """Linear speed (m/s) of the pad's centre relative to the object's centre, world frame."""
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_GEOM, self.pad, self._vel, 0)
        pad_v = self._vel[3:].copy()
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, self.body, self._vel, 0)
        return float(np.linalg.norm(pad_v - self._vel[3:]))

    def update(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Engage or release the weld from the current state (call after each physics step)."""
        opening = self.opening(data)
        if self.active(data):
            if opening > self.open_above:
                data.eq_active[self.weld] = 0
            return
        if not self.touching(data):
            self._open_at_touch = None
            return
        if self._open_at_touch is None:  # a new touch
            self._open_at_touch = opening >= self.closed_below
        if not self._open_at_touch or opening >= self.closed_below:
            return
        if self.relative_speed(model, data) >= self.max_speed:
            return
        weld_at_current_pose(model, data, self.weld)  # engaging the grasp moves nothing
