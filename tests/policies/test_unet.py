"""The faster UNet (issue 11) computes what the module before it computed: the replaced kernels
against torch's own, the whole network against the frozen old module of benchmarks/unet_speed.py."""

import importlib.util
from pathlib import Path

import pytest
import torch
from torch import nn

from manidp.policies.diffusion.unet import SHORT_HORIZON, ConditionalUnet1D, GroupNorm1d, mish

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "unet_speed.py"


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny networks: one thread is faster, and two threads stall on a loaded 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _old_module():
    spec = importlib.util.spec_from_file_location("unet_speed", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.OldConditionalUnet1D


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_mish_equals_torch_mish_in_value_and_gradient(dtype):
    x = torch.cat([torch.linspace(-60, 60, 2001, dtype=dtype), torch.randn(1000, dtype=dtype)])
    ours, ref = x.clone().requires_grad_(), x.clone().requires_grad_()
    y, y_ref = mish(ours), nn.functional.mish(ref)
    y.backward(torch.ones_like(y))
    y_ref.backward(torch.ones_like(y_ref))
    tol = 1e-6 if dtype == torch.float32 else 1e-12
    assert torch.allclose(y, y_ref, rtol=tol, atol=tol)
    assert torch.allclose(ours.grad, ref.grad, rtol=tol, atol=tol)
    assert torch.isfinite(y).all() and torch.isfinite(ours.grad).all()


@pytest.mark.parametrize("horizon", [2, SHORT_HORIZON, 8, 16])
def test_group_norm_equals_torch_group_norm_on_both_paths(horizon):
    torch.manual_seed(0)
    ref = nn.GroupNorm(8, 32)
    nn.init.normal_(ref.weight)
    nn.init.normal_(ref.bias)
    ours = GroupNorm1d(8, 32)
    ours.load_state_dict(ref.state_dict())
    x = 3.0 * torch.randn(5, 32, horizon) + 1.0
    xa, xb = x.clone().requires_grad_(), x.clone().requires_grad_()
    g = torch.randn(5, 32, horizon)
    ya, yb = ours(xa), ref(xb)
    (ya * g).sum().backward()
    (yb * g).sum().backward()
    assert torch.allclose(ya, yb, atol=1e-5)
    for a, b in [(xa.grad, xb.grad), (ours.weight.grad, ref.weight.grad), (ours.bias.grad, ref.bias.grad)]:
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-5)
    with torch.no_grad():
        assert torch.allclose(ours(x), ref(x), atol=1e-5)


def _pair(down_dims=(16, 32, 64), cond_dim=12):
    torch.manual_seed(0)
    old = _old_module()(14, cond_dim, down_dims, step_embed_dim=16)
    new = ConditionalUnet1D(14, cond_dim, down_dims, step_embed_dim=16)
    new.load_state_dict(old.state_dict())  # same names and shapes: checkpoints of the old one load
    return old, new


def test_state_dict_names_and_shapes_are_those_of_the_old_module():
    old, new = _pair()
    assert {k: v.shape for k, v in old.state_dict().items()} == {
        k: v.shape for k, v in new.state_dict().items()
    }
    for down_dims in [(64, 128, 256), (256, 512, 1024)]:  # the cpu and paper presets
        with torch.device("meta"):  # shapes only, no memory or initialisation
            a = _old_module()(14, 40, down_dims)
            b = ConditionalUnet1D(14, 40, down_dims)
        assert [(k, v.shape) for k, v in a.state_dict().items()] == [
            (k, v.shape) for k, v in b.state_dict().items()
        ]


def test_forward_and_gradients_equal_the_old_module():
    old, new = _pair()  # horizon 16 -> 8 -> 4: the bottom level takes the short-horizon path
    gen = torch.Generator().manual_seed(1)
    x, cond = torch.randn(6, 16, 14, generator=gen), torch.randn(6, 12, generator=gen)
    t = torch.randint(0, 100, (6,), generator=gen)
    target = torch.randn(6, 16, 14, generator=gen)
    out_old, out_new = old(x, t, cond), new(x, t, cond)
    assert torch.allclose(out_new, out_old, atol=1e-5)
    nn.functional.mse_loss(out_old, target).backward()
    nn.functional.mse_loss(out_new, target).backward()
    for (name, a), b in zip(old.named_parameters(), new.parameters(), strict=True):
        scale = float(a.grad.abs().max()) + 1e-12
        assert float((a.grad - b.grad).abs().max()) <= 1e-4 * scale, name
    with torch.no_grad():  # sampling (no gradients, batch 1, one step for all) takes the native paths
        assert torch.allclose(new(x[:1], t[:1], cond[:1]), old(x[:1], t[:1], cond[:1]), atol=1e-5)


def test_loss_curve_matches_the_old_module():
    old, new = _pair()
    gen = torch.Generator().manual_seed(2)
    batches = [
        (torch.randn(8, 16, 14, generator=gen), torch.randint(0, 100, (8,), generator=gen),
         torch.randn(8, 12, generator=gen), torch.randn(8, 16, 14, generator=gen))
        for _ in range(3)
    ]  # fmt: skip
    curves = []
    for net in (old, new):
        opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-5)
        losses = []
        for i in range(25):
            x, t, cond, target = batches[i % 3]
            loss = nn.functional.mse_loss(net(x, t, cond), target)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        curves.append(torch.tensor(losses))
    assert curves[0][-1] < 0.9 * curves[0][0]  # it learns, so the comparison is not of constants
    assert torch.allclose(curves[1], curves[0], rtol=1e-4)
