"""Speed of the bimanual manipulability computations, batched torch against a per-configuration loop.

    python benchmarks/manipulability.py [--robot aloha] [--configs 10000] [--json]

1. The guidance's work per denoising step: value + gradient of `manipulability_cost` for a
   horizon of 16 configurations of both arms (BAM and BRM), against a target profile prepared
   once per chunk (`DistanceReference`), median over repeated runs, beside a
   per-configuration numpy loop with roboticstoolbox-style per-call kinematics (FK and Jacobian
   per call, the closed-form Jacobian derivative, the gradient formula of DESIGN).
2. Batched BAM and BRM for `--configs` configurations beside the same per-call loop.
Figures are CPU wall-clock times on this machine (torch threads as printed).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from manidp.manipulability import manipulability_cost, manipulability_cost_and_grad
from manidp.manipulability.cost_kernel import CostKernel
from manidp.robot import DualArm
from manidp.spd import DistanceReference


def timed(fn: Callable[[], object], runs: int, inner: int) -> float:
    """Median over `runs` of the mean time of `inner` calls, in seconds."""
    for _ in range(max(3, inner // 5)):
        fn()
    samples = []
    for _ in range(runs):
        start = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - start) / inner)
    return statistics.median(samples)


class LoopArm:
    """Per-call kinematics of one arm in numpy, the way a per-configuration toolbox call works."""

    def __init__(self, arm: DualArm, side: int) -> None:
        c = arm.chain
        self.fixed, self.axes = c.fixed[side].numpy(), c.axes[side].numpy()
        self.base, self.tool = c.base[side].numpy(), c.tool[side].numpy()

    @staticmethod
    def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        out = np.eye(4)
        out[:3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
        return out

    def fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pose = self.base.copy()
        zs, ps = [], []
        for i, angle in enumerate(q):
            pose = pose @ self.fixed[i] @ self._rot(self.axes[i], angle)
            zs.append(pose[:3, :3] @ self.axes[i])
            ps.append(pose[:3, 3].copy())
        ee = pose @ self.tool
        jac = np.zeros((6, len(q)))
        for i in range(len(q)):
            jac[:3, i] = np.cross(zs[i], ee[:3, 3] - ps[i])
            jac[3:, i] = zs[i]
        return ee, jac


def loop_bam(arms: tuple[LoopArm, LoopArm], q: np.ndarray) -> np.ndarray:
    (_, jl), (_, jr) = arms[0].fk_jacobian(q[:6]), arms[1].fk_jacobian(q[7:13])
    return 0.25 * (jl[:3] @ jl[:3].T + jr[:3] @ jr[:3].T)


def loop_brm(arms: tuple[LoopArm, LoopArm], q: np.ndarray) -> np.ndarray:
    (tl, jl), (tr, jr) = arms[0].fk_jacobian(q[:6]), arms[1].fk_jacobian(q[7:13])
    r2t = tl[:3, :3].T
    p = tr[:3, 3] - tl[:3, 3]
    a_l = jl[:3] - np.cross(p, jl[3:].T).T
    m = a_l @ a_l.T + jr[:3] @ jr[:3].T
    return r2t @ m @ r2t.T


def _dj(jac: np.ndarray) -> np.ndarray:
    """Closed-form dJ/dq (6, n, n): [:, i, j] = d column i / d q_j."""
    n = jac.shape[1]
    v, w = jac[:3].T, jac[3:].T
    out = np.zeros((6, n, n))
    for i in range(n):
        for j in range(n):
            if j < i:
                out[:3, i, j], out[3:, i, j] = np.cross(w[j], v[i]), np.cross(w[j], w[i])
            else:
                out[:3, i, j] = np.cross(w[i], v[j])
    return out


def _spd_log_map(m: np.ndarray, x: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(m)
    h, ih = (v * np.sqrt(w)) @ v.T, (v / np.sqrt(w)) @ v.T
    lw, lv = np.linalg.eigh(ih @ x @ ih)
    return h @ ((lv * np.log(lw)) @ lv.T) @ h


def loop_bam_cost_and_grad(
    arms: tuple[LoopArm, LoopArm], q: np.ndarray, target: np.ndarray
) -> tuple[float, np.ndarray]:
    """d^2(BAM(q) + eps I, target) and its gradient over the 12 arm joints, per configuration."""
    (_, jl), (_, jr) = arms[0].fk_jacobian(q[:6]), arms[1].fk_jacobian(q[7:13])
    m = 0.25 * (jl[:3] @ jl[:3].T + jr[:3] @ jr[:3].T) + 1e-6 * np.eye(3)
    w, v = np.linalg.eigh(m)
    ih = (v / np.sqrt(w)) @ v.T
    lam = np.linalg.eigvalsh(ih @ target @ ih)
    value = float(np.sum(np.log(lam) ** 2))
    minv = np.linalg.inv(m)
    g_m = -2 * minv @ _spd_log_map(m, target) @ minv
    grad = np.zeros(12)
    for side, jac in ((0, jl), (1, jr)):
        dj = _dj(jac)[:3]  # (3, n, n)
        for k in range(6):
            dm = 0.25 * (dj[:, :, k] @ jac[:3].T + jac[:3] @ dj[:, :, k].T)
            grad[6 * side + k] = np.sum(g_m * dm)
    return value, grad


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robot", default="aloha", choices=["aloha", "nova2_xtrainer"])
    parser.add_argument("--configs", type=int, default=10_000, help="configurations for batched BAM/BRM")
    parser.add_argument("--horizon", type=int, default=16, help="configurations per guidance step")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()

    arm = DualArm.aloha() if args.robot == "aloha" else DualArm.nova2_xtrainer()
    gen = torch.Generator().manual_seed(0)
    q = arm.home + 0.3 * torch.randn(args.horizon, 14, dtype=torch.float64, generator=gen)
    targets = {"bam": arm.bam(q.flip(0)).detach(), "brm": arm.brm(q.flip(0)).detach()}
    references = {kind: DistanceReference(t) for kind, t in targets.items()}
    loop_arms = (LoopArm(arm, 0), LoopArm(arm, 1))
    report: dict[str, object] = {
        "robot": args.robot,
        "torch_threads": torch.get_num_threads(),
        "horizon": args.horizon,
    }

    threads = torch.get_num_threads()
    for kind in targets:

        def guided(kind: str = kind) -> None:
            x = q.clone().requires_grad_()
            manipulability_cost(arm, x, references[kind], kind=kind).sum().backward()

        report[f"cost_grad_{kind}_ms"] = 1e3 * timed(guided, runs=15, inner=50)
        # tiny tensors: one intra-op thread avoids the thread pool's start-up cost
        torch.set_num_threads(1)
        report[f"cost_grad_{kind}_1thread_ms"] = 1e3 * timed(guided, runs=15, inner=50)
        torch.set_num_threads(threads)

    # the compiled kernel of guided sampling (the first call compiles or loads the cache)
    qa = arm.arm_joints(q).numpy()
    for kind in targets:
        kernel = CostKernel(arm, kind)
        chol_inv = references[kind].chol_inv.numpy()
        kernel(qa, chol_inv)
        report[f"kernel_{kind}_ms"] = 1e3 * timed(lambda k=kernel, c=chol_inv: k(qa, c), runs=15, inner=200)
        _, reference_grad = manipulability_cost_and_grad(arm, q, references[kind], kind=kind)
        kernel_grad = kernel(qa, chol_inv)[1].reshape(args.horizon, -1)
        arm_grad = reference_grad[:, arm._arm_index].numpy()
        report[f"kernel_{kind}_max_abs_diff"] = float(np.abs(kernel_grad - arm_grad).max())

    qn, tn = q.numpy(), targets["bam"].numpy()
    # the loop's gradient agrees with autograd (a check that both do the same work)
    x = q.clone().requires_grad_()
    manipulability_cost(arm, x, targets["bam"]).sum().backward()
    loop_grads = np.stack([loop_bam_cost_and_grad(loop_arms, qn[k], tn[k])[1] for k in range(args.horizon)])
    auto = np.concatenate([x.grad[:, :6].numpy(), x.grad[:, 7:13].numpy()], 1)
    report["loop_grad_max_abs_diff"] = float(np.abs(loop_grads - auto).max())
    t_loop = timed(
        lambda: [loop_bam_cost_and_grad(loop_arms, qn[k], tn[k]) for k in range(args.horizon)], 5, 3
    )
    report["cost_grad_bam_loop_ms"] = 1e3 * t_loop
    report["cost_grad_bam_speedup"] = report["cost_grad_bam_loop_ms"] / report["cost_grad_bam_ms"]

    big = arm.home + 0.3 * torch.randn(args.configs, 14, dtype=torch.float64, generator=gen)
    bn = big.numpy()
    n_loop = min(args.configs, 2000)
    for kind, batched, loop in (("bam", arm.bam, loop_bam), ("brm", arm.brm, loop_brm)):
        t_batched = timed(lambda f=batched: f(big), runs=5, inner=2)
        t_per_config = (
            timed(lambda f=loop: [f(loop_arms, bn[k]) for k in range(n_loop)], runs=3, inner=1) / n_loop
        )
        ref = np.stack([loop(loop_arms, bn[k]) for k in range(50)])
        report[f"{kind}_batched_ms"] = 1e3 * t_batched
        report[f"{kind}_loop_ms"] = 1e3 * t_per_config * args.configs
        report[f"{kind}_speedup"] = t_per_config * args.configs / t_batched
        report[f"{kind}_max_abs_diff"] = float(np.abs(batched(big[:50]).numpy() - ref).max())

    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"robot {args.robot}, torch threads {report['torch_threads']}, CPU")
    print(
        f"guidance step: value + gradient of manipulability_cost, {args.horizon} configurations of both arms"
    )
    print(
        f"  BAM  {report['cost_grad_bam_ms']:.3f} ms   (per-configuration numpy loop "
        f"{report['cost_grad_bam_loop_ms']:.1f} ms, {report['cost_grad_bam_speedup']:.0f}x; "
        f"gradients agree to {report['loop_grad_max_abs_diff']:.1e})"
    )
    print(f"  BRM  {report['cost_grad_brm_ms']:.3f} ms")
    print(
        f"  with 1 torch thread: BAM {report['cost_grad_bam_1thread_ms']:.3f} ms, "
        f"BRM {report['cost_grad_brm_1thread_ms']:.3f} ms"
    )
    print(
        f"  compiled CostKernel (guided sampling): BAM {report['kernel_bam_ms']:.3f} ms, "
        f"BRM {report['kernel_brm_ms']:.3f} ms (gradients agree to "
        f"{max(report['kernel_bam_max_abs_diff'], report['kernel_brm_max_abs_diff']):.1e})"
    )
    print(f"batched ellipsoids for {args.configs} configurations (loop timed on {n_loop}, scaled):")
    for kind in ("bam", "brm"):
        print(
            f"  {kind.upper()}  batched {report[f'{kind}_batched_ms']:.1f} ms"
            f"   loop {report[f'{kind}_loop_ms']:.0f} ms"
            f"   {report[f'{kind}_speedup']:.0f}x   (max |diff| {report[f'{kind}_max_abs_diff']:.1e})"
        )


if __name__ == "__main__":
    main()
