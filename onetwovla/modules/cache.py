"""The prefix KV cache (paper Sec. 3.1, Algorithm 1; Appendix "Deployment").

Per control step the prefix (observation tokens + prefix text) is encoded once. The decision,
every decoded reasoning token and every denoising step of the action expert read the same cache:

* :class:`PrefixCache` - what :meth:`OneTwoVLA.encode_prefix` returns: per-layer keys/values of the
  backbone (after rotary embedding), the key padding mask, the next free position, the final
  hidden state at the last real prefix token ([EOP]) and the prefix input embeddings (kept so that
  the no-cache reference paths can recompute from the same inputs).
* :class:`ReadOnlyKV` - attends to the cache without modifying it (denoising steps).
* :class:`GrowingKV` - a preallocated buffer the decoder appends to (no recompute).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

CACHE = "cache"
CACHE_FIELDS = ("k", "v", "mask", "next_pos", "hidden", "embeds")


class KVStore:
    """Supplies past keys/values per layer to :func:`onetwovla.modules.backbone.mixture_forward`."""

    def update(self, layer: int, k: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        raise NotImplementedError


class RecordKV(KVStore):
    """No past; records every layer's keys/values of this call (building the prefix cache)."""

    def __init__(self) -> None:
        self.k: list[Tensor] = []
        self.v: list[Tensor] = []

    def update(self, layer: int, k: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        self.k.append(k)
        self.v.append(v)
        return k, v


class ReadOnlyKV(KVStore):
    """Past = the prefix cache; this call's keys are appended for this call only."""

    def __init__(self, k: Tensor, v: Tensor) -> None:
        self.k, self.v = k, v  # (B, depth, KV, L, hd)

    def update(self, layer: int, k: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        return torch.cat([self.k[:, layer], k], dim=2), torch.cat([self.v[:, layer], v], dim=2)


class GrowingKV(KVStore):
    """A buffer of ``capacity`` slots seeded with the prefix cache; each call appends its keys."""

    def __init__(self, cache: PrefixCache, extra: int) -> None:
        B, D, KV, L, hd = cache.k.shape
        self.length = L
        self.k = cache.k.new_zeros(B, D, KV, L + extra, hd)
        self.v = cache.v.new_zeros(B, D, KV, L + extra, hd)
        self.k[:, :, :, :L] = cache.k
        self.v[:, :, :, :L] = cache.v
        self.mask = cache.mask.new_zeros(B, L + extra)
        self.mask[:, :L] = cache.mask
        self._pending = 0

    def update(self, layer: int, k: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        n = k.shape[2]
        end = self.length + n
        if end > self.k.shape[3]:
            raise RuntimeError(f"GrowingKV overflow: {end} > capacity {self.k.shape[3]}")
        self.k[:, layer, :, self.length : end] = k
        self.v[:, layer, :, self.length : end] = v
        self._pending = n
        return self.k[:, layer, :, :end], self.v[:, layer, :, :end]

    def key_mask(self, n_new: int) -> Tensor:
        """(B, L + n_new) key mask for a call adding ``n_new`` real tokens."""
        m = self.mask[:, : self.length + n_new].clone()
        m[:, self.length :] = True
        return m

    def advance(self) -> None:
        self.mask[:, self.length : self.length + self._pending] = True
        self.length += self._pending
        self._pending = 0


@dataclass
class PrefixCache:
    """Backbone keys/values of one encoded prefix.

    Shapes: ``k``/``v`` (B, depth, KV, L, hd); ``mask`` (B, L) real keys; ``next_pos`` (B,) position of
    the first suffix token; ``hidden`` (B, W) the decision's feature: the final hidden at the last
    real prefix token (plus the decision-only proprio term with ``decision_state``);
    ``embeds`` (B, L, W) prefix input embeddings.
    """

    k: Tensor
    v: Tensor
    mask: Tensor
    next_pos: Tensor
    hidden: Tensor
    embeds: Tensor

    @property
    def batch_size(self) -> int:
        return self.k.shape[0]

    def to_dict(self) -> dict[str, Tensor]:
        return {name: getattr(self, name) for name in CACHE_FIELDS}

    @classmethod
    def from_tensordict(cls, td, prefix: str = CACHE, owner: str = "PrefixCache") -> PrefixCache:
        """Read the cache stored under ``(prefix, field)``; a missing field raises a KeyError naming it."""
        values = {}
        for name in CACHE_FIELDS:
            key = (prefix, name)
            if key not in td.keys(include_nested=True):
                raise KeyError(f"{owner} needs key {key!r} (written by PrefixEncoder); not in the tensordict")
            values[name] = td.get(key)
        return cls(**values)
