"""The fused inference path (``GemmaModel.fused``, additive attention bias) against the module path."""

import pytest
import torch

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA
from onetwovla.modules.backbone import attention_bias, mixture_forward
from onetwovla.modules.reference import reference_encode_prefix, reference_sample_actions

ATOL = 1e-5


@pytest.fixture
def trained(model) -> OneTwoVLA:
    """The fixture model with every weight moved off its init (RMSNorm weights start at zero)."""
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.1 * torch.randn_like(p))
    return model


def _inputs(model, batch_size=3):
    cfg = model.config
    td = cfg.fake_batch(batch_size, seed=1)
    noise = torch.randn(
        batch_size, cfg.action_horizon, cfg.action_dim, generator=torch.Generator().manual_seed(2)
    )
    return td, noise


@torch.no_grad()
def test_encode_prefix_and_decision_match_module_path(trained):
    td, _ = _inputs(trained)
    fast, ref = trained.encode_prefix(td), reference_encode_prefix(trained, td)
    for name in ("k", "v", "hidden"):
        torch.testing.assert_close(getattr(fast, name), getattr(ref, name), atol=ATOL, rtol=0)
    assert torch.equal(fast.mask, ref.mask) and torch.equal(fast.next_pos, ref.next_pos)
    torch.testing.assert_close(trained.decision_logits(fast), trained.decision_logits(ref), atol=ATOL, rtol=0)


@torch.no_grad()
def test_sample_actions_matches_module_and_uncached_paths(trained):
    td, noise = _inputs(trained)
    state = td[keys.STATE]
    cache = trained.encode_prefix(td)
    fast = trained.sample_actions(cache, state, noise=noise)
    torch.testing.assert_close(
        fast,
        reference_sample_actions(trained, reference_encode_prefix(trained, td), state, noise),
        atol=ATOL,
        rtol=0,
    )
    torch.testing.assert_close(
        fast, trained.sample_actions(cache, state, noise=noise, use_cache=False), atol=ATOL, rtol=0
    )


@torch.no_grad()
def test_generate_reasoning_matches_uncached_path(trained):
    td, _ = _inputs(trained)
    cache = trained.encode_prefix(td)
    fast = trained.generate_reasoning(cache, 10, stop_at_eos=False)
    ref = trained.generate_reasoning(cache, 10, stop_at_eos=False, use_cache=False)
    assert torch.equal(fast.tokens, ref.tokens) and torch.equal(fast.lengths, ref.lengths)


@torch.no_grad()
def test_fused_last_rows_match_module_path(trained):
    """``last_rows`` on fused experts: queries of the kept rows only, as on the modules."""
    td, _ = _inputs(trained)
    embeds, pad, last = trained.embed_prefix(td)
    L = pad.shape[1]
    mask = (pad[:, None, :] & pad[:, :, None]) | torch.eye(L, dtype=torch.bool)[None]
    pos, _ = trained.positions(pad)
    rows = [torch.stack([last, torch.zeros_like(last)], 1)]
    (ref,) = mixture_forward([trained.backbone], [embeds], [pos], mask, last_rows=rows)
    (fast,) = mixture_forward(
        [trained.backbone.fused()], [embeds], [pos], attention_bias(mask), last_rows=rows
    )
    assert fast.shape == ref.shape == (pad.shape[0], 2, embeds.shape[-1])
    torch.testing.assert_close(fast, ref, atol=ATOL, rtol=0)


def test_mask_kind_must_match_experts(model):
    x, pos = torch.randn(1, 3, model.config.backbone.width), torch.arange(3)[None]
    mask = torch.ones(1, 3, 3, dtype=torch.bool)
    with pytest.raises(ValueError, match="boolean mask"):
        mixture_forward([model.backbone.fused()], [x], [pos], mask)
    with pytest.raises(ValueError, match="boolean mask"):
        mixture_forward([model.backbone], [x], [pos], attention_bias(mask))


def test_fused_weights_follow_optimizer_step(trained):
    td, noise = _inputs(trained)
    state = td[keys.STATE]
    with torch.no_grad():
        before = trained.sample_actions(trained.encode_prefix(td), state, noise=noise)
    fused_before = trained.expert.fused()
    assert trained.expert.fused() is fused_before  # kept while the weights stay
    opt = torch.optim.AdamW(trained.parameters(), lr=1e-2)
    trained.train()
    out = trained(td)
    (out["flow_pred"].pow(2).mean() + out["suffix_hidden"].pow(2).mean()).backward()
    opt.step()
    trained.eval()
    assert trained.expert.fused() is not fused_before
    with torch.no_grad():
        cache = trained.encode_prefix(td)
        after = trained.sample_actions(cache, state, noise=noise)
        ref = reference_sample_actions(trained, reference_encode_prefix(trained, td), state, noise)
    assert (after - before).abs().max() > 1e-3  # the step changed the actions ...
    torch.testing.assert_close(after, ref, atol=ATOL, rtol=0)  # ... and the fused path saw it


@torch.no_grad()
def test_fused_weights_follow_load_state_dict(trained, cfg):
    td, noise = _inputs(trained)
    state = td[keys.STATE]
    trained.sample_actions(trained.encode_prefix(td), state, noise=noise)  # fills the fused caches
    torch.manual_seed(5)
    other = OneTwoVLA(cfg).eval()
    for p in other.parameters():
        p.add_(0.1 * torch.randn_like(p))
    trained.load_state_dict(other.state_dict())
    cache = trained.encode_prefix(td)
    torch.testing.assert_close(cache.k, other.encode_prefix(td).k, atol=ATOL, rtol=0)
    torch.testing.assert_close(
        trained.sample_actions(cache, state, noise=noise),
        reference_sample_actions(other, reference_encode_prefix(other, td), state, noise),
        atol=ATOL,
        rtol=0,
    )
    assert torch.equal(
        trained.generate_reasoning(cache, 6, stop_at_eos=False).tokens,
        other.generate_reasoning(other.encode_prefix(td), 6, stop_at_eos=False, use_cache=False).tokens,
    )
