import math

import mujoco
import numpy as np
import pytest
import torch

from manidp.errors import InvalidInputError, ShapeError
from manidp.manipulability import bam, grasp_matrix, velocity_ellipsoid
from manidp.robot import DualArm, RobotModelError


@pytest.fixture(scope="module")
def aloha() -> DualArm:
    return DualArm.aloha()


@pytest.fixture(scope="module")
def nova2() -> DualArm:
    return DualArm.nova2_xtrainer()


def _random_q(n: int, seed: int, width: int = 14, scale: float = 1.0) -> torch.Tensor:
    return scale * torch.randn(n, width, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))


def test_aloha_layout_and_sites(aloha):
    assert aloha.joint_names[:6] == tuple(
        f"vx300s_left/{j}"
        for j in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
    )
    assert aloha.joint_names[6:] == tuple(j.replace("left", "right") for j in aloha.joint_names[:6])
    assert aloha.ee_site_names == ("left/ee", "right/ee")
    assert isinstance(aloha.mujoco_model(), mujoco.MjModel)
    # the right base is rotated by pi about z: at q = 0 the end-effectors mirror each other in x
    pl, pr = (t[:3, 3] for t in aloha.fk(torch.zeros(14)))
    assert torch.allclose(pl * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64), pr, atol=1e-4)


def test_aloha_jacobians_equal_mujoco(aloha):
    model = aloha.mujoco_model()
    data = mujoco.MjData(model)
    qs = _random_q(10, seed=0)
    jl, jr = aloha.jacobians(qs)
    (tl, tr) = aloha.fk(qs)
    adr = [
        model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in aloha.joint_names
    ]
    dof = [
        model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in aloha.joint_names
    ]
    for k, q in enumerate(qs.numpy()):
        data.qpos[:] = model.qpos0
        data.qpos[adr] = np.concatenate([q[:6], q[7:13]])
        mujoco.mj_forward(model, data)
        for side, jac, pose in (("left/ee", jl[k], tl[k]), ("right/ee", jr[k], tr[k])):
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, side)
            jp, jrot = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jp, jrot, sid)
            cols = dof[:6] if side.startswith("left") else dof[6:]
            assert np.abs(np.vstack([jp, jrot])[:, cols] - jac.numpy()).max() < 1e-8
            assert np.abs(data.site_xpos[sid] - pose[:3, 3].numpy()).max() < 1e-10


def _fd_jacobian(arm: DualArm, q: torch.Tensor, h: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """Finite differences of FK: rows [v; w] for both arms, q of 12 arm joints."""
    cols = []
    for i in range(12):
        e = torch.zeros(12, dtype=torch.float64)
        e[i] = h
        plus, minus, mid = arm.fk(q + e), arm.fk(q - e), arm.fk(q)
        col = []
        for tp, tm, t0 in zip(plus, minus, mid, strict=True):
            v = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
            w_hat = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ t0[:3, :3].T
            col.append(torch.cat([v, torch.stack([w_hat[2, 1], w_hat[0, 2], w_hat[1, 0]])]))
        cols.append(col)
    left = torch.stack([c[0] for c in cols[:6]], -1)
    right = torch.stack([c[1] for c in cols[6:]], -1)
    return left, right


def test_nova2_jacobians_equal_finite_differences_of_its_fk(nova2):
    for seed in range(3):
        q = _random_q(1, seed, width=12)[0]
        jl, jr = nova2.jacobians(q)
        fl, fr = _fd_jacobian(nova2, q)
        assert torch.allclose(jl, fl, atol=1e-8) and torch.allclose(jr, fr, atol=1e-8)


def test_nova2_zero_pose_matches_the_public_urdf(nova2):
    tl, tr = nova2.fk(torch.zeros(12))
    # Link6 of nova2_robot.urdf at q = 0 is (0, -0.2055, 0.8484) from the base; tool 0.2 m along z6 = -y
    assert torch.allclose(tl[:3, 3], torch.tensor([-0.54, -0.4055, 0.8484], dtype=torch.float64), atol=1e-9)
    assert torch.allclose(tr[:3, 3], torch.tensor([0.54, 0.4055, 0.8484], dtype=torch.float64), atol=1e-9)
    assert nova2.limits.assumed == ("velocity", "torque")


def test_default_bam_is_mean_of_ellipsoids_over_four(aloha):
    q = _random_q(6, seed=3)
    ml, mr = aloha.velocity_ellipsoid(q)
    assert torch.allclose(aloha.bam(q), (ml + mr) / 4, atol=1e-14)
    w = torch.linspace(0.5, 2.0, 12, dtype=torch.float64)
    ml, mr = aloha.velocity_ellipsoid(q, w=w)
    assert torch.allclose(aloha.bam(q, w=w), (ml + mr) / 4, atol=1e-14)


def test_full_grasp_bam_matches_the_definition(aloha):
    q = _random_q(4, seed=4)
    obj = torch.tensor([0.0, 0.5, 0.3], dtype=torch.float64)
    jl, jr = aloha.jacobians(q)
    tl, tr = aloha.fk(q)
    g = grasp_matrix(tl[..., :3, 3], tr[..., :3, 3], obj)
    je = torch.zeros(4, 12, 12, dtype=torch.float64)
    je[:, :6, :6], je[:, 6:, 6:] = jl, jr
    g_pinv = torch.linalg.pinv(g)
    expected = g_pinv.mT @ je @ je.mT @ g_pinv
    assert torch.allclose(aloha.bam(q, object_point=obj, block="full"), expected, atol=1e-12)
    assert torch.allclose(aloha.bam(q, object_point=obj), expected[..., :3, :3], atol=1e-12)
    # the translational grasp [I I] gives back (M_l + M_r) / 4
    g_t = torch.cat([torch.eye(3), torch.eye(3)], -1).to(torch.float64)
    gp = torch.linalg.pinv(g_t)
    jv = torch.zeros(4, 6, 12, dtype=torch.float64)
    jv[:, :3, :6], jv[:, 3:, 6:] = jl[:, :3], jr[:, :3]
    assert torch.allclose(gp.T @ jv @ jv.mT @ gp, bam(jl, jr), atol=1e-14)


def _relative_state(arm: DualArm, q: torch.Tensor) -> torch.Tensor:
    """[2p23; the rotation R_2^T R_3 as a matrix] as a function of q, for differentiation."""
    tl, tr = arm.fk(q)
    p23 = tl[:3, :3].T @ (tr[:3, 3] - tl[:3, 3])
    return p23, tl[:3, :3].T @ tr[:3, :3]


@pytest.mark.parametrize("robot", ["aloha", "nova2"])
def test_relative_jacobian_gives_the_relative_velocity(robot, aloha, nova2, request):
    arm = aloha if robot == "aloha" else nova2
    q = _random_q(1, seed=5, width=12)[0]
    qd = _random_q(1, seed=6, width=12)[0]
    j_rel = arm.relative_jacobian(q)
    p_dot = torch.autograd.functional.jvp(lambda x: _relative_state(arm, x)[0], q, qd)[1]
    r_dot = torch.autograd.functional.jvp(lambda x: _relative_state(arm, x)[1], q, qd)[1]
    r23 = _relative_state(arm, q)[1]
    w_hat = r_dot @ r23.T  # angular velocity of frame 3 relative to 2, in frame 2
    w = torch.stack([w_hat[2, 1], w_hat[0, 2], w_hat[1, 0]])
    assert torch.allclose(j_rel @ qd, torch.cat([p_dot, w]), atol=1e-8)
    # BRM is the translational block of J_rel J_rel^T
    jv = j_rel[:3]
    assert torch.allclose(arm.brm(q), jv @ jv.T, atol=1e-12)


def test_ellipsoids_and_force_duality(aloha):
    q = _random_q(3, seed=7)
    vl, _ = aloha.velocity_ellipsoid(q, block="full")
    fl, _ = aloha.force_ellipsoid(q, block="full")
    assert torch.allclose(vl @ fl, torch.eye(6, dtype=torch.float64).expand(3, 6, 6), atol=1e-8)
    jl, _ = aloha.jacobians(q)
    assert torch.allclose(vl, velocity_ellipsoid(jl), atol=1e-14)


def test_speed_limit_weighting(aloha):
    q = _random_q(2, seed=8)
    assert torch.allclose(aloha.bam(q, w="speed_limits"), math.pi**2 * aloha.bam(q), atol=1e-12)


def test_bad_joint_vectors(aloha):
    with pytest.raises(ShapeError, match="14 values"):
        aloha.bam(torch.zeros(13))
    q = torch.zeros(14)
    q[3] = float("nan")
    with pytest.raises(InvalidInputError, match="NaN"):
        aloha.jacobians(q)
    with pytest.raises(ShapeError, match="W must be"):
        aloha.bam(torch.zeros(14), w=torch.ones(5))


def test_robot_file_without_the_named_frames(tmp_path):
    with pytest.raises(RobotModelError, match="no site named 'hand'"):
        DualArm.from_mjcf(_write_mjcf(tmp_path), left="hand", right="right_tip")
    with pytest.raises(RobotModelError, match="no link named 'nope'"):
        DualArm.from_urdf(_write_urdf(tmp_path), left="nope", right="right_tip")


def _write_mjcf(tmp_path) -> str:
    arm = """
      <body name="{s}_base" pos="{x} 0 0">
        <joint name="{s}_j1" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.02"/>
        <body name="{s}_l1" pos="0 0 0.3" quat="0.924 0.383 0 0">
          <joint name="{s}_j2" axis="0 1 0" pos="0 0 0.01" ref="0.2"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02"/>
          <body name="{s}_l2" pos="0.3 0 0">
            <joint name="{s}_j3" axis="1 1 0"/>
            <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.02"/>
            <site name="{s}_tip" pos="0.25 0.01 0"/>
          </body>
        </body>
      </body>"""
    arms = arm.format(s="left", x=-0.4) + arm.format(s="right", x=0.4)
    xml = f"<mujoco><worldbody>{arms}</worldbody></mujoco>"
    path = tmp_path / "two_arms.xml"
    path.write_text(xml)
    return str(path)


def test_from_mjcf_matches_mujoco(tmp_path):
    path = _write_mjcf(tmp_path)
    arm = DualArm.from_mjcf(path, left="left_tip", right="right_tip")
    model = arm.mujoco_model()
    data = mujoco.MjData(model)
    q = _random_q(1, seed=9, width=6)[0]
    jl, jr = arm.jacobians(q)
    data.qpos[:] = q.numpy()
    mujoco.mj_forward(model, data)
    for name, jac in (("left_tip", jl), ("right_tip", jr)):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        jp, jrot = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jp, jrot, sid)
        cols = slice(0, 3) if name.startswith("left") else slice(3, 6)
        assert np.abs(np.vstack([jp, jrot])[:, cols] - jac.numpy()).max() < 1e-10
        assert (
            np.abs(data.site_xpos[sid] - arm.fk(q)[0 if name.startswith("left") else 1][:3, 3].numpy()).max()
            < 1e-12
        )


def _write_urdf(tmp_path) -> str:
    def arm(s: str, x: float) -> str:
        return f"""
  <link name="{s}_l0"/><link name="{s}_l1"/><link name="{s}_l2"/><link name="{s}_tip"/>
  <joint name="{s}_mount" type="fixed"><parent link="world"/><child link="{s}_l0"/>
    <origin xyz="{x} 0 0.1" rpy="0 0 0.3"/></joint>
  <joint name="{s}_j1" type="revolute"><parent link="{s}_l0"/><child link="{s}_l1"/>
    <origin xyz="0 0 0.2" rpy="0.1 0.2 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="20" velocity="2"/></joint>
  <joint name="{s}_j2" type="revolute"><parent link="{s}_l1"/><child link="{s}_l2"/>
    <origin xyz="0.3 0 0" rpy="1.5708 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/></joint>
  <joint name="{s}_tool" type="fixed"><parent link="{s}_l2"/><child link="{s}_tip"/>
    <origin xyz="0.25 0 0"/></joint>"""

    path = tmp_path / "two_arms.urdf"
    path.write_text(f'<robot name="toy"><link name="world"/>{arm("left", -0.4)}{arm("right", 0.4)}</robot>')
    return str(path)


def test_from_urdf_jacobian_matches_finite_differences(tmp_path):
    arm = DualArm.from_urdf(_write_urdf(tmp_path), left="left_tip", right="right_tip")
    assert arm.joint_names == ("left_j1", "left_j2", "right_j1", "right_j2")
    assert arm.limits.velocity.tolist() == [[2.0, 3.0], [2.0, 3.0]]
    q = torch.tensor([0.3, -0.7, 1.1, 0.4], dtype=torch.float64)
    jl, _ = arm.jacobians(q)
    h = 1e-6
    for i in range(2):
        e = torch.zeros(4, dtype=torch.float64)
        e[i] = h
        v = (arm.fk(q + e)[0][:3, 3] - arm.fk(q - e)[0][:3, 3]) / (2 * h)
        assert torch.allclose(jl[:3, i], v, atol=1e-8)
    # the first joint's axis is z of the frame after the mount and the origin rotation
    tl = arm.fk(torch.zeros(4))[0]
    assert tl.shape == (4, 4)


def test_setting_a_chain_base_or_tool_moves_its_kinematics(aloha):
    """The forward pass folds base and tool into constants; assigning them must refresh those."""
    from manidp.robot.chain import KinematicChain

    c = aloha.chain
    chain = KinematicChain(c.fixed, c.axes, base=c.base, tool=c.tool)
    q = aloha.arm_joints(aloha.home + 0.3)
    before = chain.fk(q)
    shift = torch.eye(4, dtype=torch.float64)
    shift[:3, :3] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    shift[:3, 3] = torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64)
    tool = torch.eye(4, dtype=torch.float64)
    tool[:3, 3] = torch.tensor([0.0, 0.0, 0.05], dtype=torch.float64)
    chain.base = shift @ c.base
    chain.tool = c.tool @ tool
    assert torch.allclose(chain.fk(q), shift @ before @ tool, atol=1e-12)


def test_smallest_singular_value_vanishes_with_a_straight_wrist(aloha):
    """With the wrist angle at 0 the forearm-roll and wrist-rotate axes coincide, so the two columns
    of the Jacobian are equal and the smallest singular value is exactly 0; bending the wrist lifts
    it, and it is the square root of J J^T's smallest eigenvalue."""
    q = _random_q(8, 3, scale=0.6)
    straight = q.clone()
    straight[:, [4, 11]] = 0.0
    assert aloha.smallest_singular_values(straight).abs().max() < 1e-10
    bent = straight.clone()
    bent[:, [4, 11]] = 0.5
    sigma = aloha.smallest_singular_values(bent)
    assert sigma.shape == (8, 2) and sigma.min() > 1e-3
    for side, jac in enumerate(aloha.jacobians(bent)):
        lowest = torch.linalg.eigvalsh(jac @ jac.mT)[..., 0]
        torch.testing.assert_close(sigma[:, side], lowest.clamp_min(0).sqrt(), rtol=1e-7, atol=1e-9)
