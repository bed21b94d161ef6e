import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; before anything imports mujoco

import pytest
import torch

torch.set_num_threads(2)


def random_spd(*shape: int, d: int = 3, seed: int = 0, spread: float = 1.0) -> torch.Tensor:
    """Random SPD matrices (*shape, d, d): Q diag(exp(spread * N(0,1))) Q^T with random rotations Q."""
    gen = torch.Generator().manual_seed(seed)
    a = torch.randn(*shape, d, d, generator=gen, dtype=torch.float64)
    q, _ = torch.linalg.qr(a)
    w = torch.exp(spread * torch.randn(*shape, d, generator=gen, dtype=torch.float64))
    return (q * w.unsqueeze(-2)) @ q.mT


def random_symmetric(*shape: int, d: int = 3, seed: int = 0, scale: float = 1.0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    a = scale * torch.randn(*shape, d, d, generator=gen, dtype=torch.float64)
    return 0.5 * (a + a.mT)


def random_rotation(d: int = 3, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    q, r = torch.linalg.qr(torch.randn(d, d, generator=gen, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r))
    if torch.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


@pytest.fixture
def spd_batch() -> torch.Tensor:
    return random_spd(64, d=3, seed=1)
