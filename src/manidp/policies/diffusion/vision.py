"""Camera observation encoder of the diffusion policy (Chi et al.), written with plain `torch.nn`.

Per camera: `fit_images` to the configured ``image_size`` -> random crop (training) or centre
crop (evaluation) -> ImageNet normalisation -> ResNet-18 with GroupNorm instead of BatchNorm (no
global pooling, no fc) -> spatial-softmax keypoints -> Linear. Each camera has its own weights; the
features of all cameras are concatenated.

Images of any recorded size are accepted: `fit_images` brings them to ``image_size`` here, inside
the encoder, so training, evaluation and serving go through the same transform and cannot differ.
Resize ``"crop"`` (the default) first cuts the largest centred window with the aspect ratio of
``image_size`` (nothing when the aspects agree, e.g. ALOHA's 480 x 640 frames for 240 x 320), then
resizes it bilinearly with antialiasing; ``"stretch"`` resizes the whole frame, distorting it when
the aspects differ. Frames already of ``image_size`` pass unchanged.

Shapes and units:

- Images: uint8 ``(*batch, H0, W0, 3)`` (channels last, values 0..255) or float
  ``(*batch, 3, H0, W0)`` (channels first, values in [0, 1]), of any size ``(H0, W0)`` in pixels;
  ``*batch`` is one or more leading dimensions (e.g. ``(B,)`` or ``(B, n_obs_steps)``). The
  networks see ``image_size = (H, W)`` after `fit_images`.
- Crop: ``(round(f * H), round(f * W))`` pixels for ``crop_fraction`` f, one offset per image.
- `ResNet18GN`: ``(N, C, h, w) -> (N, 8 * width, ceil(h / 32), ceil(w / 32))``.
- `SpatialSoftmax`: ``(N, C, h, w) -> (N, 2K)``, the expected ``(x, y)`` of each of the K keypoint
  maps in normalised image coordinates, interleaved ``(x_1, y_1, x_2, y_2, ...)``: x = -1 at the
  centre of the left-most pixel column and +1 at the right-most, y = -1 at the top row and +1 at
  the bottom row.
- `CameraEncoder`: ``{camera: images} -> (*batch, n_cameras * feature_dim)``, cameras in the order
  given at construction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
from torch import nn
from torch.nn import functional as F

from manidp.errors import InvalidInputError, ShapeError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
GROUP_SIZE = 16  # channels per GroupNorm group, as Chi et al. (num_groups = channels // 16)
RESIZE_MODES = ("crop", "stretch")


def fit_images(images: torch.Tensor, size: tuple[int, int], mode: str = "crop") -> torch.Tensor:
    """Float images (N, 3, H0, W0) in [0, 1] -> (N, 3, H, W) for ``size = (H, W)`` pixels, in [0, 1].

    ``mode`` "crop": the largest centred window with the aspect ratio of ``size`` (rows or columns
    cut evenly from both sides), then a bilinear resize with antialiasing; "stretch": the resize of
    the whole frame. Images already of ``size`` are returned as they are (the same tensor).
    """
    if mode not in RESIZE_MODES:
        raise InvalidInputError(f"image resize mode must be one of {list(RESIZE_MODES)}, got {mode!r}")
    if images.ndim != 4 or images.shape[1] != 3 or min(images.shape[-2:]) < 1:
        raise ShapeError(f"fit_images expects images (N, 3, H, W) with H, W >= 1, got {tuple(images.shape)}")
    h, w = int(size[0]), int(size[1])
    h0, w0 = images.shape[-2:]
    if (h0, w0) == (h, w):
        return images
    x = images
    if mode == "crop":
        if h0 * w > w0 * h:  # taller than the target aspect: cut rows
            ch = max(1, round(w0 * h / w))
            top = (h0 - ch) // 2
            x = x[:, :, top : top + ch, :]
        elif h0 * w < w0 * h:  # wider: cut columns
            cw = max(1, round(h0 * w / h))
            left = (w0 - cw) // 2
            x = x[:, :, :, left : left + cw]
    if tuple(x.shape[-2:]) == (h, w):
        return x
    # antialias=True low-pass filters when downscaling (no aliasing); the triangle filter's weights
    # are non-negative, so the values stay in [0, 1] up to rounding, which the clamp removes
    return F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False, antialias=True).clamp(0.0, 1.0)


def group_norm(channels: int) -> nn.GroupNorm:
    """GroupNorm with ``channels // 16`` groups (at least one)."""
    return nn.GroupNorm(max(1, channels // GROUP_SIZE), channels)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with GroupNorm and ReLU, plus the identity (or a strided 1x1 projection)."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.norm1 = group_norm(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.norm2 = group_norm(c_out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(
                nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False), group_norm(c_out)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.relu(self.norm1(self.conv1(x)))
        h = self.norm2(self.conv2(h))
        return self.relu(h + self.downsample(x))


class ResNet18GN(nn.Module):
    """ResNet-18 trunk with GroupNorm: (N, in_channels, H, W) -> (N, 8 * width, ceil(H/32), ceil(W/32)).

    Stem: 7x7 convolution with stride 2, GroupNorm, ReLU, 3x3 max-pool with stride 2; then four stages
    of two `BasicBlock` each with ``width, 2 width, 4 width, 8 width`` channels and strides 1, 2, 2, 2.
    ``width=64`` is the standard network (about 11.2 M parameters); smaller widths are for tests.
    Weights are randomly initialised (He initialisation); no pretrained weights are loaded.
    """

    def __init__(self, in_channels: int = 3, width: int = 64) -> None:
        super().__init__()
        if in_channels < 1 or width < 1:
            raise InvalidInputError(f"in_channels and width must be >= 1, got {in_channels} and {width}")
        self.in_channels, self.width = in_channels, width
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, width, 7, stride=2, padding=3, bias=False),
            group_norm(width),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        stages = []
        c_in = width
        for i, stride in enumerate((1, 2, 2, 2)):
            c_out = width * 2**i
            stages.append(nn.Sequential(BasicBlock(c_in, c_out, stride), BasicBlock(c_out, c_out)))
            c_in = c_out
        self.stages = nn.Sequential(*stages)
        self.out_channels = c_in
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x))


def _pixel_coords(n: int, like: torch.Tensor) -> torch.Tensor:
    """Normalised coordinates of n pixel centres: -1 .. +1 (0 for a single pixel)."""
    if n == 1:
        return torch.zeros(1, device=like.device, dtype=like.dtype)
    return torch.linspace(-1.0, 1.0, n, device=like.device, dtype=like.dtype)


class SpatialSoftmax(nn.Module):
    """Keypoints of a feature map: (N, in_channels, h, w) -> (N, 2 * num_keypoints).

    A 1x1 convolution makes K keypoint maps; each map is turned into a distribution over its h * w
    pixels by a softmax of ``logits / temperature`` and the keypoint is the expected pixel
    position ``(x, y)`` in normalised coordinates (-1 at the first pixel's centre, +1 at the last's),
    so it always lies in [-1, 1]. Output order: ``(x_1, y_1, ..., x_K, y_K)``.

    The temperature is fixed (default 1) unless ``learnable_temperature=True``, in which case its log
    is a parameter initialised at ``log(temperature)`` (positive by construction).
    """

    def __init__(
        self,
        in_channels: int,
        num_keypoints: int = 32,
        temperature: float = 1.0,
        learnable_temperature: bool = False,
    ) -> None:
        super().__init__()
        if num_keypoints < 1:
            raise InvalidInputError(f"num_keypoints must be >= 1, got {num_keypoints}")
        if not temperature > 0 or not math.isfinite(temperature):
            raise InvalidInputError(f"temperature must be positive and finite, got {temperature}")
        self.in_channels, self.num_keypoints = in_channels, num_keypoints
        self.keypoints = nn.Conv2d(in_channels, num_keypoints, 1)
        log_t = torch.tensor(math.log(temperature))
        if learnable_temperature:
            self.log_temperature = nn.Parameter(log_t)
        else:
            self.register_buffer("log_temperature", log_t, persistent=False)

    @property
    def output_dim(self) -> int:
        return 2 * self.num_keypoints

    @property
    def temperature(self) -> torch.Tensor:
        return self.log_temperature.exp()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ShapeError(
                f"SpatialSoftmax expects a feature map (N, {self.in_channels}, h, w), got {tuple(x.shape)}"
            )
        n, _, h, w = x.shape
        logits = self.keypoints(x).flatten(2) / self.temperature  # (N, K, h * w)
        attention = logits.softmax(dim=-1)
        ys, xs = _pixel_coords(h, attention), _pixel_coords(w, attention)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")  # (h, w) each
        grid = torch.stack([grid_x.reshape(-1), grid_y.reshape(-1)], dim=-1)  # (h * w, 2) as (x, y)
        return (attention @ grid).reshape(n, 2 * self.num_keypoints)


class RandomCrop(nn.Module):
    """Crop ``(round(fraction * H), round(fraction * W))`` pixels from images (N, C, H, W).

    In training mode each image gets its own uniformly random offset, drawn from ``generator``
    when given (else from torch's global generator); in evaluation mode every image is cropped at
    the centre. ``fraction=1`` returns the images unchanged.
    """

    def __init__(self, fraction: float = 0.9) -> None:
        super().__init__()
        if not 0.0 < fraction <= 1.0:
            raise InvalidInputError(f"crop fraction must be in (0, 1], got {fraction}")
        self.fraction = fraction

    def crop_size(self, height: int, width: int) -> tuple[int, int]:
        """The crop of a ``height x width`` image, in pixels (at least 1 x 1)."""
        return max(1, round(self.fraction * height)), max(1, round(self.fraction * width))

    def forward(self, images: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        if images.ndim != 4:
            raise ShapeError(f"RandomCrop expects images (N, C, H, W), got {tuple(images.shape)}")
        n, _, height, width = images.shape
        ch, cw = self.crop_size(height, width)
        if (ch, cw) == (height, width):
            return images
        if not self.training or n == 0:
            top, left = (height - ch) // 2, (width - cw) // 2
            return images[:, :, top : top + ch, left : left + cw]
        device = generator.device if generator is not None else torch.device("cpu")
        tops = torch.randint(0, height - ch + 1, (n,), generator=generator, device=device).tolist()
        lefts = torch.randint(0, width - cw + 1, (n,), generator=generator, device=device).tolist()
        return torch.stack(
            [images[i, :, t : t + ch, s : s + cw] for i, (t, s) in enumerate(zip(tops, lefts, strict=True))]
        )


class CameraFeatures(nn.Module):
    """One camera's network: `ResNet18GN` -> `SpatialSoftmax` -> Linear(2K -> feature_dim)."""

    def __init__(self, num_keypoints: int, width: int, feature_dim: int) -> None:
        super().__init__()
        self.backbone = ResNet18GN(3, width)
        self.pool = SpatialSoftmax(self.backbone.out_channels, num_keypoints)
        self.out = nn.Linear(self.pool.output_dim, feature_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.pool(self.backbone(x)))


class CameraEncoder(nn.Module):
    """Features of the camera images of one observation: {camera: images} -> (*batch, output_dim).

    ``images[camera]`` is uint8 ``(*batch, H0, W0, 3)`` or float ``(*batch, 3, H0, W0)`` in [0, 1]
    of any size, brought to ``image_size`` by `fit_images` with ``resize`` ("crop" or "stretch");
    cameras may differ in size; keys that are not cameras of this encoder are ignored. Each camera has
    its own `ResNet18GN`, `SpatialSoftmax` (``num_keypoints``) and Linear to ``feature_dim``
    features; the cameras' features are concatenated in the order of ``cameras``. ``.train()``
    crops at random (one offset per image, from ``generator`` when given), ``.eval()`` at the centre.
    """

    def __init__(
        self,
        cameras: tuple[str, ...],
        image_size: tuple[int, int] = (240, 320),
        crop_fraction: float = 0.9,
        num_keypoints: int = 32,
        width: int = 64,
        feature_dim: int = 64,
        resize: str = "crop",
    ) -> None:
        super().__init__()
        cameras = tuple(cameras)
        if not cameras:
            raise InvalidInputError("CameraEncoder needs at least one camera")
        if len(set(cameras)) != len(cameras):
            raise InvalidInputError(f"camera names must be unique, got {cameras}")
        for name in cameras:
            if not isinstance(name, str) or not name or "." in name:
                raise InvalidInputError(f"camera names must be non-empty strings without '.', got {name!r}")
        if len(image_size) != 2 or min(image_size) < 1:
            raise InvalidInputError(f"image_size must be (H, W) with positive sizes, got {image_size}")
        if resize not in RESIZE_MODES:
            raise InvalidInputError(f"image resize mode must be one of {list(RESIZE_MODES)}, got {resize!r}")
        if feature_dim < 1:
            raise InvalidInputError(f"feature_dim must be >= 1, got {feature_dim}")
        self.cameras = cameras
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.resize = resize
        self.feature_dim = feature_dim
        self.crop = RandomCrop(crop_fraction)
        self.nets = nn.ModuleDict({c: CameraFeatures(num_keypoints, width, feature_dim) for c in cameras})
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(3, 1, 1), persistent=False)

    @property
    def output_dim(self) -> int:
        return len(self.cameras) * self.feature_dim

    @property
    def crop_size(self) -> tuple[int, int]:
        """The (height, width) in pixels of the crop the networks see."""
        return self.crop.crop_size(*self.image_size)

    def _to_float(self, camera: str, images: torch.Tensor) -> tuple[torch.Tensor, tuple[int, ...]]:
        """Checked images of one camera as float (N, 3, H, W) in [0, 1] at ``image_size`` (through
        `fit_images`), and the leading batch shape."""
        if not isinstance(images, torch.Tensor):
            raise ShapeError(f"camera {camera!r}: expected a torch.Tensor of images, got {type(images)}")
        dtype = self.mean.dtype
        if images.dtype == torch.uint8:
            if images.ndim < 4 or images.shape[-1] != 3 or min(images.shape[-3:-1]) < 1:
                raise ShapeError(
                    f"camera {camera!r}: uint8 images must be (*batch, H, W, 3) with H, W >= 1, "
                    f"got {tuple(images.shape)}"
                )
            batch, (h0, w0) = tuple(images.shape[:-3]), tuple(images.shape[-3:-1])
            x = images.reshape(-1, h0, w0, 3).permute(0, 3, 1, 2).to(dtype) / 255.0
        elif images.is_floating_point():
            if images.ndim < 4 or images.shape[-3] != 3 or min(images.shape[-2:]) < 1:
                raise ShapeError(
                    f"camera {camera!r}: float images must be (*batch, 3, H, W) in [0, 1] with H, W >= 1, "
                    f"got {tuple(images.shape)}"
                )
            batch, (h0, w0) = tuple(images.shape[:-3]), tuple(images.shape[-2:])
            x = images.reshape(-1, 3, h0, w0).to(dtype)
            if x.numel() and not (torch.isfinite(x).all() and x.min() >= -1e-3 and x.max() <= 1 + 1e-3):
                raise InvalidInputError(
                    f"camera {camera!r}: float images must be finite and in [0, 1], "
                    f"got values in [{x.min().item():.3g}, {x.max().item():.3g}]"
                )
        else:
            raise ShapeError(
                f"camera {camera!r}: images must be uint8 (*batch, H, W, 3) or float "
                f"(*batch, 3, H, W), got dtype {images.dtype}"
            )
        if x.shape[0] == 0:
            return x.new_zeros((0, 3, *self.image_size)), batch
        return fit_images(x, self.image_size, self.resize), batch

    def forward(
        self, images: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        missing = [c for c in self.cameras if c not in images]
        if missing:
            raise ShapeError(
                f"camera(s) {missing} missing: expected images for {list(self.cameras)}, "
                f"got keys {sorted(images)}"
            )
        features, batch = [], None
        for camera in self.cameras:
            x, b = self._to_float(camera, images[camera])
            if batch is None:
                batch = b
            elif b != batch:
                raise ShapeError(
                    f"camera {camera!r}: batch shape {b} differs from camera {self.cameras[0]!r}'s {batch}"
                )
            x = (self.crop(x, generator) - self.mean) / self.std
            features.append(self.nets[camera](x))
        return torch.cat(features, dim=-1).reshape(*batch, self.output_dim)
