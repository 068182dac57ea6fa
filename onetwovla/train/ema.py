"""Exponential moving average of model weights (paper appendix "Policy Training": EMA 0.99)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn


class EMA:
    """Shadow copy of a module's floating-point parameters, ``shadow <- d * shadow + (1 - d) * param``.

    >>> m = nn.Linear(2, 2); ema = EMA(m, decay=0.9)
    >>> with torch.no_grad(): _ = m.weight.add_(1.0)
    >>> ema.update(m)
    >>> with ema.swapped_in(m): pass   # evaluate with EMA weights, then restore
    """

    def __init__(self, module: nn.Module, decay: float) -> None:
        self.decay = float(decay)
        self.shadow: dict[str, torch.Tensor] = {
            name: p.detach().clone() for name, p in module.named_parameters() if p.dtype.is_floating_point
        }

    @torch.no_grad()
    def update(self, module: nn.Module) -> None:
        pairs = [(self.shadow[n], p.detach()) for n, p in module.named_parameters() if n in self.shadow]
        if pairs:  # one multi-tensor lerp instead of one kernel per parameter
            shadow, params = zip(*pairs)
            torch._foreach_lerp_(list(shadow), list(params), 1.0 - self.decay)

    @contextlib.contextmanager
    def swapped_in(self, module: nn.Module) -> Iterator[nn.Module]:
        """Temporarily load the EMA weights into ``module`` (restores the raw weights on exit)."""
        backup = {}
        with torch.no_grad():
            for name, p in module.named_parameters():
                if name in self.shadow:
                    backup[name] = p.detach().clone()
                    p.copy_(self.shadow[name])
        try:
            yield module
        finally:
            with torch.no_grad():
                for name, p in module.named_parameters():
                    if name in backup:
                        p.copy_(backup[name])

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {k: v.clone() for k, v in self.shadow.items()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        missing = set(self.shadow) - set(state)
        if missing:
            raise KeyError(f"EMA state lacks parameters: {sorted(missing)[:5]}")
        for k in self.shadow:
            self.shadow[k] = state[k].to(self.shadow[k]).clone()
