"""The ACT network (Zhao et al. 2023): a conditional VAE whose decoder is a transformer
encoder-decoder, written with plain `torch.nn`.

Shapes (B batch, d = dim_model, H = chunk_size, L = latent_dim):

- CVAE encoder (training only): tokens [CLS, joint state, action 1..H] (B, 2 + H, d) with fixed
  sinusoidal positions -> transformer encoder -> the CLS output -> Linear -> (mu, log variance),
  each (B, L); z = mu + exp(logvar / 2) eps. At inference z = 0 (the prior's mean).
- Policy encoder: tokens [z, one per observation key, one per camera] (B, 1 + k + c, d) with
  learned positions -> transformer encoder -> memory.
- Policy decoder: H learned queries (zeros plus a learned position per action) attend to each
  other and to the memory -> LayerNorm -> Linear -> actions (B, H, action_dim), normalised.

Layers are post-norm (DETR / ACT: `pre_norm=False`) with ReLU feed-forward; positions are added
to queries and keys in every attention (DETR style), never to values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
from torch import nn

from manidp.policies.act.config import ACTConfig
from manidp.policies.diffusion.vision import CameraEncoder


def sinusoidal_positions(n: int, dim: int) -> torch.Tensor:
    """Fixed 1-D sinusoidal position table (n, dim): sin on even, cos on odd channels."""
    pos = torch.arange(n, dtype=torch.float64)[:, None]
    freq = torch.exp(-math.log(10000.0) * torch.arange(0, dim, 2, dtype=torch.float64) / dim)
    table = torch.zeros(n, dim, dtype=torch.float64)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq[: dim // 2])
    return table.float()


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, diag exp(logvar)) || N(0, I)) per sample: (B, L) -> (B,), summed over the latent."""
    return (-0.5 * (1.0 + logvar - mu.square() - logvar.exp())).sum(-1)


class FeedForward(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(dim, hidden), nn.ReLU(), nn.Dropout(dropout), nn.Linear(hidden, dim)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class EncoderLayer(nn.Module):
    """Post-norm self-attention + feed-forward; `pos` (1 or B, N, d) is added to queries and keys."""

    def __init__(self, dim: int, heads: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.attn = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.ff = FeedForward(dim, hidden, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.drop1, self.drop2 = nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        qk = x + pos
        x = self.norm1(x + self.drop1(self.attn(qk, qk, x, need_weights=False)[0]))
        return self.norm2(x + self.drop2(self.ff(x)))


class DecoderLayer(nn.Module):
    """Post-norm self-attention over the queries, cross-attention to the memory, feed-forward."""

    def __init__(self, dim: int, heads: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.ff = FeedForward(dim, hidden, dropout)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.drop1, self.drop2, self.drop3 = nn.Dropout(dropout), nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(
        self, x: torch.Tensor, memory: torch.Tensor, pos: torch.Tensor, memory_pos: torch.Tensor
    ) -> torch.Tensor:
        qk = x + pos
        x = self.norm1(x + self.drop1(self.self_attn(qk, qk, x, need_weights=False)[0]))
        attended = self.cross_attn(x + pos, memory + memory_pos, memory, need_weights=False)[0]
        x = self.norm2(x + self.drop2(attended))
        return self.norm3(x + self.drop3(self.ff(x)))


class Encoder(nn.Module):
    def __init__(self, layers: int, dim: int, heads: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.layers = nn.ModuleList(EncoderLayer(dim, heads, hidden, dropout) for _ in range(layers))

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = layer(x, pos)
        return x


class Decoder(nn.Module):
    def __init__(self, layers: int, dim: int, heads: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.layers = nn.ModuleList(DecoderLayer(dim, heads, hidden, dropout) for _ in range(layers))
        self.norm = nn.LayerNorm(dim)

    def forward(
        self, x: torch.Tensor, memory: torch.Tensor, pos: torch.Tensor, memory_pos: torch.Tensor
    ) -> torch.Tensor:
        for layer in self.layers:
            x = layer(x, memory, pos, memory_pos)
        return self.norm(x)


class ACTModel(nn.Module):
    """The CVAE and the policy transformer in one module (one optimiser, one DDP wrapper, one
    safetensors file). Camera encoder weights live under `camera_encoder.`."""

    def __init__(self, config: ACTConfig) -> None:
        super().__init__()
        self.config = config
        d, c = config.dim_model, config
        layer = (c.n_heads, c.dim_feedforward, c.dropout)
        if c.use_vae:
            self.vae_cls = nn.Parameter(torch.zeros(1, 1, d))
            self.vae_state_proj = nn.Linear(c.obs_dims["qpos"], d)
            self.vae_action_proj = nn.Linear(c.action_dim, d)
            self.vae_encoder = Encoder(c.n_vae_encoder_layers, d, *layer)
            self.vae_latent_proj = nn.Linear(d, 2 * c.latent_dim)
            self.register_buffer("vae_pos", sinusoidal_positions(2 + c.chunk_size, d)[None], persistent=False)
        self.latent_proj = nn.Linear(c.latent_dim, d)
        self.state_proj = nn.ModuleDict({k: nn.Linear(c.obs_dims[k], d) for k in c.state_keys})
        self.camera_encoder = (
            CameraEncoder(
                c.cameras,
                image_size=c.image_size,
                crop_fraction=c.crop_fraction,
                resize=c.image_resize,
                num_keypoints=c.vision_keypoints,
                width=c.vision_width,
                feature_dim=c.vision_feature_dim,
            )
            if c.cameras
            else None
        )
        self.camera_proj = nn.Linear(c.vision_feature_dim, d) if c.cameras else None
        self.encoder_pos = nn.Parameter(torch.zeros(1, 1 + len(c.state_keys) + len(c.cameras), d))
        self.encoder = Encoder(c.n_encoder_layers, d, *layer)
        self.decoder_pos = nn.Parameter(torch.zeros(1, c.chunk_size, d))
        self.decoder = Decoder(c.n_decoder_layers, d, *layer)
        self.action_head = nn.Linear(d, c.action_dim)
        for module in (self.encoder, self.decoder, *([self.vae_encoder] if c.use_vae else [])):
            for p in module.parameters():
                if p.dim() > 1:
                    nn.init.xavier_uniform_(p)
        for p in (self.encoder_pos, self.decoder_pos, *([self.vae_cls] if c.use_vae else [])):
            nn.init.normal_(p, std=0.02)

    def posterior(self, qpos: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, logvar), each (B, latent_dim), of the style variable given the normalised joint state
        (B, qpos_dim) and the normalised action chunk (B, H, action_dim)."""
        b = qpos.shape[0]
        tokens = torch.cat(
            [
                self.vae_cls.expand(b, -1, -1),
                self.vae_state_proj(qpos)[:, None],
                self.vae_action_proj(actions),
            ],
            dim=1,
        )
        out = self.vae_encoder(tokens, self.vae_pos)[:, 0]
        mu, logvar = self.vae_latent_proj(out).chunk(2, dim=-1)
        return mu, logvar

    def forward(
        self,
        state: Mapping[str, torch.Tensor],
        images: Mapping[str, torch.Tensor] | None = None,
        actions: torch.Tensor | None = None,
        eps: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """Normalised actions (B, H, action_dim) and the posterior (mu, logvar) (None at inference).

        state: key -> (B, dim) normalised observation features; images: camera -> (B, H, W, 3)
        uint8 (with cameras); actions: the normalised target chunk (training: z from the
        posterior with noise `eps` (B, latent_dim); without actions z = 0).
        """
        c = self.config
        qpos = state["qpos"]
        b = qpos.shape[0]
        mu = logvar = None
        if actions is not None and c.use_vae:
            mu, logvar = self.posterior(qpos, actions)
            noise = eps if eps is not None else torch.randn_like(mu)
            z = mu + (0.5 * logvar).exp() * noise
        else:
            z = qpos.new_zeros(b, c.latent_dim)
        tokens = [self.latent_proj(z)[:, None]] + [
            self.state_proj[k](state[k])[:, None] for k in c.state_keys
        ]
        if self.camera_encoder is not None:
            if images is None:
                raise ValueError(f"this policy needs camera images {list(c.cameras)}")
            feats = self.camera_encoder(images, generator).reshape(b, len(c.cameras), c.vision_feature_dim)
            tokens.append(self.camera_proj(feats))
        memory = self.encoder(torch.cat(tokens, dim=1), self.encoder_pos)
        queries = torch.zeros(b, c.chunk_size, c.dim_model, dtype=memory.dtype, device=memory.device)
        out = self.decoder(queries, memory, self.decoder_pos, self.encoder_pos)
        return self.action_head(out), mu, logvar
