import math

import pytest
import torch
from torch import nn

from onetwovla.train import EMA, TrainConfig, WarmupCosine


def test_warmup_then_cosine_to_floor():
    f = WarmupCosine(warmup_steps=10, total_steps=110, min_ratio=0.1)
    assert f(0) == pytest.approx(1 / 11)
    assert all(f(i) < f(i + 1) for i in range(9))
    assert f(10) == pytest.approx(1.0)
    assert f(60) == pytest.approx(0.1 + 0.9 * 0.5)
    assert f(110) == pytest.approx(0.1)
    assert f(500) == pytest.approx(0.1)
    assert f(35) == pytest.approx(0.1 + 0.45 * (1 + math.cos(math.pi * 0.25)))


def test_ema_tracks_with_decay_and_swaps_back():
    m = nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        m.weight.fill_(0.0)
    ema = EMA(m, decay=0.9)
    with torch.no_grad():
        m.weight.fill_(1.0)
    ema.update(m)
    ema.update(m)
    # 0 -> 0.1 -> 0.19
    assert ema.shadow["weight"].item() == pytest.approx(0.19)
    with ema.swapped_in(m):
        assert m.weight.item() == pytest.approx(0.19)
    assert m.weight.item() == 1.0


def test_config_validation_names_the_problem():
    with pytest.raises(ValueError, match="multiple of log_every"):
        TrainConfig(log_every=10, checkpoint_every=25)
    with pytest.raises(ValueError, match="logger"):
        TrainConfig(logger="mlflow")
    a = TrainConfig.authors()
    assert (a.lr, a.warmup_steps, a.grad_clip, a.ema_decay, a.steps) == (2.5e-5, 1000, 1.0, 0.99, 30000)
    assert TrainConfig.from_dict(a.to_dict()) == a
