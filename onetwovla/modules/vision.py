"""Image encoders turning one camera image into backbone tokens (paper Sec. 3.1).

* :class:`SmallCNN` - the CPU default: stride-2 conv blocks, pooled to a ``grid x grid`` token map.
  With ``film=True`` every block is modulated by FiLM (per-channel scale and shift) computed from a
  pooled embedding of the prefix text, so the instruction steers the visual features.
* :class:`SiglipVisionTower` - a SigLIP-style ViT (so400m/14 in pi0), parameter names as in
  Hugging Face ``SiglipVisionModel`` (``embeddings.patch_embedding``, ``encoder.layers.N.self_attn``...).

Both take float images in [-1, 1], (N, 3, S, S), and return (N, T, D_enc) features; the model's
``vision_projector`` maps them to the backbone width (pi0's ``multi_modal_projector``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from onetwovla.modules.config import VisionConfig


def _groups(channels: int) -> int:
    for g in (8, 4, 2, 1):
        if channels % g == 0:
            return g
    return 1


class SmallCNN(nn.Module):
    """Conv encoder, optionally FiLM-conditioned on a text embedding ``cond`` (N, cond_dim)."""

    def __init__(self, cfg: VisionConfig, cond_dim: int) -> None:
        super().__init__()
        self.film = cfg.film
        chans = (3, *cfg.cnn_channels)
        self.convs = nn.ModuleList(
            nn.Conv2d(chans[i], chans[i + 1], 3, stride=2, padding=1) for i in range(len(cfg.cnn_channels))
        )
        self.norms = nn.ModuleList(nn.GroupNorm(_groups(c), c) for c in cfg.cnn_channels)
        if cfg.film:
            self.film_proj = nn.ModuleList(nn.Linear(cond_dim, 2 * c) for c in cfg.cnn_channels)
            for lin in self.film_proj:  # identity modulation at initialisation
                nn.init.zeros_(lin.weight)
                nn.init.zeros_(lin.bias)
        self.pool = nn.AdaptiveAvgPool2d(cfg.grid)
        self.pos_embed = nn.Parameter(torch.zeros(cfg.grid * cfg.grid, cfg.cnn_channels[-1]))
        nn.init.normal_(self.pos_embed, std=0.02)
        self.out_dim = cfg.cnn_channels[-1]

    def forward(self, images: Tensor, cond: Tensor | None = None) -> Tensor:
        """(N, 3, S, S) in [-1, 1] -> (N, grid*grid, C)"""
        if self.film and cond is None:
            raise ValueError("SmallCNN with film=True needs the text conditioning embedding")
        x = images
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms)):
            x = norm(conv(x))
            if self.film:
                gamma, beta = self.film_proj[i](cond).chunk(2, dim=-1)  # (N, C) each
                x = x * (1.0 + gamma[:, :, None, None]) + beta[:, :, None, None]
            x = F.silu(x)
        x = self.pool(x).flatten(2).transpose(1, 2)  # (N, grid*grid, C)
        return x + self.pos_embed


class SiglipAttention(nn.Module):
    def __init__(self, width: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.q_proj = nn.Linear(width, width)
        self.k_proj = nn.Linear(width, width)
        self.v_proj = nn.Linear(width, width)
        self.out_proj = nn.Linear(width, width)

    def forward(self, x: Tensor) -> Tensor:
        N, L, W = x.shape
        h = self.num_heads

        def split(t: Tensor) -> Tensor:
            return t.view(N, L, h, W // h).transpose(1, 2)

        att = F.scaled_dot_product_attention(
            split(self.q_proj(x)), split(self.k_proj(x)), split(self.v_proj(x))
        )
        return self.out_proj(att.transpose(1, 2).reshape(N, L, W))


class SiglipMLP(nn.Module):
    def __init__(self, width: int, mlp_dim: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(width, mlp_dim)
        self.fc2 = nn.Linear(mlp_dim, width)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc2(F.gelu(self.fc1(x), approximate="tanh"))


class SiglipEncoderLayer(nn.Module):
    def __init__(self, cfg: VisionConfig) -> None:
        super().__init__()
        self.layer_norm1 = nn.LayerNorm(cfg.width, eps=1e-6)
        self.self_attn = SiglipAttention(cfg.width, cfg.num_heads)
        self.layer_norm2 = nn.LayerNorm(cfg.width, eps=1e-6)
        self.mlp = SiglipMLP(cfg.width, cfg.mlp_dim)

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.self_attn(self.layer_norm1(x))
        return x + self.mlp(self.layer_norm2(x))


class SiglipEmbeddings(nn.Module):
    def __init__(self, cfg: VisionConfig, image_size: int) -> None:
        super().__init__()
        self.patch_embedding = nn.Conv2d(3, cfg.width, cfg.patch_size, stride=cfg.patch_size)
        self.num_patches = (image_size // cfg.patch_size) ** 2
        self.position_embedding = nn.Embedding(self.num_patches, cfg.width)

    def forward(self, images: Tensor) -> Tensor:
        x = self.patch_embedding(images).flatten(2).transpose(1, 2)  # (N, P, W)
        return x + self.position_embedding.weight


class SiglipEncoder(nn.Module):
    def __init__(self, cfg: VisionConfig) -> None:
        super().__init__()
        self.layers = nn.ModuleList(SiglipEncoderLayer(cfg) for _ in range(cfg.depth))

    def forward(self, x: Tensor) -> Tensor:
        for layer in self.layers:
            x = layer(x)
        return x


class SiglipVisionTower(nn.Module):
    """SigLIP ViT without the pooling head (pi0 uses every patch token)."""

    def __init__(self, cfg: VisionConfig, image_size: int) -> None:
        super().__init__()
        self.embeddings = SiglipEmbeddings(cfg, image_size)
        self.encoder = SiglipEncoder(cfg)
        self.post_layernorm = nn.LayerNorm(cfg.width, eps=1e-6)
        self.out_dim = cfg.width

    def forward(self, images: Tensor, cond: Tensor | None = None) -> Tensor:
        """(N, 3, S, S) in [-1, 1] -> (N, (S/patch)^2, width); ``cond`` is ignored."""
        return self.post_layernorm(self.encoder(self.embeddings(images)))


def build_vision_encoder(cfg: VisionConfig, image_size: int, cond_dim: int) -> nn.Module:
    if cfg.kind == "cnn":
        return SmallCNN(cfg, cond_dim)
    return SiglipVisionTower(cfg, image_size)
