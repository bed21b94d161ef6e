"""The diffusion policy (Chi et al.): DDPM training, DDIM sampling of action chunks, normalisation
inside the policy, an observation history and an action queue for closed-loop control.

Observations are the state features of DESIGN per observation step: qpos (14), the BME as the
Mandel vector of its log at identity (6) and the task's object state, each min/max-normalised,
concatenated over the `n_obs_steps` most recent steps into the FiLM condition of the UNet.
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from diffusers import DDIMScheduler, DDPMScheduler
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from manidp.data.dataset import OBS_KEYS, bme_features
from manidp.data.normalizer import MinMaxNormalizer
from manidp.errors import FileFormatError, ManidpError, ShapeError
from manidp.policies.diffusion.config import DiffusionConfig
from manidp.policies.diffusion.network import NoisePredictor
from manidp.utils.io import atomic_path, write_json_atomic

CONFIG_FILE, WEIGHTS_FILE = "config.json", "model.safetensors"
POLICY_TYPE = "manidp.diffusion"


class DiffusionPolicy(nn.Module):
    """Batches use the keys of `manidp.data.EpisodeWindows`: obs/<key> (B, n_obs, dim) and
    action (B, horizon, 14)."""

    def __init__(self, config: DiffusionConfig, normalizers: dict[str, MinMaxNormalizer]) -> None:
        super().__init__()
        missing = {"action", *(k for k, d in config.obs_dims.items() if d > 0)} - set(normalizers)
        if missing:
            raise ValueError(f"normalizers missing for {sorted(missing)}")
        self.config, self.normalizers = config, normalizers
        self.model = NoisePredictor(config)
        kwargs = dict(
            num_train_timesteps=config.num_train_timesteps,
            beta_schedule=config.beta_schedule,
            prediction_type=config.prediction_type,
            clip_sample=config.clip_sample,
        )
        self.train_scheduler = DDPMScheduler(**kwargs)
        self.sample_scheduler = DDIMScheduler(**kwargs)
        self.profile = None  # the task's BME profile, when known (for metrics; ManiDP steers with it)
        self.reset()

    name = "dp"

    # ------------------------------------------------------------------ data
    @staticmethod
    def fit_normalizers(dataset) -> dict[str, MinMaxNormalizer]:
        """Min/max statistics of every observation key and of the actions over a dataset's episodes."""
        feats = dataset.features
        out = {
            k: MinMaxNormalizer.fit(np.concatenate([f[k] for f in feats]))
            for k in OBS_KEYS
            if np.concatenate([f[k] for f in feats]).shape[-1] > 0
        }
        out["action"] = MinMaxNormalizer.fit(np.concatenate([f["action"] for f in feats]))
        return out

    def _condition(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = []
        for key, dim in self.config.obs_dims.items():
            if dim == 0:
                continue
            x = obs[f"obs/{key}"]
            if x.shape[-1] != dim or x.shape[-2] != self.config.n_obs_steps:
                raise ShapeError(
                    f"obs/{key} must be (B, {self.config.n_obs_steps}, {dim}), got {tuple(x.shape)}"
                )
            parts.append(self.normalizers[key].normalize(x.float()))
        return torch.cat(parts, dim=-1).flatten(1)

    def _images(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor] | None:
        if not self.config.cameras:
            return None
        missing = [c for c in self.config.cameras if f"obs/images/{c}" not in obs]
        if missing:
            raise ShapeError(
                f"the observation lacks obs/images/{missing[0]} (cameras {list(self.config.cameras)})"
            )
        return {c: obs[f"obs/images/{c}"] for c in self.config.cameras}

    # -------------------------------------------------------------- training
    def compute_loss(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """DDPM epsilon-prediction MSE on normalised actions."""
        actions = self.normalizers["action"].normalize(batch["action"].float())
        # drawn where the generator lives (CPU generators keep runs reproducible on any device)
        where = generator.device if generator is not None else actions.device
        noise = torch.randn(actions.shape, generator=generator, device=where).to(actions.device)
        t = torch.randint(
            0, self.config.num_train_timesteps, (actions.shape[0],), generator=generator, device=where
        ).to(actions.device)
        noisy = self.train_scheduler.add_noise(actions, noise, t)
        images = self._images(batch)
        extra = {} if images is None else {"images": images, "generator": generator}
        return nn.functional.mse_loss(self.model(noisy, t, self._condition(batch), **extra), noise)

    # -------------------------------------------------------------- sampling
    @torch.no_grad()
    def sample_normalized(
        self, obs: dict[str, torch.Tensor], generator: torch.Generator | None = None, step_hook=None
    ) -> torch.Tensor:
        """DDIM sampling of normalised action chunks (B, horizon, action_dim). `step_hook(x_prev, x_t, t)`
        may modify each denoising step's result (manipulability guidance plugs in here).
        Cameras are encoded once per chunk, centre-cropped (the encoder in eval mode)."""
        was_training = self.model.training
        self.model.eval()
        try:
            cond = self.model.condition(self._condition(obs), self._images(obs))
        finally:
            self.model.train(was_training)
        b = cond.shape[0]
        x = torch.randn(
            (b, self.config.horizon, self.config.action_dim), generator=generator, device=cond.device
        )
        self.sample_scheduler.set_timesteps(self.config.num_inference_steps)
        for t in self.sample_scheduler.timesteps:
            eps = self.model(x, t.reshape(1).to(cond.device), cond)
            x_prev = self.sample_scheduler.step(eps, t, x).prev_sample
            x = step_hook(x_prev, x, t, eps) if step_hook is not None else x_prev
        return x

    def predict_action_chunk(
        self,
        obs: dict[str, torch.Tensor],
        generator: torch.Generator | None = None,
        episode_step: int | None = None,
    ) -> torch.Tensor:
        """Un-normalised action chunk (B, horizon, action_dim). `episode_step` (control steps since
        the episode start, of the newest observation) is unused here; guided policies need it."""
        return self.normalizers["action"].unnormalize(self.sample_normalized(obs, generator))

    # ------------------------------------------------------- closed loop
    def reset(self) -> None:
        """Forget the observation history and the queued actions (call at every episode start)."""
        self._history: deque[dict[str, np.ndarray]] = deque(maxlen=self.config.n_obs_steps)
        self._queue: deque[np.ndarray] = deque()
        self._episode_step = 0

    def observation_features(self, obs: dict[str, Any]) -> dict[str, np.ndarray]:
        """Environment observation (qpos, bme, object_state) -> the policy's per-step features."""
        return observation_features(obs, self.config.cameras)

    def select_action(self, obs: dict[str, Any], generator: torch.Generator | None = None) -> np.ndarray:
        """One action (14,) for the current observation; a new chunk is sampled every n_action_steps."""
        feats = self.observation_features(obs)
        for cam in self.config.cameras if self._history else ():
            before, now = self._history[-1][f"images/{cam}"].shape, feats[f"images/{cam}"].shape
            if before != now:
                raise ShapeError(
                    f"obs images/{cam} is {now}, but this episode's earlier frames were {before}: a "
                    "camera's frames keep one size within an episode (reset() starts another)"
                )
        self._history.append(feats)
        while len(self._history) < self.config.n_obs_steps:
            self._history.appendleft(feats)  # edge padding at the episode start, as in training
        if not self._queue:
            batch = {
                f"obs/{k}": torch.as_tensor(np.stack([h[k] for h in self._history]))[None].float()
                for k in OBS_KEYS
            }
            for cam in self.config.cameras:
                frames = np.stack([h[f"images/{cam}"] for h in self._history])
                batch[f"obs/images/{cam}"] = torch.from_numpy(frames)[None]
            chunk = self.predict_action_chunk(batch, generator, self._episode_step)[0].cpu().numpy()
            start = self.config.n_obs_steps - 1  # the window starts at the oldest observation
            self._queue.extend(chunk[start : start + self.config.n_action_steps])
        self._episode_step += 1
        return self._queue.popleft().astype(np.float64)

    # ----------------------------------------------------------- persistence
    def _metadata(self) -> dict[str, Any]:
        return {
            "type": self.policy_type,
            "config": self.config.to_dict(),
            "normalizers": {k: n.to_dict() for k, n in self.normalizers.items()},
        }

    policy_type = POLICY_TYPE

    def save_pretrained(self, folder: str | Path) -> Path:
        """config.json (config, normaliser statistics, type) + model.safetensors (weights); atomic writes."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder / WEIGHTS_FILE) as tmp:
            save_file(
                {k: v.detach().cpu().contiguous() for k, v in self.model.state_dict().items()}, str(tmp)
            )
        write_json_atomic(folder / CONFIG_FILE, self._metadata())
        return folder

    @classmethod
    def from_pretrained(cls, folder: str | Path) -> DiffusionPolicy:
        meta = read_policy_metadata(folder, expected=cls.policy_type)
        return cls._build(folder, meta)

    @classmethod
    def _build(cls, folder: str | Path, meta: dict[str, Any], **kwargs: Any) -> DiffusionPolicy:
        folder = Path(folder)
        try:
            config = DiffusionConfig.from_dict(meta["config"])
            normalizers = {k: MinMaxNormalizer.from_dict(v) for k, v in meta["normalizers"].items()}
        except (TypeError, ValueError, AttributeError) as err:
            raise FileFormatError(f"{folder / CONFIG_FILE} holds a bad policy config ({err})") from err
        try:
            policy = cls(config, normalizers, **kwargs)
        except ManidpError:
            raise
        except ValueError as err:  # e.g. normalizers missing for an observation key
            raise FileFormatError(f"{folder / CONFIG_FILE}: {err}") from err
        load_matching_weights(folder, policy.model)
        return policy


def observation_features(obs: dict[str, Any], cameras: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Environment observation (qpos, bme, object_state, images) -> per-step policy features:
    qpos (14,), bme_log (6,), object_state (k,), images/<camera> (H, W, 3) uint8."""
    feats = {
        "qpos": np.asarray(obs["qpos"], dtype=np.float64),
        "bme_log": bme_features(obs["bme"]),
        "object_state": np.asarray(obs.get("object_state", np.zeros(0)), dtype=np.float64),
    }
    for cam in cameras:
        if cam not in obs.get("images", {}):
            raise ShapeError(f"the policy needs camera {cam!r}; make the environment with cameras=({cam!r},)")
        feats[f"images/{cam}"] = np.asarray(obs["images"][cam], dtype=np.uint8)
    return feats


def load_matching_weights(folder: str | Path, module: nn.Module) -> None:
    """Load folder/model.safetensors into `module`, refusing weights of another config."""
    folder = Path(folder)
    try:
        weights = load_file(str(folder / WEIGHTS_FILE))
    except SafetensorError as err:
        raise FileFormatError(f"{folder / WEIGHTS_FILE} is not a readable safetensors file ({err})") from err
    expected = module.state_dict()
    bad = [k for k in expected if k not in weights or weights[k].shape != expected[k].shape]
    extra = [k for k in weights if k not in expected]
    if bad or extra:
        raise FileFormatError(
            f"{folder}: the weights do not match its config (e.g. {(bad or extra)[0]!r}); "
            "was model.safetensors written with another config?"
        )
    module.load_state_dict(weights)


def read_policy_metadata(folder: str | Path, expected: str | None = None) -> dict[str, Any]:
    """config.json of a policy folder, checked for the files every policy folder has."""
    folder = Path(folder)
    for name in (CONFIG_FILE, WEIGHTS_FILE):
        if not (folder / name).exists():
            raise FileFormatError(f"{folder} has no {name}; expected a folder written by save_pretrained")
    try:
        meta = json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise FileFormatError(f"{folder / CONFIG_FILE} is not valid JSON ({err})") from err
    if not isinstance(meta, dict) or "config" not in meta or "normalizers" not in meta:
        raise FileFormatError(f"{folder / CONFIG_FILE} lacks 'config' / 'normalizers'")
    if expected is not None and meta.get("type") != expected:
        raise FileFormatError(f"{folder} holds a {meta.get('type')!r} policy, expected {expected!r}")
    return meta
