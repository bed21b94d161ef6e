"""Typed configuration of the diffusion policy (Chi et al.), with the paper's and a CPU preset."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

PRESETS: dict[str, tuple[int, ...]] = {"cpu": (64, 128, 256), "paper": (256, 512, 1024)}


@dataclass
class DiffusionConfig:
    """Horizons in control steps (10 Hz); observation features are the state observations of DESIGN."""

    action_dim: int = 14
    obs_dims: dict[str, int] = field(default_factory=lambda: {"qpos": 14, "bme_log": 6, "object_state": 0})
    horizon: int = 16
    n_obs_steps: int = 2
    n_action_steps: int = 8
    down_dims: tuple[int, ...] = PRESETS["cpu"]
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 128
    num_train_timesteps: int = 100
    num_inference_steps: int = 10
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    clip_sample: bool = True
    # cameras (optional): one ResNet-18 (GroupNorm) + spatial-softmax encoder per camera. Frames of
    # any recorded size are brought to image_size (H, W) pixels inside the encoder
    # (`vision.fit_images`, at training, evaluation and serving alike): image_resize "crop" cuts the
    # centred window of image_size's aspect and resizes it (antialiased bilinear), "stretch" resizes
    # the whole frame. 240 x 320 by default: ALOHA's 480 x 640 frames halved (the same aspect, no
    # crop), the size the simulation renders; configs saved before image_resize existed load with
    # "crop", which leaves frames of image_size (all such policies accepted) unchanged.
    cameras: tuple[str, ...] = ()
    image_size: tuple[int, int] = (240, 320)
    image_resize: str = "crop"
    crop_fraction: float = 0.9
    vision_width: int = 64
    vision_keypoints: int = 32
    vision_feature_dim: int = 64

    uses_ema: ClassVar[bool] = True  # Chi et al. train with an EMA of the weights

    def __post_init__(self) -> None:
        # the loss regresses the noise and every guidance variant reads the sampler's epsilon: a
        # network trained so and sampled as another prediction type would return noise, not actions
        if self.prediction_type != "epsilon":
            raise ValueError(
                f"prediction_type must be 'epsilon' (the loss and the guidance predict the noise), "
                f"got {self.prediction_type!r}"
            )

    @classmethod
    def preset(cls, name: str, **kwargs: Any) -> DiffusionConfig:
        if name not in PRESETS:
            raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {name!r}")
        return cls(**{"down_dims": PRESETS[name], **kwargs})

    @property
    def state_feature_dim(self) -> int:
        return sum(self.obs_dims.values())

    @property
    def obs_feature_dim(self) -> int:
        """Width of the UNet's condition: (state + camera features) x n_obs_steps."""
        return (self.state_feature_dim + len(self.cameras) * self.vision_feature_dim) * self.n_obs_steps

    def window_kwargs(self) -> dict[str, int]:
        """EpisodeWindows arguments for this policy's training samples."""
        return {
            "horizon": self.horizon,
            "n_obs_steps": self.n_obs_steps,
            "n_action_steps": self.n_action_steps,
        }

    def training_preset(self) -> dict[str, Any]:
        """Optimiser settings over manidp.train's own: none, the loop's defaults are this policy's."""
        return {}

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("down_dims", "cameras", "image_size"):
            d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DiffusionConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown diffusion config field(s) {sorted(unknown)}")
        d = dict(d)
        for key in ("down_dims", "cameras", "image_size"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)
