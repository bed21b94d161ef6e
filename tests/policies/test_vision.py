import pytest
import torch
from torch import nn

from manidp.errors import InvalidInputError, ShapeError
from manidp.policies.diffusion.vision import (
    CameraEncoder,
    RandomCrop,
    ResNet18GN,
    SpatialSoftmax,
    fit_images,
)

H, W = 48, 64
TINY = dict(image_size=(H, W), crop_fraction=0.9, num_keypoints=4, width=16, feature_dim=8)


def _encoder(cameras=("top", "wrist"), **kw) -> CameraEncoder:
    torch.manual_seed(0)
    return CameraEncoder(cameras, **{**TINY, **kw})


def _uint8(*batch, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (*batch, H, W, 3), generator=g, dtype=torch.uint8)


# ---------------------------------------------------------------- backbone
def test_resnet_feature_map_shape():
    net = ResNet18GN(3, width=16)
    assert net(torch.rand(2, 3, H, W)).shape == (2, 128, 2, 2)  # ceil(48 / 32), ceil(64 / 32)
    assert net(torch.rand(1, 3, 64, 96)).shape == (1, 128, 2, 3)
    assert net.out_channels == 128


def test_groupnorm_everywhere_no_batchnorm():
    net = ResNet18GN(3, width=64)
    norms = [m for m in net.modules() if isinstance(m, nn.modules.batchnorm._NormBase)]
    assert norms == []
    groups = [m for m in net.modules() if isinstance(m, nn.GroupNorm)]
    assert len(groups) == 1 + 4 * 2 * 2 + 3  # stem, two per block, three projections
    assert all(g.num_groups == g.num_channels // 16 for g in groups)
    enc = _encoder()
    assert not any(isinstance(m, nn.modules.batchnorm._NormBase) for m in enc.modules())


def test_full_width_parameter_count():
    n = sum(p.numel() for p in ResNet18GN(3, width=64).parameters())
    assert 11.0e6 < n < 11.4e6  # ResNet-18 without fc: 11.18 M


def test_resnet_topology():
    net = ResNet18GN(3, width=16)
    stem_conv, _, _, pool = net.stem
    assert stem_conv.kernel_size == (7, 7) and stem_conv.stride == (2, 2)
    assert isinstance(pool, nn.MaxPool2d)
    assert len(net.stages) == 4 and all(len(s) == 2 for s in net.stages)
    assert [s[0].conv1.stride[0] for s in net.stages] == [1, 2, 2, 2]
    assert [s[-1].conv2.out_channels for s in net.stages] == [16, 32, 64, 128]


# ---------------------------------------------------------------- spatial softmax
def _peak_pool() -> SpatialSoftmax:
    pool = SpatialSoftmax(1, num_keypoints=1)
    with torch.no_grad():
        pool.keypoints.weight.fill_(1.0)
        pool.keypoints.bias.zero_()
    return pool


@pytest.mark.parametrize(("row", "col"), [(3, 10), (0, 0), (8, 12), (4, 6)])
def test_spatial_softmax_finds_single_peak(row, col):
    h, w = 9, 13
    x = torch.zeros(1, 1, h, w)
    x[0, 0, row, col] = 30.0
    kp = _peak_pool()(x)
    expected = torch.tensor([[-1 + 2 * col / (w - 1), -1 + 2 * row / (h - 1)]])
    torch.testing.assert_close(kp, expected, atol=1e-3, rtol=0)


def test_spatial_softmax_shape_and_range():
    pool = SpatialSoftmax(8, num_keypoints=5)
    out = pool(10 * torch.randn(3, 8, 6, 7))
    assert out.shape == (3, 10) and pool.output_dim == 10
    assert out.abs().max() <= 1.0
    uniform = _peak_pool()(torch.zeros(1, 1, 4, 5))  # uniform attention -> image centre
    torch.testing.assert_close(uniform, torch.zeros(1, 2), atol=1e-6, rtol=0)


def test_spatial_softmax_temperature():
    x = torch.zeros(1, 1, 5, 5)
    x[0, 0, 0, 0] = 2.0
    sharp = SpatialSoftmax(1, 1, temperature=0.1)
    soft = SpatialSoftmax(1, 1, temperature=10.0)
    for pool in (sharp, soft):
        with torch.no_grad():
            pool.keypoints.weight.fill_(1.0)
            pool.keypoints.bias.zero_()
    assert sharp(x)[0, 0] < soft(x)[0, 0] < 0  # a colder softmax moves closer to the peak at (-1, -1)
    assert "log_temperature" not in dict(sharp.named_parameters())
    learnable = SpatialSoftmax(4, 2, learnable_temperature=True)
    learnable(torch.randn(2, 4, 3, 3)).sum().backward()
    assert learnable.log_temperature.grad is not None
    with pytest.raises(InvalidInputError):
        SpatialSoftmax(4, 2, temperature=0.0)
    with pytest.raises(ShapeError, match=r"\(N, 4, h, w\)"):
        SpatialSoftmax(4, 2)(torch.randn(2, 3, 3, 3))


# ---------------------------------------------------------------- crop
def test_eval_crop_is_centre_and_deterministic():
    crop = RandomCrop(0.9).eval()
    x = torch.arange(2 * 3 * H * W, dtype=torch.float32).reshape(2, 3, H, W)
    out = crop(x, torch.Generator().manual_seed(1))
    ch, cw = round(0.9 * H), round(0.9 * W)
    assert out.shape == (2, 3, ch, cw) == (2, 3, *crop.crop_size(H, W))
    top, left = (H - ch) // 2, (W - cw) // 2
    torch.testing.assert_close(out, x[:, :, top : top + ch, left : left + cw])
    torch.testing.assert_close(crop(x), out)


def test_train_crop_random_per_sample_and_reproducible():
    crop = RandomCrop(0.75).train()
    x = torch.arange(8 * 1 * H * W, dtype=torch.float32).reshape(8, 1, H, W) % (H * W)
    a = crop(x, torch.Generator().manual_seed(0))
    b = crop(x, torch.Generator().manual_seed(0))
    c = crop(x, torch.Generator().manual_seed(1))
    assert a.shape == (8, 1, 36, 48)
    torch.testing.assert_close(a, b)
    assert not torch.equal(a, c)
    corners = a[:, 0, 0, 0]  # top-left pixel value encodes each sample's offset
    assert len(set(corners.tolist())) > 1
    for i, v in enumerate(corners.tolist()):  # every crop is a window of its own image
        t, s = divmod(int(v), W)
        torch.testing.assert_close(a[i], x[i, :, t : t + 36, s : s + 48])


def test_crop_fraction_one_and_bad_fraction():
    x = torch.rand(2, 3, 8, 8)
    assert RandomCrop(1.0).train()(x) is x
    for bad in (0.0, 1.5, -0.1):
        with pytest.raises(InvalidInputError):
            RandomCrop(bad)


# ---------------------------------------------------------------- encoder
def test_encoder_output_shapes():
    enc = _encoder()
    assert enc.output_dim == 16 and enc.crop_size == (43, 58)
    out = enc({"top": _uint8(2), "wrist": _uint8(2, seed=1)})
    assert out.shape == (2, 16)
    out = enc({"top": torch.rand(2, 3, 3, H, W), "wrist": torch.rand(2, 3, 3, H, W), "qpos": torch.zeros(1)})
    assert out.shape == (2, 3, 16)  # leading (B, n_obs_steps) dims are kept


def test_uint8_and_float_inputs_agree():
    enc = _encoder(cameras=("top",)).eval()
    img = _uint8(2)
    as_float = img.permute(0, 3, 1, 2).float() / 255.0
    torch.testing.assert_close(enc({"top": img}), enc({"top": as_float}))


def test_separate_weights_per_camera():
    enc = _encoder()
    top, wrist = enc.nets["top"], enc.nets["wrist"]
    assert not set(map(id, top.parameters())) & set(map(id, wrist.parameters()))
    img = _uint8(1)
    out = enc.eval()({"top": img, "wrist": img})
    assert not torch.allclose(out[:, :8], out[:, 8:])  # same image, different networks


def test_train_eval_switch_crop():
    enc = _encoder(cameras=("top",))
    obs = {"top": _uint8(4)}
    enc.eval()
    torch.testing.assert_close(enc(obs, torch.Generator().manual_seed(0)), enc(obs))
    enc.train()
    a = enc(obs, torch.Generator().manual_seed(0))
    b = enc(obs, torch.Generator().manual_seed(0))
    c = enc(obs, torch.Generator().manual_seed(5))
    torch.testing.assert_close(a, b)
    assert not torch.allclose(a, c)


def test_gradients_reach_every_encoder_parameter():
    enc = _encoder().train()
    out = enc({"top": _uint8(2), "wrist": torch.rand(2, 3, H, W)}, torch.Generator().manual_seed(0))
    out.square().sum().backward()
    for name, p in enc.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_state_dict_round_trip():
    enc = _encoder().eval()
    other = CameraEncoder(("top", "wrist"), **TINY).eval()
    other.load_state_dict(enc.state_dict())
    obs = {"top": _uint8(1), "wrist": _uint8(1, seed=2)}
    torch.testing.assert_close(enc(obs), other(obs))
    assert not any("mean" in k or "std" in k for k in enc.state_dict())


@pytest.mark.parametrize(
    ("images", "pattern"),
    [
        (torch.zeros(2, H, W, 4, dtype=torch.uint8), r"'wrist'.*\(\*batch, H, W, 3\)"),
        (torch.zeros(2, 0, W, 3, dtype=torch.uint8), r"'wrist'.*H, W >= 1"),
        (torch.zeros(H, W, 3, dtype=torch.uint8), r"'wrist'.*got \(48, 64, 3\)"),
        (torch.zeros(2, H, W, 3), r"'wrist'.*\(\*batch, 3, H, W\)"),  # float must be channels-first
        (torch.zeros(2, 3, H, W, dtype=torch.int32), r"'wrist'.*dtype"),
        (torch.zeros(3, H, W, 3, dtype=torch.uint8), r"'wrist'.*batch shape"),
    ],
)
def test_wrong_shapes_name_the_camera(images, pattern):
    enc = _encoder()
    with pytest.raises(ShapeError, match=pattern):
        enc({"top": _uint8(2), "wrist": images})


def test_missing_camera_and_bad_values():
    enc = _encoder()
    with pytest.raises(ShapeError, match=r"'wrist'.*expected images for \['top', 'wrist'\]"):
        enc({"top": _uint8(1)})
    with pytest.raises(InvalidInputError, match=r"'top'.*\[0, 1\]"):
        enc({"top": 255 * torch.ones(1, 3, H, W), "wrist": _uint8(1)})
    with pytest.raises(InvalidInputError):
        CameraEncoder(("top", "top"), **TINY)
    with pytest.raises(InvalidInputError):
        CameraEncoder(("cam.top",), **TINY)


# ---------------------------------------------------------------- frames of any recorded size
def test_fit_images_same_size_is_untouched_and_constant_stays_constant():
    x = torch.rand(2, 3, 24, 32)
    assert fit_images(x, (24, 32)) is x
    grey = torch.full((1, 3, 480, 640), 0.25)
    for mode in ("crop", "stretch"):
        out = fit_images(grey, (240, 320), mode)
        assert out.shape == (1, 3, 240, 320) and torch.allclose(out, grey[..., :240, :320], atol=1e-6)


def test_fit_images_crop_keeps_the_aspect_stretch_keeps_the_field_of_view():
    """A 480 x 720 frame (wider than 3:4) whose outer 40 columns each side are white: "crop" cuts
    them (the centred 480 x 640 window, then halved), "stretch" keeps them at the edges."""
    wide = torch.zeros(1, 3, 480, 720)
    wide[..., :40], wide[..., -40:] = 1.0, 1.0
    cropped, stretched = fit_images(wide, (240, 320), "crop"), fit_images(wide, (240, 320), "stretch")
    assert cropped.shape == stretched.shape == (1, 3, 240, 320)
    assert cropped.max() == 0.0 and stretched[..., 0].min() > 0.9 and stretched[..., 160].max() == 0.0
    tall = torch.zeros(1, 3, 600, 640)
    tall[..., :60, :], tall[..., -60:, :] = 1.0, 1.0  # the rows "crop" cuts from a taller frame
    assert fit_images(tall, (240, 320), "crop").max() == 0.0


def test_fit_images_antialiases_when_downscaling():
    """A one-pixel checkerboard shrunk 4.8x is a flat mid-grey, not an aliased pattern."""
    board = ((torch.arange(480)[:, None] + torch.arange(640)[None]) % 2).float().expand(1, 3, 480, 640)
    out = fit_images(board, (100, 133), "stretch")
    assert out.shape == (1, 3, 100, 133) and (out - 0.5).abs().max() < 0.05
    assert 0.0 <= out.min() and out.max() <= 1.0


def test_encoder_takes_any_recorded_size_through_the_one_transform():
    """The encoder's features of 480 x 640 frames are those of the frames resized by `fit_images`
    (the same function whatever calls the encoder: training, evaluation, serving); cameras of
    different sizes mix; uint8 and float frames of one size agree."""
    enc = _encoder().eval()
    g = torch.Generator().manual_seed(1)
    big = torch.randint(0, 256, (2, 480, 640, 3), generator=g, dtype=torch.uint8)
    small = fit_images(big.permute(0, 3, 1, 2).float() / 255.0, (H, W))
    with torch.no_grad():
        a = enc({"top": big, "wrist": _uint8(2)})
        b = enc({"top": small, "wrist": _uint8(2)})
        c = enc({"top": big.permute(0, 3, 1, 2).float() / 255.0, "wrist": _uint8(2)})
    assert a.shape == (2, enc.output_dim)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(a, c, atol=1e-5, rtol=1e-5)
    stretch = _encoder(resize="stretch").eval()
    with torch.no_grad():
        wide = torch.randint(0, 256, (1, 480, 720, 3), generator=g, dtype=torch.uint8)
        assert stretch({"top": wide, "wrist": _uint8(1)}).shape == (1, stretch.output_dim)
    with pytest.raises(InvalidInputError, match="resize mode"):
        CameraEncoder(("top",), **{**TINY, "resize": "pad"})
