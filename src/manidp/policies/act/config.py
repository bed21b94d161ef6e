"""Typed configuration of ACT (Zhao et al. 2023), with the paper's and a CPU preset.

Chunk length: the ACT paper predicts 100 actions at 50 Hz, i.e. 2 s. Our policies run at 10 Hz
and the tasks' episodes are 80 steps (8 s), so the default chunk is the same 2 s: 20 control steps,
a quarter of an episode; long enough to carry a whole phase of the plan (approach, squeeze, lift),
short enough that a chunk predicted at the start of a phase still reaches the next.

Decoder layers: the original code builds 7 decoder layers but returns the output of the first
(a bug LeRobot documents), so the trained network is a 1-layer decoder; LeRobot uses 1, and so do
both presets here (the same function, 6 layers' less compute).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

PRESETS: dict[str, dict[str, Any]] = {
    # a training step at batch 64 on one thread: 0.13-0.15 s of CPU time, the DP cpu preset's
    # 0.16-0.19 s (measured interleaved); paper: about 17x the cpu preset's wall time
    "cpu": dict(dim_model=128, n_heads=4, dim_feedforward=512, n_encoder_layers=2, n_vae_encoder_layers=2),
    "paper": dict(dim_model=512, n_heads=8, dim_feedforward=3200, n_encoder_layers=4, n_vae_encoder_layers=4),
}
SCHEDULES = ("constant", "cosine")


@dataclass
class ACTConfig:
    """Chunk in control steps (10 Hz); observation features are the state observations of DESIGN
    (one token per key with a non-zero width) plus one token per camera."""

    action_dim: int = 14
    obs_dims: dict[str, int] = field(default_factory=lambda: {"qpos": 14, "bme_log": 6, "object_state": 0})
    chunk_size: int = 20
    n_action_steps: int = 20  # executed per chunk when temporal ensembling is off
    temporal_ensemble: bool = True  # a chunk every step, actions averaged with exp(-coeff i) weights
    temporal_ensemble_coeff: float = 0.01
    # transformer
    dim_model: int = PRESETS["cpu"]["dim_model"]
    n_heads: int = PRESETS["cpu"]["n_heads"]
    dim_feedforward: int = PRESETS["cpu"]["dim_feedforward"]
    n_encoder_layers: int = PRESETS["cpu"]["n_encoder_layers"]
    n_decoder_layers: int = 1
    dropout: float = 0.1
    # CVAE
    use_vae: bool = True
    latent_dim: int = 32
    n_vae_encoder_layers: int = PRESETS["cpu"]["n_vae_encoder_layers"]
    kl_weight: float = 10.0
    # cameras (optional): the diffusion policy's ResNet-18 (GroupNorm) + spatial-softmax encoder,
    # one token per camera
    # (frames of any size brought to image_size as there: see DiffusionConfig)
    cameras: tuple[str, ...] = ()
    image_size: tuple[int, int] = (240, 320)
    image_resize: str = "crop"
    crop_fraction: float = 0.9
    vision_width: int = 64
    vision_keypoints: int = 32
    vision_feature_dim: int = 64
    # the training settings ACT prefers (the paper's): applied by manidp.train when
    # use_policy_training_preset is true, in place of the loop's (diffusion policy) defaults
    use_policy_training_preset: bool = True
    optimizer_lr: float = 1e-5
    optimizer_weight_decay: float = 1e-4
    lr_schedule: str = "constant"

    # the ACT reference keeps no moving average of the weights; manidp.train's `ema` switch overrides
    uses_ema: ClassVar[bool] = False
    n_obs_steps: ClassVar[int] = 1  # ACT sees the current observation only

    def __post_init__(self) -> None:
        if self.obs_dims.get("qpos", 0) <= 0:
            raise ValueError(f"ACT needs the joint state: obs_dims['qpos'] must be > 0, got {self.obs_dims}")
        if self.chunk_size < 1 or not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(
                f"need 1 <= n_action_steps <= chunk_size, got {self.n_action_steps} and {self.chunk_size}"
            )
        if self.dim_model % self.n_heads:
            raise ValueError(f"dim_model {self.dim_model} must be divisible by n_heads {self.n_heads}")
        if min(self.n_encoder_layers, self.n_decoder_layers, self.latent_dim) < 1:
            raise ValueError("n_encoder_layers, n_decoder_layers and latent_dim must be >= 1")
        if self.use_vae and self.n_vae_encoder_layers < 1:
            raise ValueError("use_vae needs n_vae_encoder_layers >= 1")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {self.dropout}")
        if self.temporal_ensemble_coeff < 0:
            raise ValueError(f"temporal_ensemble_coeff must be >= 0, got {self.temporal_ensemble_coeff}")
        if self.lr_schedule not in SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {SCHEDULES}, got {self.lr_schedule!r}")

    @classmethod
    def preset(cls, name: str, **kwargs: Any) -> ACTConfig:
        if name not in PRESETS:
            raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {name!r}")
        return cls(**{**PRESETS[name], **kwargs})

    @property
    def horizon(self) -> int:
        """The action window a training sample holds (the chunk)."""
        return self.chunk_size

    @property
    def state_keys(self) -> tuple[str, ...]:
        """Observation keys that become encoder tokens, in order."""
        return tuple(k for k, d in self.obs_dims.items() if d > 0)

    def window_kwargs(self) -> dict[str, int]:
        """EpisodeWindows arguments: the current observation and the next chunk_size actions, from
        every step of an episode (chunks that run past the end repeat its last action)."""
        return {"horizon": self.chunk_size, "n_obs_steps": 1, "n_action_steps": self.chunk_size}

    def training_preset(self) -> dict[str, Any]:
        """Optimiser settings manidp.train applies over its own (empty when the preset is off)."""
        if not self.use_policy_training_preset:
            return {}
        return {
            "lr": self.optimizer_lr,
            "weight_decay": self.optimizer_weight_decay,
            "schedule": self.lr_schedule,
        }

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("cameras", "image_size"):
            d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ACTConfig:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown ACT config field(s) {sorted(unknown)}")
        d = dict(d)
        for key in ("cameras", "image_size"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)
