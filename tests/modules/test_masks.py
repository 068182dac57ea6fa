"""Attention structure: the prefix never sees the suffix; state/action never see suffix text."""

import torch

from onetwovla.data import keys
from onetwovla.modules.model import OUT_DECISION_LOGITS, OUT_FLOW_PRED, OUT_SUFFIX_HIDDEN


def _batch(cfg, B=4):
    td = cfg.fake_batch(B, prefix_len=10, suffix_len=8, seed=1)
    # prefix text uses ids < 100, suffix reasoning ids >= 200: embedding-row gradients tell them apart
    p = td[keys.PREFIX_TOKENS]
    inner = (p >= 6) & (p < 512)
    p[inner] = 6 + p[inner] % 94
    s = td[keys.SUFFIX_TOKENS]
    inner = s >= 6
    s[inner] = 200 + s[inner] % 100
    return td


def _run(model, td, noise, time):
    with torch.no_grad():
        return model(td, noise=noise, time=time)


def test_perturbing_suffix_state_or_action_leaves_prefix_outputs(model, cfg):
    td = _batch(cfg)
    B = td.batch_size[0]
    noise, time = torch.randn(B, cfg.action_horizon, cfg.action_dim), torch.full((B,), 0.5)
    base = _run(model, td, noise, time)

    changed = td.clone()
    changed[keys.SUFFIX_TOKENS][:, 1:] = 250
    out = _run(model, changed, noise, time)
    assert torch.equal(out[OUT_DECISION_LOGITS], base[OUT_DECISION_LOGITS])
    torch.testing.assert_close(out[OUT_FLOW_PRED], base[OUT_FLOW_PRED], rtol=0, atol=1e-6)

    changed = td.clone()
    changed[keys.STATE] += 3.0
    changed[keys.ACTION] += 3.0
    out = _run(model, changed, noise + 1.0, time * 0.2)
    torch.testing.assert_close(out[OUT_DECISION_LOGITS], base[OUT_DECISION_LOGITS], rtol=0, atol=1e-6)
    torch.testing.assert_close(out[OUT_SUFFIX_HIDDEN], base[OUT_SUFFIX_HIDDEN], rtol=0, atol=1e-6)
    assert not torch.allclose(out[OUT_FLOW_PRED], base[OUT_FLOW_PRED])


def test_suffix_text_is_causal(model, cfg):
    td = _batch(cfg)
    B = td.batch_size[0]
    noise, time = torch.randn(B, cfg.action_horizon, cfg.action_dim), torch.full((B,), 0.5)
    base = _run(model, td, noise, time)
    changed = td.clone()
    changed[keys.SUFFIX_TOKENS][:, 4] = 299
    out = _run(model, changed, noise, time)
    h0, h1 = base[OUT_SUFFIX_HIDDEN], out[OUT_SUFFIX_HIDDEN]
    torch.testing.assert_close(h1[:, :4], h0[:, :4], rtol=0, atol=1e-6)
    assert not torch.allclose(h1[:, 4], h0[:, 4])


def test_perturbing_prefix_changes_everything(model, cfg):
    td = _batch(cfg)
    B = td.batch_size[0]
    noise, time = torch.randn(B, cfg.action_horizon, cfg.action_dim), torch.full((B,), 0.5)
    base = _run(model, td, noise, time)
    changed = td.clone()
    changed[keys.OBJECTS][..., keys.OBJ_FEATURES :] += 1.0
    out = _run(model, changed, noise, time)
    for key in (OUT_DECISION_LOGITS, OUT_SUFFIX_HIDDEN, OUT_FLOW_PRED):
        assert not torch.allclose(out[key], base[key]), key


def test_padding_inside_the_prefix_is_ignored(model, cfg):
    td = _batch(cfg)
    B = td.batch_size[0]
    noise, time = torch.randn(B, cfg.action_horizon, cfg.action_dim), torch.full((B,), 0.5)
    base = _run(model, td, noise, time)
    changed = td.clone()
    pad = ~changed[keys.PREFIX_MASK]
    changed[keys.PREFIX_TOKENS][pad] = 77
    empty = changed[keys.OBJECTS][..., keys.OBJ_CATEGORY] == 0
    changed[keys.OBJECTS][..., keys.OBJ_FEATURES][empty] = 5.0
    out = _run(model, changed, noise, time)
    torch.testing.assert_close(out[OUT_DECISION_LOGITS], base[OUT_DECISION_LOGITS], rtol=0, atol=1e-6)
    torch.testing.assert_close(out[OUT_FLOW_PRED], base[OUT_FLOW_PRED], rtol=0, atol=1e-6)


def test_gradients_obey_the_mask(model, cfg):
    td = _batch(cfg)
    B = td.batch_size[0]
    noise = torch.randn(B, cfg.action_horizon, cfg.action_dim, requires_grad=True)
    state = td[keys.STATE].clone().requires_grad_(True)
    td[keys.STATE] = state
    out = model(td, noise=noise, time=torch.full((B,), 0.5))
    emb = model.backbone.embed_tokens.weight

    # prefix outputs: no gradient to suffix-only token rows, to the state or to the noisy actions
    g_emb, g_state, g_noise = torch.autograd.grad(
        out[OUT_DECISION_LOGITS].sum(),
        [emb, state, noise],
        allow_unused=True,
        materialize_grads=True,
        retain_graph=True,
    )
    assert g_emb[200:300].abs().max() == 0
    assert g_emb[6:100].abs().max() > 0
    assert g_state.abs().max() == 0 and g_noise.abs().max() == 0

    # suffix text: sees the prefix and itself, never the state/action tokens
    g_emb, g_state, g_noise = torch.autograd.grad(
        out[OUT_SUFFIX_HIDDEN].sum(),
        [emb, state, noise],
        allow_unused=True,
        materialize_grads=True,
        retain_graph=True,
    )
    assert g_emb[200:300].abs().max() > 0
    assert g_state.abs().max() == 0 and g_noise.abs().max() == 0

    # state/action tokens: see the prefix, never the suffix text
    g_emb, g_state = torch.autograd.grad(
        out[OUT_FLOW_PRED].sum(), [emb, state], materialize_grads=True, allow_unused=True
    )
    assert g_emb[200:300].abs().max() == 0
    assert g_emb[6:100].abs().max() > 0 and g_state.abs().max() > 0
