"""Training-step time of the conditional UNet, the module before issue 11 against today's, CPU.

    python benchmarks/unet_speed.py [--repeats 30] [--curve-steps 30] [--json]

Size as in issue 11: `ConditionalUnet1D(14, 80, (64, 128, 256))` (kernel 5, 8 groups, step embedding
128; 4,708,302 parameters), batch 64, horizon 16, one thread. One training step is forward +
MSE loss + backward + AdamW step (lr 1e-4, weight decay 1e-5, as `manidp.train`). Timed, in
interleaved rounds (the order alternates) so that drifts of this shared machine hit all alike:

- old:       the module as it was (frozen below) with AdamW as the trainer made it (for-loop);
- new_net:   today's module, the same AdamW (what the network changes alone give);
- new:       today's module with AdamW(fused=True), as the trainer makes it now.

Medians of wall-clock and of thread CPU time (`time.thread_time`, which a loaded machine inflates
less) per step. Then the loss curves: old and new from the same initial weights, trained on the
same batches for `--curve-steps` steps; their largest relative difference is printed.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import time

import torch
from torch import nn

from manidp.policies.diffusion.unet import ConditionalUnet1D

ACTION_DIM, COND_DIM, DOWN_DIMS, HORIZON, BATCH = 14, 80, (64, 128, 256), 16, 64
LR, WEIGHT_DECAY = 1e-4, 1e-5


# ---------------------------------------------------------------------------------------------
# The module before issue 11, frozen for comparison (not part of the package; same state_dict).
class _OldSinusoidalStepEmbedding(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(
            -math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / (half - 1)
        )
        args = t.float()[:, None] * freqs[None]
        return torch.cat([args.sin(), args.cos()], dim=-1)


class _OldConvBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.block = nn.Sequential(
            nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2), nn.GroupNorm(groups, c_out), nn.Mish()
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class _OldFiLMResidualBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.conv1 = _OldConvBlock(c_in, c_out, kernel, groups)
        self.conv2 = _OldConvBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = self.conv1(x) * scale + bias
        return self.conv2(h) + self.skip(x)


class OldConditionalUnet1D(nn.Module):
    """`manidp.policies.diffusion.unet.ConditionalUnet1D` before issue 11 (commit d58e07e)."""

    def __init__(
        self,
        action_dim: int,
        cond_dim: int,
        down_dims: tuple[int, ...],
        kernel: int = 5,
        groups: int = 8,
        step_embed_dim: int = 128,
    ) -> None:
        super().__init__()
        self.step_embed = nn.Sequential(
            _OldSinusoidalStepEmbedding(step_embed_dim),
            nn.Linear(step_embed_dim, 4 * step_embed_dim),
            nn.Mish(),
            nn.Linear(4 * step_embed_dim, step_embed_dim),
        )
        c = step_embed_dim + cond_dim
        dims = [action_dim, *down_dims]
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(itertools.pairwise(dims)):
            last = i == len(down_dims) - 1
            self.down.append(
                nn.ModuleList(
                    [
                        _OldFiLMResidualBlock(a, b, c, kernel, groups),
                        _OldFiLMResidualBlock(b, b, c, kernel, groups),
                        nn.Conv1d(b, b, 3, stride=2, padding=1) if not last else nn.Identity(),
                    ]
                )
            )
        mid = down_dims[-1]
        self.mid = nn.ModuleList(
            [
                _OldFiLMResidualBlock(mid, mid, c, kernel, groups),
                _OldFiLMResidualBlock(mid, mid, c, kernel, groups),
            ]
        )
        self.up = nn.ModuleList()
        rev = list(reversed(down_dims))
        for a, b in itertools.pairwise(rev):
            self.up.append(
                nn.ModuleList(
                    [
                        _OldFiLMResidualBlock(2 * a, b, c, kernel, groups),
                        _OldFiLMResidualBlock(b, b, c, kernel, groups),
                        nn.ConvTranspose1d(b, b, 4, stride=2, padding=1),
                    ]
                )
            )
        self.final = nn.Sequential(
            _OldConvBlock(down_dims[0], down_dims[0], kernel, groups), nn.Conv1d(down_dims[0], action_dim, 1)
        )

    def forward(self, x: torch.Tensor, timesteps: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = x.transpose(1, 2)
        c = torch.cat([self.step_embed(timesteps.expand(x.shape[0])), cond], dim=-1)
        skips = []
        for block1, block2, down in self.down:
            h = block2(block1(h, c), c)
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, c)
        for block1, block2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(block2(block1(h, c), c))
        return self.final(h).transpose(1, 2)


# ---------------------------------------------------------------------------------------------
def make_batches(n: int, seed: int, batch: int = BATCH) -> list[tuple[torch.Tensor, ...]]:
    """n batches (x (B, horizon, 14), t (B,), cond (B, 80), target noise (B, horizon, 14))."""
    g = torch.Generator().manual_seed(seed)
    return [
        (
            torch.randn(batch, HORIZON, ACTION_DIM, generator=g),
            torch.randint(0, 100, (batch,), generator=g),
            torch.randn(batch, COND_DIM, generator=g),
            torch.randn(batch, HORIZON, ACTION_DIM, generator=g),
        )
        for _ in range(n)
    ]


def training_step(net: nn.Module, opt: torch.optim.Optimizer, batch: tuple[torch.Tensor, ...]) -> float:
    x, t, cond, target = batch
    loss = nn.functional.mse_loss(net(x, t, cond), target)
    opt.zero_grad()
    loss.backward()
    opt.step()
    return float(loss.detach())


def build(kind: str, state: dict[str, torch.Tensor]) -> tuple[nn.Module, torch.optim.Optimizer]:
    """kind: old | new_net | new; all start from the same weights `state`."""
    cls = OldConditionalUnet1D if kind == "old" else ConditionalUnet1D
    net = cls(ACTION_DIM, COND_DIM, DOWN_DIMS)
    net.load_state_dict(state)
    fused = {"fused": True} if kind == "new" else {}
    return net, torch.optim.AdamW(net.parameters(), lr=LR, weight_decay=WEIGHT_DECAY, **fused)


def time_steps(repeats: int, kinds: tuple[str, ...]) -> dict[str, dict[str, float]]:
    torch.manual_seed(0)
    state = OldConditionalUnet1D(ACTION_DIM, COND_DIM, DOWN_DIMS).state_dict()
    models = {k: build(k, state) for k in kinds}
    batch = make_batches(1, seed=1)[0]
    for _ in range(3):  # warm-up (oneDNN primitives, allocator)
        for net, opt in models.values():
            training_step(net, opt, batch)
    wall: dict[str, list[float]] = {k: [] for k in kinds}
    cpu: dict[str, list[float]] = {k: [] for k in kinds}
    for r in range(repeats):
        for k in kinds if r % 2 == 0 else tuple(reversed(kinds)):
            net, opt = models[k]
            w0, c0 = time.perf_counter(), time.thread_time()
            training_step(net, opt, batch)
            cpu[k].append(time.thread_time() - c0)
            wall[k].append(time.perf_counter() - w0)
    return {
        k: {"wall_ms": 1e3 * statistics.median(wall[k]), "thread_ms": 1e3 * statistics.median(cpu[k])}
        for k in kinds
    }


def loss_curves(steps: int) -> dict[str, list[float]]:
    """Old and new (fused AdamW) trained from the same weights on the same `steps` batches."""
    torch.manual_seed(0)
    state = OldConditionalUnet1D(ACTION_DIM, COND_DIM, DOWN_DIMS).state_dict()
    batches = make_batches(4, seed=2)  # cycled: the loss falls as the network fits them
    out = {}
    for kind in ("old", "new"):
        net, opt = build(kind, state)
        out[kind] = [training_step(net, opt, batches[i % len(batches)]) for i in range(steps)]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=30, help="interleaved rounds timed (default 30)")
    parser.add_argument("--curve-steps", type=int, default=30, help="steps of the loss curves (default 30)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    n_params = sum(p.numel() for p in ConditionalUnet1D(ACTION_DIM, COND_DIM, DOWN_DIMS).parameters())
    times = time_steps(args.repeats, ("old", "new_net", "new"))
    curves = loss_curves(args.curve_steps)
    rel = max(abs(a - b) / abs(a) for a, b in zip(curves["old"], curves["new"], strict=True))
    report = {
        "parameters": n_params,
        "batch": BATCH,
        "threads": torch.get_num_threads(),
        "repeats": args.repeats,
        "step_ms": times,
        "new_over_old_wall": times["new"]["wall_ms"] / times["old"]["wall_ms"],
        "new_over_old_thread": times["new"]["thread_ms"] / times["old"]["thread_ms"],
        "new_net_over_old_thread": times["new_net"]["thread_ms"] / times["old"]["thread_ms"],
        "loss_curve_steps": args.curve_steps,
        "loss_first_last_old": [curves["old"][0], curves["old"][-1]],
        "loss_first_last_new": [curves["new"][0], curves["new"][-1]],
        "loss_curve_max_rel_diff": rel,
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"ConditionalUnet1D {n_params:,} parameters, batch {BATCH}, 1 thread, {args.repeats} rounds")
    print(f"{'':10s} {'wall ms':>9s} {'thread ms':>10s}")
    for k, v in times.items():
        print(f"{k:10s} {v['wall_ms']:9.1f} {v['thread_ms']:10.1f}")
    print(
        f"new / old: {report['new_over_old_wall']:.3f} (wall), {report['new_over_old_thread']:.3f} (thread);"
        f" network alone {report['new_net_over_old_thread']:.3f} (thread)"
    )
    print(
        f"loss curves over {args.curve_steps} steps: old {curves['old'][0]:.4f} -> {curves['old'][-1]:.4f},"
        f" new {curves['new'][0]:.4f} -> {curves['new'][-1]:.4f}, largest relative difference {rel:.1e}"
    )


if __name__ == "__main__":
    main()
