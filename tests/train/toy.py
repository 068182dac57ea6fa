"""A toy regression problem for trainer tests: a linear model, a LossModule-like callable, a sampler."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import nn


class ToySampler:
    """y = x @ w_true + noise, drawn with the global torch RNG (restored on resume)."""

    def __init__(self, dim: int = 4, offset: float = 0.0) -> None:
        g = torch.Generator().manual_seed(123)
        self.w_true = torch.randn(dim, 1, generator=g)
        self.dim = dim
        self.offset = offset
        self.calls = 0

    def sample(self, batch_size: int) -> TensorDict:
        self.calls += 1
        x = torch.randn(batch_size, self.dim) + self.offset
        y = x @ self.w_true + 0.01 * torch.randn(batch_size, 1)
        return TensorDict({"x": x, "y": y}, batch_size=[batch_size])

    def state_dict(self) -> dict:
        return {"calls": self.calls}

    def load_state_dict(self, state: dict) -> None:
        self.calls = int(state["calls"])


class ToyLoss(nn.Module):
    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, td: TensorDict) -> TensorDict:
        err = self.model(td["x"]) - td["y"]
        return TensorDict({"loss_mse": (err**2).mean(), "abs_err": err.abs().mean().detach()}, batch_size=[])


def make_toy(dim: int = 4):
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(dim, 16), nn.Tanh(), nn.Linear(16, 1))
    return model, ToyLoss(model), ToySampler(dim), ToySampler(dim, offset=0.5)
