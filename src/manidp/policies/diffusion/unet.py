"""The 1-D temporal conditional UNet of Chi et al.: convolutions over the action horizon, FiLM
conditioning (per-channel scale and bias) from the diffusion-step embedding and observation features.

Tensors inside the network are channels-first (B, C, T). Two of torch's CPU kernels are slow at
this network's sizes; each is replaced here by an exact re-composition of faster kernels (the same
maths, parameters and state_dict names; old against new in `benchmarks/unet_speed.py`):
- `mish`: torch's fused Mish kernel costs about 20x an `exp` per element on CPU; the composition
  `x * tanh(softplus(x))` is about 2x faster forward + backward;
- `GroupNorm1d`: at the bottom level (horizon 4 or less) the backward of `group_norm` is about 2x
  slower than needed; there, while gradients are recorded on CPU, the statistics are taken over a
  flat (B, groups, C / groups * T) view and the per-channel affine map is applied afterwards.
The Mish in front of every block's FiLM layer acts on the same condition, so it is computed once.
The convolutions (about 70% of a training step) are oneDNN's and unchanged: an im2col matrix
multiply was measured too and was not faster at these sizes.
"""

from __future__ import annotations

import itertools
import math

import torch
import torch.nn.functional as F
from torch import nn

# horizon length at or below which `GroupNorm1d` takes its flat path while training on CPU
SHORT_HORIZON = 4


def _short_training_path(x: torch.Tensor) -> bool:
    return (
        x.device.type == "cpu" and x.dim() == 3 and x.shape[-1] <= SHORT_HORIZON and torch.is_grad_enabled()
    )


def mish(x: torch.Tensor) -> torch.Tensor:
    """Mish, x tanh(softplus(x)), elementwise; on CPU composed of vectorised kernels."""
    if x.device.type != "cpu":
        return F.mish(x)
    return x * torch.tanh(F.softplus(x))


class Mish(nn.Module):
    """`mish` as a module (no parameters)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return mish(x)


class GroupNorm1d(nn.GroupNorm):
    """GroupNorm over (B, C, T), the parameters of `nn.GroupNorm`; short horizons take the flat path
    while gradients are recorded on CPU (the same values, a faster backward)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.affine and _short_training_path(x)):
            return super().forward(x)
        b, c, t = x.shape
        normed = F.group_norm(
            x.reshape(b, self.num_groups, (c // self.num_groups) * t), self.num_groups, eps=self.eps
        )
        return torch.addcmul(self.bias[:, None], normed.reshape(b, c, t), self.weight[:, None])


class SinusoidalStepEmbedding(nn.Module):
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


class ConvBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.block = nn.Sequential(
            nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2), GroupNorm1d(groups, c_out), Mish()
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class FiLMResidualBlock(nn.Module):
    """Two conv blocks; the condition scales and shifts the first block's channels."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.conv1 = ConvBlock(c_in, c_out, kernel, groups)
        self.conv2 = ConvBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """x (B, c_in, T), cond (B, cond_dim) -> (B, c_out, T)."""
        return self.modulated(x, self.film(cond))

    def modulated(self, x: torch.Tensor, film: torch.Tensor) -> torch.Tensor:
        """x (B, c_in, T) and this block's FiLM output (B, 2 c_out): scales then biases."""
        scale, bias = film.unsqueeze(-1).chunk(2, dim=1)
        h = torch.addcmul(bias, self.conv1(x), scale)
        return self.conv2(h) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """x (B, horizon, action_dim), timesteps (B,) or (1,), cond (B, cond_dim)
    -> noise estimate (B, horizon, action_dim)."""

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
            SinusoidalStepEmbedding(step_embed_dim),
            nn.Linear(step_embed_dim, 4 * step_embed_dim),
            Mish(),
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
                        FiLMResidualBlock(a, b, c, kernel, groups),
                        FiLMResidualBlock(b, b, c, kernel, groups),
                        nn.Conv1d(b, b, 3, stride=2, padding=1) if not last else nn.Identity(),
                    ]
                )
            )
        mid = down_dims[-1]
        self.mid = nn.ModuleList(
            [FiLMResidualBlock(mid, mid, c, kernel, groups), FiLMResidualBlock(mid, mid, c, kernel, groups)]
        )
        self.up = nn.ModuleList()
        rev = list(reversed(down_dims))
        for a, b in itertools.pairwise(rev):
            self.up.append(
                nn.ModuleList(
                    [
                        FiLMResidualBlock(2 * a, b, c, kernel, groups),
                        FiLMResidualBlock(b, b, c, kernel, groups),
                        nn.ConvTranspose1d(b, b, 4, stride=2, padding=1),
                    ]
                )
            )
        self.final = nn.Sequential(
            ConvBlock(down_dims[0], down_dims[0], kernel, groups), nn.Conv1d(down_dims[0], action_dim, 1)
        )

    def forward(self, x: torch.Tensor, timesteps: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = x.transpose(1, 2)  # (B, C, T)
        c = torch.cat([self.step_embed(timesteps.expand(x.shape[0])), cond], dim=-1)
        act = mish(c)  # the first layer of every block's FiLM, on the same input: once for all

        def block(blk: FiLMResidualBlock, h: torch.Tensor) -> torch.Tensor:
            return blk.modulated(h, blk.film[1](act))

        skips = []
        for block1, block2, down in self.down:
            h = block(block2, block(block1, h))
            skips.append(h)
            h = down(h)
        for blk in self.mid:
            h = block(blk, h)
        for block1, block2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(block(block2, block(block1, h)))
        return self.final(h).transpose(1, 2)
