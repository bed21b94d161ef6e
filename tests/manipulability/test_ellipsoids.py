import torch

from manidp.data.synthetic_bme import synthetic_arms
from manidp.manipulability import force_ellipsoid, translational_bam, velocity_ellipsoid


def _jacobians():
    left, right = synthetic_arms()
    gen = torch.Generator().manual_seed(0)
    q = torch.rand(10, 6, generator=gen, dtype=torch.float64) + 0.3
    return left.jacobian(q[:, :3]), right.jacobian(q[:, 3:])


def test_force_ellipsoid_is_inverse_of_velocity_ellipsoid_for_square_jacobians():
    jl, _ = _jacobians()
    mv, mf = velocity_ellipsoid(jl[:, :3]), force_ellipsoid(jl[:, :3])
    assert torch.allclose(mv @ mf, torch.eye(3, dtype=torch.float64).expand(10, 3, 3), atol=1e-9)


def test_joint_weights_scale_the_columns():
    jl, _ = _jacobians()
    w = torch.tensor([2.0, 0.5, 1.5], dtype=torch.float64)
    assert torch.allclose(velocity_ellipsoid(jl, w), velocity_ellipsoid(jl * w), atol=1e-12)
    # (J (W W^T)^-1 J^T)^-1 is the inverse of the velocity ellipsoid weighted by W^-1
    assert torch.allclose(
        force_ellipsoid(jl[:, :3], w), torch.linalg.inv(velocity_ellipsoid(jl[:, :3], 1 / w)), rtol=1e-9
    )


def test_translational_bam_is_mean_of_arm_ellipsoids_over_four():
    jl, jr = _jacobians()
    bam = translational_bam(jl, jr)
    assert torch.allclose(bam, (jl[:, :3] @ jl[:, :3].mT + jr[:, :3] @ jr[:, :3].mT) / 4)
