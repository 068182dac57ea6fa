"""Gemma-style transformers and pi0's mixture attention (paper Sec. 3.1, "Model Instantiation").

Two experts share every attention layer: the vision-language backbone (observation tokens, prefix
text, decision + reasoning text) and the action expert (proprio + noisy action tokens). Per layer
each expert normalises its own tokens and computes its own queries, keys and values; the three
are concatenated along the sequence and attend jointly under one boolean 2-D mask; the result is
split back and each expert applies its own output projection and MLP (pi0, openpi
``gemma_pytorch``). Parameter names follow Hugging Face Gemma (``layers.N.self_attn.q_proj``,
``mlp.gate_proj``, ``input_layernorm``...) as LeRobot's and openpi's PyTorch pi0 do.

Masks are ``True`` where a query may attend to a key. Every query row also sees its own key so
padding rows never produce NaNs (their outputs are ignored).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from onetwovla.modules.cache import KVStore
from onetwovla.modules.config import GemmaConfig

ROPE_THETA = 10_000.0


class RMSNorm(nn.Module):
    """Gemma RMSNorm: ``x / rms(x) * (1 + weight)`` with ``weight`` initialised to zero."""

    def __init__(self, dim: int, eps: float = 1e-6) -> None:
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.zeros(dim))

    def forward(self, x: Tensor) -> Tensor:
        xf = x.float()
        xf = xf * torch.rsqrt(xf.pow(2).mean(-1, keepdim=True) + self.eps)
        return (xf * (1.0 + self.weight.float())).type_as(x)


class GemmaMLP(nn.Module):
    """Gated GELU (tanh) MLP: ``down(gelu(gate(x)) * up(x))``."""

    def __init__(self, width: int, mlp_dim: int) -> None:
        super().__init__()
        self.gate_proj = nn.Linear(width, mlp_dim, bias=False)
        self.up_proj = nn.Linear(width, mlp_dim, bias=False)
        self.down_proj = nn.Linear(mlp_dim, width, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        return self.down_proj(F.gelu(self.gate_proj(x), approximate="tanh") * self.up_proj(x))


class GemmaAttention(nn.Module):
    """Projections of one expert's attention; the attention itself is in :func:`mixture_forward`."""

    def __init__(self, cfg: GemmaConfig) -> None:
        super().__init__()
        self.num_heads, self.num_kv_heads, self.head_dim = cfg.num_heads, cfg.num_kv_heads, cfg.head_dim
        self.q_proj = nn.Linear(cfg.width, cfg.num_heads * cfg.head_dim, bias=False)
        self.k_proj = nn.Linear(cfg.width, cfg.num_kv_heads * cfg.head_dim, bias=False)
        self.v_proj = nn.Linear(cfg.width, cfg.num_kv_heads * cfg.head_dim, bias=False)
        self.o_proj = nn.Linear(cfg.num_heads * cfg.head_dim, cfg.width, bias=False)


class GemmaDecoderLayer(nn.Module):
    def __init__(self, cfg: GemmaConfig) -> None:
        super().__init__()
        self.input_layernorm = RMSNorm(cfg.width)
        self.self_attn = GemmaAttention(cfg)
        self.post_attention_layernorm = RMSNorm(cfg.width)
        self.mlp = GemmaMLP(cfg.width, cfg.mlp_dim)


class GemmaModel(nn.Module):
    """A Gemma decoder stack; ``vocab_size=None`` builds one without token embeddings (action expert)."""

    def __init__(self, cfg: GemmaConfig, vocab_size: int | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.embed_tokens = nn.Embedding(vocab_size, cfg.width) if vocab_size else None
        self.layers = nn.ModuleList(GemmaDecoderLayer(cfg) for _ in range(cfg.depth))
        self.norm = RMSNorm(cfg.width)

    def embed(self, tokens: Tensor) -> Tensor:
        """Token embeddings scaled by ``sqrt(width)`` (Gemma).  (B, L) -> (B, L, W)"""
        if self.embed_tokens is None:
            raise RuntimeError("this GemmaModel has no token embeddings")
        emb = self.embed_tokens(tokens)
        return emb * math.sqrt(emb.shape[-1])


def rope_cos_sin(positions: Tensor, head_dim: int) -> tuple[Tensor, Tensor]:
    """Rotary tables for integer positions.  (B, L) -> cos, sin (B, 1, L, head_dim), float32."""
    inv_freq = 1.0 / (
        ROPE_THETA ** (torch.arange(0, head_dim, 2, device=positions.device, dtype=torch.float32) / head_dim)
    )
    freqs = positions.float()[..., None] * inv_freq  # (B, L, hd/2)
    emb = torch.cat([freqs, freqs], dim=-1)[:, None]  # (B, 1, L, hd)
    return emb.cos(), emb.sin()


def apply_rope(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate ``x`` (B, heads, L, hd) by the tables (half-split convention of HF Gemma)."""
    half = x.shape[-1] // 2
    rotated = torch.cat([-x[..., half:], x[..., :half]], dim=-1)
    return (x.float() * cos + rotated.float() * sin).type_as(x)


def mixture_forward(
    experts: Sequence[GemmaModel],
    hiddens: Sequence[Tensor | None],
    positions: Sequence[Tensor | None],
    mask: Tensor,
    kv: KVStore | None = None,
    last_rows: Sequence[Tensor | None] | None = None,
) -> list[Tensor | None]:
    """Run all layers of several experts attending jointly (pi0's mixture of transformers).

    Args:
        experts: the experts, e.g. ``(backbone, action_expert)``; all share depth, heads and head_dim.
        hiddens: per expert its input tokens (B, L_e, W_e), or ``None`` when it has no tokens here.
        positions: per expert its rotary positions (B, L_e) (``None`` where ``hiddens`` is ``None``).
        mask: (B, L_q, L_k) bool, ``L_q = sum L_e`` in expert order and ``L_k = L_past + L_q``: keys
            are the ``kv`` store's past keys (if any) followed by this call's tokens.
        kv: a key/value store: it supplies past keys per layer and may record this call's keys.
        last_rows: per expert ``None`` or (B, K_e) indices of the only rows whose output is read.
            The last layer still computes keys and values of every token (others attend to them)
            but queries, output projection and MLP only for those rows: a training forward reads
            the backbone at [EOP] and the suffix only, so this skips dead work on the prefix.

    Returns:
        Per expert its final-normed output (B, L_e, W_e) (or (B, K_e, W_e) for the rows kept by
        ``last_rows``), ``None`` where its input was ``None``.
    """
    active = [i for i, h in enumerate(hiddens) if h is not None]
    if not active:
        raise ValueError("mixture_forward needs tokens for at least one expert")
    hs = {i: hiddens[i] for i in active}
    lengths = [hs[i].shape[1] for i in active]
    ref = experts[active[0]].cfg
    B, H, KV, hd = hs[active[0]].shape[0], ref.num_heads, ref.num_kv_heads, ref.head_dim
    tables = {i: rope_cos_sin(positions[i], hd) for i in active}
    attn_mask = mask[:, None]  # (B, 1, L_q, L_k)
    keep = {i: last_rows[i] for i in active if last_rows is not None and last_rows[i] is not None}
    for layer_idx in range(ref.depth):
        final = bool(keep) and layer_idx == ref.depth - 1
        qs, ks, vs = [], [], []
        for i in active:
            layer = experts[i].layers[layer_idx]
            x = layer.input_layernorm(hs[i])
            L = x.shape[1]
            cos, sin = tables[i]
            k = layer.self_attn.k_proj(x).view(B, L, KV, hd).transpose(1, 2)  # (B, KV, L, hd)
            v = layer.self_attn.v_proj(x).view(B, L, KV, hd).transpose(1, 2)
            ks.append(apply_rope(k, cos, sin))
            vs.append(v)
            if final and i in keep:  # queries of the kept rows only
                rows = keep[i]  # (B, K)
                x = x.gather(1, rows[..., None].expand(-1, -1, x.shape[-1]))  # (B, K, W)
                idx = rows[:, None, :, None].expand(-1, 1, -1, hd)
                cos, sin = cos.gather(2, idx), sin.gather(2, idx)  # (B, 1, K, hd)
                hs[i] = hs[i].gather(1, rows[..., None].expand(-1, -1, hs[i].shape[-1]))
                L = x.shape[1]
            q = layer.self_attn.q_proj(x).view(B, L, H, hd).transpose(1, 2)  # (B, H, L, hd)
            qs.append(apply_rope(q, cos, sin))
        if final:  # mask rows of the kept queries, in expert order
            rows, start = [], 0
            for i, L in zip(active, lengths):
                r = keep[i] if i in keep else torch.arange(L, device=mask.device)[None].expand(B, -1)
                rows.append(start + r)
                start += L
            rows_t = torch.cat(rows, dim=1)  # (B, L_q')
            attn_mask = mask.gather(1, rows_t[..., None].expand(-1, -1, mask.shape[-1]))[:, None]
            lengths = [hs[i].shape[1] for i in active]
        q = torch.cat(qs, dim=2) if len(qs) > 1 else qs[0]
        k = torch.cat(ks, dim=2) if len(ks) > 1 else ks[0]
        v = torch.cat(vs, dim=2) if len(vs) > 1 else vs[0]
        if kv is not None:
            k, v = kv.update(layer_idx, k, v)  # past keys + this call's keys
        if KV != H:
            k = k.repeat_interleave(H // KV, dim=1)  # (B, H, L_k, hd)
            v = v.repeat_interleave(H // KV, dim=1)
        att = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask)  # (B, H, L_q, hd)
        att = att.transpose(1, 2).reshape(B, -1, H * hd)  # (B, L_q, H*hd)
        start = 0
        for i, L in zip(active, lengths):
            layer = experts[i].layers[layer_idx]
            h = hs[i] + layer.self_attn.o_proj(att[:, start : start + L])
            hs[i] = h + layer.mlp(layer.post_attention_layernorm(h))
            start += L
    return [experts[i].norm(hs[i]) if i in hs else None for i in range(len(hiddens))]
