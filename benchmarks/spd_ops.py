"""Throughput of the batched SPD operations against a per-matrix scipy loop, and SPD-GMM timing.

    python benchmarks/spd_ops.py [--pairs 10000] [--loop-pairs 10000] [--json]

Times are the best of `--repeat` runs on this machine's CPU (torch threads as set by torch).
The scipy loop does the same work per matrix: sqrtm / inverse / logm / expm, and for the
gradient the closed form d/dB d^2(A, B) = 2 A^-1/2 logm(C) C^-1 A^-1/2, C = A^-1/2 B A^-1/2.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np
import scipy.linalg
import torch

from manidp import spd
from manidp.data import SyntheticBMEConfig, synthesize_bme_demos
from manidp.learning import SPDGMM


def best_time(fn: Callable[[], object], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def random_spd(n: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    a = torch.randn(n, 3, 3, generator=gen, dtype=torch.float64)
    return a @ a.mT + 0.1 * torch.eye(3, dtype=torch.float64)


def scipy_log_map(s: np.ndarray, x: np.ndarray) -> np.ndarray:
    h = scipy.linalg.sqrtm(s).real
    ih = np.linalg.inv(h)
    return h @ scipy.linalg.logm(ih @ x @ ih).real @ h


def scipy_exp_map(s: np.ndarray, u: np.ndarray) -> np.ndarray:
    h = scipy.linalg.sqrtm(s).real
    ih = np.linalg.inv(h)
    return h @ scipy.linalg.expm(ih @ u @ ih) @ h


def scipy_distance_sq_and_grad(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    ih = np.linalg.inv(scipy.linalg.sqrtm(a).real)
    c = ih @ b @ ih
    log_c = scipy.linalg.logm(c).real
    return float(np.sum(log_c**2)), 2 * ih @ log_c @ np.linalg.inv(c) @ ih


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--pairs", type=int, default=10_000, help="batch size of 3x3 pairs (default 10000)")
    parser.add_argument("--loop-pairs", type=int, default=10_000, help="pairs timed in the scipy loop")
    parser.add_argument("--repeat", type=int, default=5, help="runs per measurement, best kept (default 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = parser.parse_args()

    a, b = random_spd(args.pairs, 0), random_spd(args.pairs, 1)
    u = spd.log_map(a, b)
    an, bn, un = a.numpy(), b.numpy(), u.numpy()
    n_loop = min(args.loop_pairs, args.pairs)

    def grad_batched() -> None:
        bb = b.clone().requires_grad_()
        spd.distance_sq(a, bb).sum().backward()

    ops = {
        "log_map": (lambda: spd.log_map(a, b), lambda: [scipy_log_map(an[i], bn[i]) for i in range(n_loop)]),
        "exp_map": (lambda: spd.exp_map(a, u), lambda: [scipy_exp_map(an[i], un[i]) for i in range(n_loop)]),
        "distance_sq+grad": (
            grad_batched,
            lambda: [scipy_distance_sq_and_grad(an[i], bn[i]) for i in range(n_loop)],
        ),
    }
    report: dict[str, object] = {
        "pairs": args.pairs,
        "loop_pairs": n_loop,
        "torch_threads": torch.get_num_threads(),
    }
    for name, (batched, loop) in ops.items():
        t_batched = best_time(batched, args.repeat)
        t_loop = best_time(loop, 1) * args.pairs / n_loop
        report[name] = {
            "batched_ms": 1e3 * t_batched,
            "loop_ms": 1e3 * t_loop,
            "batched_pairs_per_s": args.pairs / t_batched,
            "speedup": t_loop / t_batched,
        }

    # agreement of the batched gradient with the scipy closed form (a sanity check of the timing)
    bb = b[:100].clone().requires_grad_()
    spd.distance_sq(a[:100], bb).sum().backward()
    ref = np.stack([scipy_distance_sq_and_grad(an[i], bn[i])[1] for i in range(100)])
    report["grad_max_abs_diff"] = float(np.abs(bb.grad.numpy() - ref).max())

    demos = synthesize_bme_demos(SyntheticBMEConfig(scenario="turning", n_demos=5, n_steps=100))
    t_all, x_all = demos.flat()
    query = demos.t[0]
    fit_s = best_time(lambda: SPDGMM(5).fit(t_all, x_all), args.repeat)
    model = SPDGMM(5).fit(t_all, x_all)
    regress_s = best_time(lambda: model.regress(query), args.repeat)
    report["spd_gmm"] = {
        "samples": int(t_all.shape[0]),
        "queries": int(query.shape[0]),
        "em_iterations": model.n_iter_,
        "fit_s": fit_s,
        "regress_s": regress_s,
        "fit_plus_regress_s": fit_s + regress_s,
    }

    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"{args.pairs} pairs of 3x3 SPD matrices, float64, torch threads {report['torch_threads']}")
    print(f"(scipy loop timed on {n_loop} pairs, scaled to {args.pairs})")
    print(f"{'operation':18s} {'batched ms':>11s} {'scipy loop ms':>14s} {'speed-up':>9s}")
    for name in ops:
        r = report[name]
        print(f"{name:18s} {r['batched_ms']:11.2f} {r['loop_ms']:14.1f} {r['speedup']:8.0f}x")
    print(f"gradient vs closed form: max |diff| = {report['grad_max_abs_diff']:.2e}")
    g = report["spd_gmm"]
    print(
        f"SPDGMM(5).fit on {g['samples']} samples ({g['em_iterations']} EM iterations): {g['fit_s']:.3f} s; "
        f"regress at {g['queries']} times: {g['regress_s']:.3f} s; total {g['fit_plus_regress_s']:.3f} s"
    )


if __name__ == "__main__":
    main()
