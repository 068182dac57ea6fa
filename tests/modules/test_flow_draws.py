"""Several flow-matching draws per training sample: K action-expert blocks beside one prefix pass."""

import pytest
import torch

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLALoss
from onetwovla.modules.model import OUT_DECISION_LOGITS, OUT_FLOW_PRED, OUT_FLOW_TARGET, OUT_SUFFIX_HIDDEN

K = 3


def _draws(cfg, B, seed=5):
    g = torch.Generator().manual_seed(seed)
    noise = torch.randn(B, K, cfg.action_horizon, cfg.action_dim, generator=g)
    time = torch.rand(B, K, generator=g) * 0.98 + 0.01
    return noise, time


def test_each_block_predicts_what_it_predicts_alone(model, cfg):
    """Block j of a K-draw pass gives the one-draw pass's outputs for draw j: the blocks do not see
    each other, and they take the positions a single block takes."""
    td = cfg.fake_batch(4, seed=2)
    noise, time = _draws(cfg, 4)
    with torch.no_grad():
        many = model(td, noise=noise, time=time)
        assert many[OUT_FLOW_PRED].shape == (4, K, cfg.action_horizon, cfg.action_dim)
        for j in range(K):
            one = model(td, noise=noise[:, j], time=time[:, j])
            torch.testing.assert_close(many[OUT_FLOW_PRED][:, j], one[OUT_FLOW_PRED], rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(many[OUT_FLOW_TARGET][:, j], one[OUT_FLOW_TARGET])
            # the backbone's outputs do not depend on the action-expert tokens
            for key in (OUT_DECISION_LOGITS, OUT_SUFFIX_HIDDEN):
                torch.testing.assert_close(many[key], one[key], rtol=1e-5, atol=1e-6)


def test_one_draw_in_the_draws_layout_is_the_one_draw_pass(model, cfg):
    td = cfg.fake_batch(2, seed=2)
    noise, time = _draws(cfg, 2)
    with torch.no_grad():
        one = model(td, noise=noise[:, 0], time=time[:, 0])
        lay = model(td, noise=noise[:, :1], time=time[:, :1])
    assert lay[OUT_FLOW_PRED].shape == (2, 1, *one[OUT_FLOW_PRED].shape[1:])  # the layout it was given
    torch.testing.assert_close(lay[OUT_FLOW_PRED][:, 0], one[OUT_FLOW_PRED])


def test_blocks_differ_when_draws_differ(model, cfg):
    """The check above is not vacuous: different draws give different predictions."""
    td = cfg.fake_batch(2, seed=2)
    noise, time = _draws(cfg, 2)
    with torch.no_grad():
        pred = model(td, noise=noise, time=time)[OUT_FLOW_PRED]
    assert not torch.allclose(pred[:, 0], pred[:, 1], atol=1e-4)


@pytest.mark.parametrize("split", [False, True])
def test_flow_term_is_the_mean_of_the_draws(model, cfg, split):
    """The loss with K draws is the mean of K one-draw losses on the same draws, with the gradient
    of that mean; the decision and reasoning terms are unchanged."""
    td = cfg.fake_batch(6, seed=4)
    td[keys.ACTION_MASK][4] = True  # a sample that supervises reasoning and actions
    model.train()
    torch.manual_seed(7)
    draws = OneTwoVLALoss(model, split_passes=split, flow_draws=K)
    model.zero_grad()
    res = draws(td)
    res["loss_flow"].backward()
    grad_many = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    torch.manual_seed(7)  # the same draws, in the same order
    noise, time = model.flow.training_draws(td[keys.ACTION].shape, torch.device("cpu"), draws=K)

    model.zero_grad()
    single = OneTwoVLALoss(model, split_passes=False)
    flows, others = [], None
    for j in range(K):
        out = model(td, noise=noise[:, j], time=time[:, j])
        r = single.loss_from_outputs(td, out)
        flows.append(r["loss_flow"])
        others = r
    mean = torch.stack(flows).mean()
    mean.backward()
    torch.testing.assert_close(res["loss_flow"], mean, rtol=1e-5, atol=1e-6)
    for k in ("loss_decision", "loss_reasoning", "flow_samples", "reasoning_samples"):
        torch.testing.assert_close(res[k], others[k], rtol=1e-5, atol=1e-6)
    assert grad_many.keys() == {n for n, p in model.named_parameters() if p.grad is not None}
    for n, p in model.named_parameters():
        if p.grad is not None:
            torch.testing.assert_close(grad_many[n], p.grad, rtol=1e-4, atol=1e-6, msg=f"grad {n}")


def test_bad_draw_shapes_are_named(model, cfg):
    td = cfg.fake_batch(2, seed=1)
    noise, time = _draws(cfg, 2)
    with pytest.raises(ValueError, match="flow draws per sample"):
        model(td, noise=noise, time=time[:, :2])
    with pytest.raises(ValueError, match="flow_draws must be >= 1"):
        OneTwoVLALoss(model, flow_draws=0)
