"""Learning-rate schedule: linear warm-up then cosine decay (pi0 / openpi ``CosineDecaySchedule``)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class WarmupCosine:
    """Multiplier of the peak learning rate at a given step, for ``torch.optim.lr_scheduler.LambdaLR``.

    A plain object (not a closure) so ``LambdaLR.state_dict()`` stores its fields as JSON.

    >>> f = WarmupCosine(warmup_steps=10, total_steps=110, min_ratio=0.1)
    >>> round(f(0), 3), f(10), round(f(110), 3)
    (0.1, 1.0, 0.1)
    """

    warmup_steps: int
    total_steps: int
    min_ratio: float = 0.1

    def __call__(self, step: int) -> float:
        if self.warmup_steps > 0 and step < self.warmup_steps:
            # start at 1 / (warmup + 1) rather than 0 so the first step already moves
            return (step + 1) / (self.warmup_steps + 1)
        span = max(1, self.total_steps - self.warmup_steps)
        progress = min(1.0, (step - self.warmup_steps) / span)
        return self.min_ratio + (1.0 - self.min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))
