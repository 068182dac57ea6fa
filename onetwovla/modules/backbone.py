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

Inference runs the same layers on :class:`FusedGemma` weights (:meth:`GemmaModel.fused`): one
matrix per layer for queries, keys, values and their rotate-half partners (the rotary embedding
becomes two products and a sum), one for the MLP's gate and up projections, and attention as two
batched matmuls under an additive float mask (:func:`attention_bias`) without repeating the
key/value heads. At these small widths each kernel launch costs more than its arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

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

    def project(self, x: Tensor, cos: Tensor, sin: Tensor, rows: Tensor | None = None) -> tuple[Tensor, ...]:
        """Normed tokens (B, L, W) -> rotated queries (B, H, L', hd), rotated keys and values
        (B, KV, L, hd); queries only of ``rows`` (B, K) when given (L' = K)."""
        a = self.self_attn
        B, L, _ = x.shape
        k = a.k_proj(x).view(B, L, a.num_kv_heads, a.head_dim).transpose(1, 2)
        v = a.v_proj(x).view(B, L, a.num_kv_heads, a.head_dim).transpose(1, 2)
        k = apply_rope(k, cos, sin)
        if rows is not None:
            x = x.gather(1, rows[..., None].expand(-1, -1, x.shape[-1]))  # (B, K, W)
            idx = rows[:, None, :, None].expand(-1, 1, -1, a.head_dim)
            cos, sin = cos.gather(2, idx), sin.gather(2, idx)  # (B, 1, K, hd)
            L = x.shape[1]
        q = a.q_proj(x).view(B, L, a.num_heads, a.head_dim).transpose(1, 2)
        return apply_rope(q, cos, sin), k, v

    def finish(self, h: Tensor, att: Tensor) -> Tensor:
        """Residual stream (B, L, W) and attention output (B, L, H*hd) -> the layer's output."""
        h = h + self.self_attn.o_proj(att)
        return h + self.mlp(self.post_attention_layernorm(h))


def _unit_rms(x: Tensor, eps: float) -> Tensor:
    """``x / rms(x)``: :class:`RMSNorm` without its weight (folded into the next matmul)."""
    return x * x.square().mean(-1, keepdim=True).add_(eps).rsqrt_()


@dataclass(frozen=True)
class FusedLayer:
    """Inference weights of one :class:`GemmaDecoderLayer`, fused from its parameters at build time.

    Weights are stored transposed (in, out). ``qkv`` holds the columns of ``q_proj``, ``k_proj``,
    their rotate-half partners (``rotate_half`` of a projection is the projection by sign-permuted
    rows) and ``v_proj``; ``gate_up`` those of ``gate_proj`` and ``up_proj``. Each RMSNorm's
    ``1 + weight`` is folded into the rows of the matmul that follows it. Same interface as the
    module for :func:`mixture_forward`.
    """

    num_heads: int
    num_kv_heads: int
    head_dim: int
    eps: float
    qkv: Tensor
    o_proj: Tensor
    gate_up: Tensor
    down_proj: Tensor

    @classmethod
    def build(cls, layer: GemmaDecoderLayer) -> FusedLayer:
        a = layer.self_attn
        hd, half = a.head_dim, a.head_dim // 2

        def rotated(w: Tensor) -> Tensor:  # rows of rotate_half(x @ w.T), per head
            w = w.view(-1, hd, w.shape[-1])
            return torch.cat([-w[:, half:], w[:, :half]], dim=1).flatten(0, 1)

        q, k = a.q_proj.weight, a.k_proj.weight
        qkv = torch.cat([q, k, rotated(q), rotated(k), a.v_proj.weight]) * (
            1.0 + layer.input_layernorm.weight
        )
        gate_up = torch.cat([layer.mlp.gate_proj.weight, layer.mlp.up_proj.weight])
        return cls(
            num_heads=a.num_heads,
            num_kv_heads=a.num_kv_heads,
            head_dim=hd,
            eps=layer.input_layernorm.eps,
            qkv=qkv.t().contiguous(),
            o_proj=a.o_proj.weight.t().contiguous(),
            gate_up=(gate_up * (1.0 + layer.post_attention_layernorm.weight)).t().contiguous(),
            down_proj=layer.mlp.down_proj.weight.t().contiguous(),
        )

    def input_layernorm(self, x: Tensor) -> Tensor:
        return _unit_rms(x, self.eps)

    def project(self, x: Tensor, cos: Tensor, sin: Tensor, rows: Tensor | None = None) -> tuple[Tensor, ...]:
        """As :meth:`GemmaDecoderLayer.project`, with one matmul and the rotation as ``x cos + x' sin``."""
        B, L, _ = x.shape
        H, KV, hd = self.num_heads, self.num_kv_heads, self.head_dim
        n = H + KV
        proj = (x @ self.qkv).view(B, L, 2 * n + KV, hd).transpose(1, 2)  # (B, heads, L, hd)
        qk = torch.addcmul(proj[:, :n] * cos, proj[:, n : 2 * n], sin)  # (B, H + KV, L, hd)
        q = qk[:, :H]
        if rows is not None:
            q = q.gather(2, rows[:, None, :, None].expand(-1, H, -1, hd))
        return q, qk[:, H:], proj[:, 2 * n :]

    def finish(self, h: Tensor, att: Tensor) -> Tensor:
        h = h + att @ self.o_proj
        gate, up = (_unit_rms(h, self.eps) @ self.gate_up).chunk(2, -1)
        return h + (F.gelu(gate, approximate="tanh") * up) @ self.down_proj


@dataclass(frozen=True)
class FusedGemma:
    """Inference weights of a :class:`GemmaModel`: a snapshot of its parameters (no autograd),
    which :meth:`GemmaModel.fused` rebuilds when they change."""

    cfg: GemmaConfig
    layers: tuple[FusedLayer, ...]
    final_norm: Tensor
    eps: float

    def norm(self, x: Tensor) -> Tensor:
        return F.rms_norm(x, self.final_norm.shape, self.final_norm, self.eps)


class GemmaModel(nn.Module):
    """A Gemma decoder stack; ``vocab_size=None`` builds one without token embeddings (action expert)."""

    def __init__(self, cfg: GemmaConfig, vocab_size: int | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.embed_tokens = nn.Embedding(vocab_size, cfg.width) if vocab_size else None
        self.layers = nn.ModuleList(GemmaDecoderLayer(cfg) for _ in range(cfg.depth))
        self.norm = RMSNorm(cfg.width)
        self._fused: tuple[tuple, FusedGemma] | None = None  # (parameter key, weights) of ``fused``

    def embed(self, tokens: Tensor) -> Tensor:
        """Token embeddings scaled by ``sqrt(width)`` (Gemma).  (B, L) -> (B, L, W)"""
        if self.embed_tokens is None:
            raise RuntimeError("this GemmaModel has no token embeddings")
        emb = self.embed_tokens(tokens)
        return emb * math.sqrt(emb.shape[-1])

    def fused(self) -> FusedGemma:
        """Fused inference weights of the current parameters (see :class:`FusedLayer`).

        Kept until a parameter changes: the key is every parameter's storage and version counter,
        which in-place updates (optimizer steps, ``load_state_dict``, ``copy_``) and moves bump.
        """
        key = tuple((p.data_ptr(), p._version) for p in self.parameters())
        if self._fused is None or self._fused[0] != key:
            with torch.no_grad():
                layers = tuple(FusedLayer.build(layer) for layer in self.layers)
                self._fused = key, FusedGemma(self.cfg, layers, 1.0 + self.norm.weight, self.norm.eps)
        return self._fused[1]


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


RopeTables = tuple[Tensor, Tensor]
"""``rope_cos_sin``'s (cos, sin), each (B, 1, L, hd)."""


def attention_bias(mask: Tensor) -> Tensor:
    """Additive float form of a boolean attention mask: 0 where allowed, ``-inf`` elsewhere."""
    return torch.zeros(mask.shape, device=mask.device).masked_fill_(~mask, float("-inf"))


def _grouped_attention(q: Tensor, k: Tensor, v: Tensor, bias: Tensor) -> Tensor:
    """Softmax attention of q (B, H, L_q, hd) on k, v (B, KV, L_k, hd), query head ``h`` reading
    key/value head ``h // (H / KV)`` (no repeated heads), under bias (B * KV, G * L_q, L_k) from
    :func:`_group_bias`.  -> (B, H, L_q, hd)"""
    B, H, Lq, hd = q.shape
    KV = k.shape[1]
    q = q.reshape(B * KV, H // KV * Lq, hd)
    scores = torch.baddbmm(bias, q, k.reshape(B * KV, -1, hd).transpose(1, 2), alpha=hd**-0.5)
    return torch.bmm(scores.softmax(-1), v.reshape(B * KV, -1, hd)).view(B, H, Lq, hd)


def _group_bias(bias: Tensor, kv_heads: int, group: int) -> Tensor:
    """(B, L_q, L_k) additive mask -> (B * KV, G * L_q, L_k), the layout of :func:`_grouped_attention`."""
    B, Lq, Lk = bias.shape
    return bias[:, None, None].expand(B, kv_heads, group, Lq, Lk).reshape(B * kv_heads, group * Lq, Lk)


def mixture_forward(
    experts: Sequence[GemmaModel | FusedGemma],
    hiddens: Sequence[Tensor | None],
    positions: Sequence[Tensor | RopeTables | None],
    mask: Tensor,
    kv: KVStore | None = None,
    last_rows: Sequence[Tensor | None] | None = None,
) -> list[Tensor | None]:
    """Run all layers of several experts attending jointly (pi0's mixture of transformers).

    Args:
        experts: the experts, e.g. ``(backbone, action_expert)``; all share depth, heads and head_dim.
            Either all modules (training) or all :class:`FusedGemma` (inference, no autograd).
        hiddens: per expert its input tokens (B, L_e, W_e), or ``None`` when it has no tokens here.
        positions: per expert its rotary positions (B, L_e) or their :func:`rope_cos_sin` tables
            (computed once for repeated calls at the same positions); ``None`` where ``hiddens`` is.
        mask: (B, L_q, L_k), ``L_q = sum L_e`` in expert order and ``L_k = L_past + L_q``: keys are
            the ``kv`` store's past keys (if any) followed by this call's tokens. Boolean (module
            experts: fused attention kernel) or the additive float :func:`attention_bias` (fused
            experts: two matmuls, faster for these short sequences).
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
    tables = {
        i: p if isinstance(p, tuple) else rope_cos_sin(p, hd) for i, p in ((i, positions[i]) for i in active)
    }
    boolean = mask.dtype == torch.bool
    if boolean != all(isinstance(experts[i], GemmaModel) for i in active):
        raise ValueError("mixture_forward: module experts take a boolean mask, fused ones an attention_bias")

    def layout(m: Tensor) -> Tensor:
        return m[:, None] if boolean else _group_bias(m, KV, H // KV)

    attn_mask = layout(mask)
    keep = {i: last_rows[i] for i in active if last_rows is not None and last_rows[i] is not None}
    for layer_idx in range(ref.depth):
        final = bool(keep) and layer_idx == ref.depth - 1
        qs, ks, vs = [], [], []
        for i in active:
            layer = experts[i].layers[layer_idx]
            rows = keep.get(i) if final else None
            q, k, v = layer.project(layer.input_layernorm(hs[i]), *tables[i], rows)
            qs.append(q)
            ks.append(k)
            vs.append(v)
            if rows is not None:
                hs[i] = hs[i].gather(1, rows[..., None].expand(-1, -1, hs[i].shape[-1]))
        if final:  # mask rows of the kept queries, in expert order
            rows, start = [], 0
            for i, L in zip(active, lengths):
                r = keep[i] if i in keep else torch.arange(L, device=mask.device)[None].expand(B, -1)
                rows.append(start + r)
                start += L
            rows_t = torch.cat(rows, dim=1)  # (B, L_q')
            attn_mask = layout(mask.gather(1, rows_t[..., None].expand(-1, -1, mask.shape[-1])))
            lengths = [hs[i].shape[1] for i in active]
        q = torch.cat(qs, dim=2) if len(qs) > 1 else qs[0]
        k = torch.cat(ks, dim=2) if len(ks) > 1 else ks[0]
        v = torch.cat(vs, dim=2) if len(vs) > 1 else vs[0]
        if kv is not None:
            k, v = kv.update(layer_idx, k, v)  # past keys + this call's keys
        if not boolean:
            att = _grouped_attention(q, k, v, attn_mask)
        else:
            if KV != H:
                k = k.repeat_interleave(H // KV, dim=1)  # (B, H, L_k, hd)
                v = v.repeat_interleave(H // KV, dim=1)
            att = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask)  # (B, H, L_q, hd)
        att = att.transpose(1, 2).reshape(B, -1, H * hd)  # (B, L_q, H*hd)
        start = 0
        for i, L in zip(active, lengths):
            hs[i] = experts[i].layers[layer_idx].finish(hs[i], att[:, start : start + L])
            start += L
    return [experts[i].norm(hs[i]) if i in hs else None for i in range(len(hiddens))]
