"""ACT (Zhao et al. 2023): action chunks from a CVAE transformer, L1 + KL training, temporal
ensembling in closed loop; normalisation inside the policy.

Observations are the state features the diffusion policy sees (qpos (14), the BME's log as a
Mandel vector (6), the task's object state), min/max-normalised to [-1, 1], of the current step
only (ACT has no observation history); batches use the keys of `manidp.data.EpisodeWindows` with
`n_obs_steps = 1`: obs/<key> (B, 1, dim), action (B, chunk_size, 14).

Closed loop: with temporal ensembling (default) a chunk is predicted at every step and the action
executed at step t is the weighted mean of every stored chunk's prediction for t, with weights
exp(-coeff i), i = 0 the oldest prediction (the ACT paper); without, the first n_action_steps of
each chunk are executed in turn.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file
from torch import nn

from manidp.data.dataset import OBS_KEYS
from manidp.data.normalizer import MinMaxNormalizer
from manidp.errors import FileFormatError, ShapeError
from manidp.policies.act.config import ACTConfig
from manidp.policies.act.model import ACTModel, kl_divergence
from manidp.policies.diffusion.policy import (
    CONFIG_FILE,
    WEIGHTS_FILE,
    DiffusionPolicy,
    load_matching_weights,
    observation_features,
    read_policy_metadata,
)
from manidp.utils.io import atomic_path, write_json_atomic

POLICY_TYPE = "manidp.act"


class TemporalEnsembler:
    """Online temporal ensembling of action chunks (H, D) predicted one control step apart."""

    def __init__(self, chunk_size: int, coeff: float) -> None:
        self.chunk_size = chunk_size
        self.weights = np.exp(-coeff * np.arange(chunk_size))  # index 0: the oldest prediction
        self.reset()

    def reset(self) -> None:
        self._chunks: deque[np.ndarray] = deque(maxlen=self.chunk_size)

    def update(self, chunk: np.ndarray) -> np.ndarray:
        """Store the chunk predicted now and return the action (D,) to execute now."""
        if chunk.ndim != 2 or chunk.shape[0] != self.chunk_size:
            raise ShapeError(f"expected a chunk ({self.chunk_size}, D), got {chunk.shape}")
        self._chunks.append(chunk)
        n = len(self._chunks)
        # the j-th stored chunk (0 = oldest) was predicted n - 1 - j steps ago
        preds = np.stack([c[n - 1 - j] for j, c in enumerate(self._chunks)])
        w = self.weights[:n]
        return (w[:, None] * preds).sum(0) / w.sum()


class ACTPolicy(nn.Module):
    """The common policy API (reset, select_action, predict_action_chunk, compute_loss,
    save_pretrained / from_pretrained)."""

    policy_type = POLICY_TYPE
    name = "act"

    def __init__(self, config: ACTConfig, normalizers: dict[str, MinMaxNormalizer]) -> None:
        super().__init__()
        missing = {"action", *config.state_keys} - set(normalizers)
        if missing:
            raise ValueError(f"normalizers missing for {sorted(missing)}")
        self.config, self.normalizers = config, normalizers
        self.model = ACTModel(config)
        self.profile = None  # the task's BME profile, when known (for metrics)
        self.reset()

    fit_normalizers = staticmethod(DiffusionPolicy.fit_normalizers)

    # ------------------------------------------------------------------ data
    def _state(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Normalised features of the current observation: key -> (B, dim)."""
        out = {}
        for key in self.config.state_keys:
            dim = self.config.obs_dims[key]
            x = obs[f"obs/{key}"]
            if x.ndim != 3 or x.shape[-1] != dim or x.shape[-2] != 1:
                raise ShapeError(f"obs/{key} must be (B, 1, {dim}), got {tuple(x.shape)}")
            out[key] = self.normalizers[key].normalize(x[:, 0].float())
        return out

    def _images(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor] | None:
        if not self.config.cameras:
            return None
        missing = [c for c in self.config.cameras if f"obs/images/{c}" not in obs]
        if missing:
            raise ShapeError(
                f"the observation lacks obs/images/{missing[0]} (cameras {list(self.config.cameras)})"
            )
        return {c: obs[f"obs/images/{c}"][:, 0] for c in self.config.cameras}

    # -------------------------------------------------------------- training
    def loss_terms(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """l1 (mean absolute error of the normalised chunk), kl (per-sample KL to N(0, I), batch
        mean) and loss = l1 + kl_weight kl. With a generator, the posterior noise, the dropout
        masks and the camera crops all come from it (the same generator state, the same loss)."""
        actions = self.normalizers["action"].normalize(batch["action"].float())
        if actions.ndim != 3 or actions.shape[1:] != (self.config.chunk_size, self.config.action_dim):
            raise ShapeError(
                f"action must be (B, {self.config.chunk_size}, {self.config.action_dim}), "
                f"got {tuple(batch['action'].shape)}"
            )
        state, images = self._state(batch), self._images(batch)
        where = generator.device if generator is not None else actions.device
        shape = (actions.shape[0], self.config.latent_dim)
        eps = torch.randn(shape, generator=generator, device=where).to(actions.device)
        if generator is None:
            pred, mu, logvar = self.model(state, images, actions, eps)
        else:
            seed = int(torch.randint(0, 2**62, (1,), generator=generator, device=where))
            devices = [actions.device] if actions.device.type == "cuda" else []
            with torch.random.fork_rng(devices=devices):
                torch.manual_seed(seed)  # dropout masks
                pred, mu, logvar = self.model(state, images, actions, eps, generator)
        l1 = (pred - actions).abs().mean()
        kl = kl_divergence(mu, logvar).mean() if mu is not None else l1.new_zeros(())
        return {"loss": l1 + self.config.kl_weight * kl, "l1": l1, "kl": kl}

    def compute_loss(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """L1 reconstruction + kl_weight * KL (the ACT loss), a scalar."""
        return self.loss_terms(batch, generator)["loss"]

    # -------------------------------------------------------------- inference
    @torch.no_grad()
    def predict_action_chunk(
        self,
        obs: dict[str, torch.Tensor],
        generator: torch.Generator | None = None,
        episode_step: int | None = None,
    ) -> torch.Tensor:
        """Un-normalised action chunk (B, chunk_size, action_dim) with z = 0 (deterministic; the
        generator and episode_step are unused, kept for the common API)."""
        was_training = self.model.training
        self.model.eval()
        try:
            pred, _, _ = self.model(self._state(obs), self._images(obs))
        finally:
            self.model.train(was_training)
        return self.normalizers["action"].unnormalize(pred)

    # ------------------------------------------------------- closed loop
    def reset(self) -> None:
        """Forget queued actions and past chunks (call at every episode start)."""
        self._queue: deque[np.ndarray] = deque()
        self._ensembler = TemporalEnsembler(self.config.chunk_size, self.config.temporal_ensemble_coeff)
        self._episode_step = 0

    def observation_features(self, obs: dict[str, Any]) -> dict[str, np.ndarray]:
        return observation_features(obs, self.config.cameras)

    def select_action(self, obs: dict[str, Any], generator: torch.Generator | None = None) -> np.ndarray:
        """One action (14,) for the current observation."""
        if self.config.temporal_ensemble or not self._queue:
            feats = self.observation_features(obs)
            batch = {f"obs/{k}": torch.as_tensor(feats[k], dtype=torch.float32)[None, None] for k in OBS_KEYS}
            for cam in self.config.cameras:
                batch[f"obs/images/{cam}"] = torch.from_numpy(feats[f"images/{cam}"])[None, None]
            chunk = self.predict_action_chunk(batch, generator, self._episode_step)[0].cpu().numpy()
            if self.config.temporal_ensemble:
                self._episode_step += 1
                return self._ensembler.update(chunk).astype(np.float64)
            self._queue.extend(chunk[: self.config.n_action_steps])
        self._episode_step += 1
        return self._queue.popleft().astype(np.float64)

    # ----------------------------------------------------------- persistence
    def save_pretrained(self, folder: str | Path) -> Path:
        """config.json (type, config, normaliser statistics) + model.safetensors; atomic writes."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder / WEIGHTS_FILE) as tmp:
            save_file(
                {k: v.detach().cpu().contiguous() for k, v in self.model.state_dict().items()}, str(tmp)
            )
        meta = {
            "type": self.policy_type,
            "config": self.config.to_dict(),
            "normalizers": {k: n.to_dict() for k, n in self.normalizers.items()},
        }
        write_json_atomic(folder / CONFIG_FILE, meta)
        return folder

    @classmethod
    def from_pretrained(cls, folder: str | Path) -> ACTPolicy:
        """The policy saved in `folder`; a folder of another policy type, or whose weights do not
        match its config, is refused with a FileFormatError."""
        meta = read_policy_metadata(folder, expected=cls.policy_type)
        try:
            config = ACTConfig.from_dict(meta["config"])
        except (TypeError, ValueError) as err:
            raise FileFormatError(f"{folder / CONFIG_FILE}: not an ACT config ({err})") from err
        policy = cls(config, {k: MinMaxNormalizer.from_dict(v) for k, v in meta["normalizers"].items()})
        load_matching_weights(folder, policy.model)
        return policy
