"""G_B per configuration and its gradient, compiled (numba): guided sampling's inner loop.

At the guidance's sizes (one chunk: 16 configurations of two 6-joint arms) a tensor library is
bound by the cost of launching its hundreds of tiny operations, not by arithmetic, and inside the
sampling loop each launch also finds its caches cold after the UNet. This kernel does the whole
computation per configuration in one compiled call: the forward kinematics of `KinematicChain`,
the Jacobian columns, BAM or BRM, the affine-invariant distance to the target (a 3x3 Jacobi
eigensolver) and the closed-form chain rule of `chain_vjp`. The formulas are
`manipulability_cost_and_grad`'s, which stays the reference (autograd, large batches, full
weightings); the tests hold the two to 1e-10.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from manidp.errors import ShapeError
from manidp.manipulability.cost import COST_EPS, Kind
from manidp.spd.functions import EIGENVALUE_FLOOR

if TYPE_CHECKING:
    from manidp.robot.dual_arm import DualArm, Weights


class CostKernel:
    """`(value, grad) = kernel(q, chol_inv)`: d^2(B(q) + eps I, L L^T) and its gradient in q.

    Args:
        arm: the robot; its kinematic constants are copied once.
        kind: "bam" or "brm".
        w: diagonal joint weights as for `DualArm` (None, "speed_limits", "inverse_torque_limits",
            or per-joint values).
        eps: the regularisation of `manipulability_cost`.
        layout: optional (columns, scale, bias), each (2n,): the kernel then takes inputs y (..., d) in
            the caller's layout with arm joints q = y[..., columns] * scale + bias (left then right;
            e.g. normalised actions), and returns the gradient in y (zero in the other columns).

    Call with q (..., 2, n) arm joints (left, right; radians, after the arm's q_offset is removed,
    i.e. what `DualArm.arm_joints` returns), or y (..., d) with a layout, and chol_inv (..., 3, 3),
    the inverse Cholesky factors of the targets (`DistanceReference.chol_inv`), whose batch is q's
    or a trailing part of it; returns value (...) float64 and the gradient in q's shape and dtype.
    Values are not checked for finiteness: this is for loops whose inputs are known good.
    The first call compiles (about 10 s; then cached on disk).
    """

    def __init__(
        self,
        arm: DualArm,
        kind: Kind = "bam",
        w: Weights | None = None,
        eps: float = COST_EPS,
        layout: tuple[Any, Any, Any] | None = None,
    ):
        if kind not in ("bam", "brm"):
            raise ValueError(f"kind must be 'bam' or 'brm', got {kind!r}")
        chain = arm.chain
        const, coef = chain.rodrigues_constants()
        self.kind, self.eps, self.n = kind, float(eps), chain.n_joints
        self._const = np.ascontiguousarray(const.numpy())  # (2, n, 16)
        self._coef_sin = np.ascontiguousarray(coef[..., 0, :].numpy())  # (2, n, 16)
        self._coef_cos = np.ascontiguousarray(coef[..., 1, :].numpy())
        self._axes = np.ascontiguousarray(chain.axes.numpy())  # (2, n, 3)
        self._tool = np.ascontiguousarray(chain.tool.numpy())  # (2, 4, 4)
        wd = arm._diagonal_weights(w)
        self._w = np.ones((2, self.n)) if wd is None else np.ascontiguousarray(wd.numpy())
        two_n = 2 * self.n
        if layout is None:
            self._columns, self._scale, self._bias = np.arange(two_n), np.ones(two_n), np.zeros(two_n)
            self._width = None
        else:
            columns, scale, bias = (np.asarray(a).reshape(-1) for a in layout)
            if not (len(columns) == len(scale) == len(bias) == two_n):
                raise ShapeError(f"layout needs {two_n} columns, scales and biases (left then right arm)")
            self._columns = np.ascontiguousarray(columns, dtype=np.int64)
            self._scale = np.ascontiguousarray(scale, dtype=np.float64)
            self._bias = np.ascontiguousarray(bias, dtype=np.float64)
            self._width = int(self._columns.max()) + 1

    def __call__(self, q: Any, chol_inv: Any) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(q)
        dtype = q.dtype if q.dtype in (np.float32, np.float64) else np.dtype(np.float64)
        if self._width is None:
            if q.ndim < 2 or q.shape[-2:] != (2, self.n):
                raise ShapeError(f"q must be (..., 2, {self.n}) arm joints, got shape {q.shape}")
            batch = q.shape[:-2]
        else:
            if q.ndim < 1 or q.shape[-1] < self._width:
                raise ShapeError(f"y must be (..., d) with d >= {self._width} for this layout, got {q.shape}")
            batch = q.shape[:-1]
        li = np.asarray(chol_inv, dtype=np.float64)
        if li.ndim < 2 or li.shape[-2:] != (3, 3):
            raise ShapeError(f"chol_inv must be (..., 3, 3), got shape {li.shape}")
        if li.shape[:-2] != batch[len(batch) - (li.ndim - 2) :] or li.ndim - 2 > len(batch):
            try:
                li = np.broadcast_to(li, (*batch, 3, 3))
            except ValueError as err:
                raise ShapeError(f"chol_inv {li.shape} does not broadcast against q's batch {batch}") from err
        # one compiled specialisation (float64), whatever the input's precision
        flat = np.ascontiguousarray(
            q.reshape(-1, q.shape[-1] if self._width else 2 * self.n), dtype=np.float64
        )
        value = np.empty(flat.shape[0])
        grad = np.empty_like(flat)
        _cost_and_grad(
            flat, np.ascontiguousarray(li.reshape(-1, 3, 3)), self._columns, self._scale, self._bias,
            self._const, self._coef_sin, self._coef_cos, self._axes, self._tool, self._w,
            self.kind == "brm", self.eps, EIGENVALUE_FLOOR, value, grad,
        )  # fmt: skip
        return value.reshape(batch), grad.reshape(q.shape).astype(dtype, copy=False)


@numba.njit(cache=True)
def _eigh3(a: np.ndarray, lam: np.ndarray, vec: np.ndarray) -> None:
    """Eigenvalues lam (3,) and eigenvectors (columns of vec) of the symmetric 3x3 `a` (overwritten),
    by cyclic Jacobi rotations: accurate to rounding, including repeated eigenvalues."""
    for i in range(3):
        for j in range(3):
            vec[i, j] = 1.0 if i == j else 0.0
    scale = 0.0
    for i in range(3):
        for j in range(3):
            scale += a[i, j] * a[i, j]
    for _ in range(32):
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        if off <= 1e-34 * scale:
            break
        for p, r in ((0, 1), (0, 2), (1, 2)):
            apr = a[p, r]
            if apr == 0.0:
                continue
            theta = (a[r, r] - a[p, p]) / (2.0 * apr)
            if abs(theta) > 1e150:
                t = 0.5 / theta
            else:
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # a <- a J, then J^T a, vec <- vec J
                akp, akr = a[k, p], a[k, r]
                a[k, p], a[k, r] = c * akp - s * akr, s * akp + c * akr
            for k in range(3):
                apk, ark = a[p, k], a[r, k]
                a[p, k], a[r, k] = c * apk - s * ark, s * apk + c * ark
            for k in range(3):
                vkp, vkr = vec[k, p], vec[k, r]
                vec[k, p], vec[k, r] = c * vkp - s * vkr, s * vkp + c * vkr
    for i in range(3):
        lam[i] = a[i, i]


@numba.njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@numba.njit(cache=True, inline="always")
def _cross(a, b, out):
    """out = a x b (3-vectors; out may not alias a or b)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(cache=True, inline="always")
def _matmul(a, b, out):
    """out = a @ b for small 2-D arrays (views and transposes welcome; out may not alias a or b)."""
    for r in range(out.shape[0]):
        for k in range(out.shape[1]):
            acc = 0.0
            for j in range(a.shape[1]):
                acc += a[r, j] * b[j, k]
            out[r, k] = acc


@numba.njit(cache=True)
def _cost_and_grad(
    y,
    chol_inv,
    columns,
    scale,
    bias,
    const,
    coef_sin,
    coef_cos,
    axes,
    tool,
    w,
    relative,
    eps,
    floor,
    value,
    grad,
):
    """Per row m of y (M, d): value[m] = d^2(B(q) + eps I, target m) and grad[m] = dd^2/dy[m], with the
    arm joints q[arm, i] = y[m, columns[arm n + i]] * scale[.] + bias[.] and the targets chol_inv[m % T].

    Names follow `manipulability.cost._cost_and_grad`: z, v the joint axes and linear Jacobian
    columns (2, n, 3), rot / pos the end-effector poses, rows the vectors whose Gram matrix is B
    (BAM: w v / 2 of both arms; BRM: a = w (v_l + z_l x p) and w v_r, then B = R_2^T X R_2)."""
    n = axes.shape[1]
    q, joint_grad = np.empty((2, n)), np.empty((2, n))
    z, v, origin = np.empty((2, n, 3)), np.empty((2, n, 3)), np.empty((2, n, 3))
    rot, pos = np.empty((2, 3, 3)), np.empty((2, 3))
    g_v, g_z = np.empty((2, n, 3)), np.zeros((2, n, 3))  # gradients of d^2 in v, z, rot and pos
    g_rot, g_pos = np.zeros((2, 3, 3)), np.zeros((2, 3))
    pose, local, ee, tmp4 = np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4))
    rows, g_rows = np.empty((2 * n, 3)), np.empty((2 * n, 3))
    x, b, tmp3, whitened = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    lam, vec, u, g_b, g_x = (
        np.empty(3),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
    )
    p, g_p, t3, suffix, prefix = np.empty(3), np.zeros(3), np.empty(3), np.empty(3), np.empty(3)
    for m in range(y.shape[0]):
        for k in range(2 * n):
            q[k // n, k % n] = y[m, columns[k]] * scale[k] + bias[k]
        # ---- forward kinematics: pose_i = prod_{k <= i} (C_k + sin q_k S_k + cos q_k K_k); z_i = R_i a_i
        for arm in range(2):
            for i in range(n):
                s, c = math.sin(q[arm, i]), math.cos(q[arm, i])
                for e in range(16):
                    local[e // 4, e % 4] = (
                        const[arm, i, e] + s * coef_sin[arm, i, e] + c * coef_cos[arm, i, e]
                    )
                if i == 0:
                    pose[:, :] = local
                else:
                    _matmul(pose, local, tmp4)
                    pose[:, :] = tmp4
                for r in range(3):
                    z[arm, i, r] = _dot(pose[r, :3], axes[arm, i])
                    origin[arm, i, r] = pose[r, 3]
            _matmul(pose, tool[arm], ee)
            rot[arm] = ee[:3, :3]
            pos[arm] = ee[:3, 3]
            for i in range(n):
                for r in range(3):
                    t3[r] = pos[arm, r] - origin[arm, i, r]
                _cross(z[arm, i], t3, v[arm, i])
        # ---- the ellipsoid B (+ eps I)
        for r in range(3):
            p[r] = pos[1, r] - pos[0, r]
        for i in range(n):
            if relative:
                _cross(z[0, i], p, t3)
                for r in range(3):
                    rows[i, r] = w[0, i] * (v[0, i, r] + t3[r])
                    rows[n + i, r] = w[1, i] * v[1, i, r]
            else:
                for r in range(3):
                    rows[i, r] = 0.5 * w[0, i] * v[0, i, r]
                    rows[n + i, r] = 0.5 * w[1, i] * v[1, i, r]
        _matmul(rows.T, rows, x)
        if relative:
            _matmul(rot[0].T, x, tmp3)
            _matmul(tmp3, rot[0], b)
        else:
            b[:, :] = x
        for r in range(3):
            b[r, r] += eps
        # ---- d^2 = sum log^2 eig(L^-1 B L^-T); G = dd^2/dB = L^-T V diag(2 log(lam) / lam) V^T L^-1
        li = chol_inv[m % chol_inv.shape[0]]
        _matmul(li, b, tmp3)
        _matmul(tmp3, li.T, whitened)
        for r in range(3):
            for k in range(r + 1, 3):
                whitened[r, k] = whitened[k, r] = 0.5 * (whitened[r, k] + whitened[k, r])
        _eigh3(whitened, lam, vec)
        total = 0.0
        for i in range(3):
            lam_i = max(lam[i], floor)
            log_i = math.log(lam_i)
            total += log_i * log_i
            lam[i] = 2.0 * log_i / lam_i  # from here on the weights of G
        value[m] = total
        _matmul(vec.T, li, u)
        for r in range(3):
            for k in range(3):
                g_b[r, k] = (
                    lam[0] * u[0, r] * u[0, k] + lam[1] * u[1, r] * u[1, k] + lam[2] * u[2, r] * u[2, k]
                )
        # ---- to the rows (dX = R_2 G R_2^T for BRM), then to v, z_l, R_2 and the positions
        if relative:
            _matmul(rot[0], g_b, tmp3)
            _matmul(tmp3, rot[0].T, g_x)
        else:
            g_x[:, :] = g_b
        _matmul(rows, g_x, g_rows)  # half the gradient in the rows (X = rows^T rows)
        g_p[:] = 0.0
        for i in range(2 * n):
            arm, j = (0, i) if i < n else (1, i - n)
            factor = 2.0 * w[arm, j] * (1.0 if relative else 0.5)  # 2 (Gram) * d rows / d v
            for r in range(3):
                g_v[arm, j, r] = factor * g_rows[i, r]
            if relative and arm == 0:  # a_j = w (v_j + z_j x p): d/dz_j = p x g, d/dp = g x z_j
                _cross(p, g_v[0, j], g_z[0, j])
                _cross(g_v[0, j], z[0, j], t3)
                for r in range(3):
                    g_p[r] += t3[r]
        if relative:
            for r in range(3):
                g_pos[0, r], g_pos[1, r] = -g_p[r], g_p[r]
            _matmul(x, rot[0], tmp3)  # dB/dR_2 contracted with G: 2 X R_2 G
            _matmul(tmp3, g_b, g_rot[0])
            for r in range(3):
                for k in range(3):
                    g_rot[0, r, k] *= 2.0
        # ---- chain rule to the joints (chain_vjp): dp/dq_j = v_j, dR/dq_j = skew(z_j) R,
        # dv_i/dq_j = z_j x v_i (j <= i), z_i x v_j (j > i), dz_i/dq_j = z_j x z_i (j < i)
        for arm in range(2):
            _matmul(g_rot[arm], rot[arm].T, tmp3)
            axial0, axial1, axial2 = tmp3[2, 1] - tmp3[1, 2], tmp3[0, 2] - tmp3[2, 0], tmp3[1, 0] - tmp3[0, 1]
            suffix[:] = 0.0  # sum_{i >= j} v_i x gv_i + sum_{i > j} z_i x gz_i, then the axial term
            for j in range(n - 1, -1, -1):
                _cross(v[arm, j], g_v[arm, j], t3)
                suffix += t3
                joint_grad[arm, j] = (
                    z[arm, j, 0] * (suffix[0] + axial0)
                    + z[arm, j, 1] * (suffix[1] + axial1)
                    + z[arm, j, 2] * (suffix[2] + axial2)
                    + _dot(g_pos[arm], v[arm, j])
                )
                _cross(z[arm, j], g_z[arm, j], t3)
                suffix += t3
            prefix[:] = 0.0  # sum_{i < j} gv_i x z_i
            for j in range(n):
                joint_grad[arm, j] += _dot(v[arm, j], prefix)
                _cross(g_v[arm, j], z[arm, j], t3)
                prefix += t3
        for k in range(y.shape[1]):
            grad[m, k] = 0.0
        for k in range(2 * n):
            grad[m, columns[k]] = joint_grad[k // n, k % n] * scale[k]
