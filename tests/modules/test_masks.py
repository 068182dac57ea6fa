"""Attention structure: the prefix never sees the suffix; state/action never see suffix text."""

import dataclasses

import torch

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig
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


def _fresh(cfg):
    """A freshly seeded model for ``cfg``, a batch, fixed flow draws and the outputs on them."""
    torch.manual_seed(0)
    model = OneTwoVLA(cfg).eval()
    td = _batch(cfg)
    B = td.batch_size[0]
    noise, time = torch.randn(B, cfg.action_horizon, cfg.action_dim), torch.full((B,), 0.5)
    return model, td, noise, time, _run(model, td, noise, time)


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
    # the prefix's state token reads s_t (the last row) only; the history rows are the expert's
    changed[keys.STATE][:, :-1] += 3.0
    changed[keys.ACTION] += 3.0
    out = _run(model, changed, noise + 1.0, time * 0.2)
    torch.testing.assert_close(out[OUT_DECISION_LOGITS], base[OUT_DECISION_LOGITS], rtol=0, atol=1e-6)
    torch.testing.assert_close(out[OUT_SUFFIX_HIDDEN], base[OUT_SUFFIX_HIDDEN], rtol=0, atol=1e-6)
    assert not torch.allclose(out[OUT_FLOW_PRED], base[OUT_FLOW_PRED])


def test_state_token_feeds_the_decision_unless_padded(cfg):
    assert not OneTwoVLAConfig.tiny().state_token  # pi0's layout is the default
    cfg = dataclasses.replace(cfg, state_token=True)
    model, td, noise, time, base = _fresh(cfg)
    changed = td.clone()
    changed[keys.STATE][:, -1, -1] += 3.0  # the gripper opening of s_t
    out = _run(model, changed, noise, time)
    assert not torch.allclose(out[OUT_DECISION_LOGITS], base[OUT_DECISION_LOGITS])
    # a sample without proprio (vision-language) masks the token: s_t no longer reaches the prefix
    padded = td.clone()
    padded[keys.STATE_IS_PAD] = torch.ones(td.batch_size[0], dtype=torch.bool)
    a = _run(model, padded, noise, time)
    padded[keys.STATE][:, -1] += 3.0
    b = _run(model, padded, noise, time)
    torch.testing.assert_close(a[OUT_DECISION_LOGITS], b[OUT_DECISION_LOGITS], rtol=0, atol=1e-6)
    torch.testing.assert_close(a[OUT_SUFFIX_HIDDEN], b[OUT_SUFFIX_HIDDEN], rtol=0, atol=1e-6)
    # without the token the prefix ignores the state entirely (pi0's layout)
    off = OneTwoVLA(dataclasses.replace(cfg, state_token=False)).eval()
    assert off.config.num_obs_tokens == cfg.num_obs_tokens - 1
    x, y = _run(off, td, noise, time), _run(off, changed, noise, time)
    torch.testing.assert_close(x[OUT_DECISION_LOGITS], y[OUT_DECISION_LOGITS], rtol=0, atol=1e-6)


def test_blanked_reference_columns_do_not_reach_the_outputs(cfg):
    assert cfg.uses_objects and cfg.use_reference
    blank = (cfg.object_dim - 2, cfg.object_dim - 1)
    cfg = dataclasses.replace(cfg, reference_blank_columns=blank)
    model, td, noise, time, base = _fresh(cfg)
    changed = td.clone()
    changed[keys.REF_OBJECTS][..., list(blank)] += 5.0
    out = _run(model, changed, noise, time)
    for k in (OUT_DECISION_LOGITS, OUT_SUFFIX_HIDDEN, OUT_FLOW_PRED):
        torch.testing.assert_close(out[k], base[k], rtol=0, atol=1e-6)
    # the same columns of the current rows, and the other reference columns, still count
    for key, col in ((keys.OBJECTS, blank[0]), (keys.REF_OBJECTS, blank[0] - 1)):
        changed = td.clone()
        changed[key][..., col] += 5.0
        out = _run(model, changed, noise, time)
        assert not torch.allclose(out[OUT_FLOW_PRED], base[OUT_FLOW_PRED]), key
    # the saved weights do not depend on the option: checkpoints load either way
    plain = OneTwoVLA(dataclasses.replace(cfg, reference_blank_columns=()))
    assert set(model.state_dict()) == set(plain.state_dict())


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

    # prefix outputs: no gradient to suffix-only token rows, to the state history (the state token
    # reads s_t, the last row) or to the noisy actions
    g_emb, g_state, g_noise = torch.autograd.grad(
        out[OUT_DECISION_LOGITS].sum(),
        [emb, state, noise],
        allow_unused=True,
        materialize_grads=True,
        retain_graph=True,
    )
    assert g_emb[200:300].abs().max() == 0
    assert g_emb[6:100].abs().max() > 0
    assert g_state[:, :-1].abs().max() == 0 and g_noise.abs().max() == 0
    assert bool(g_state[:, -1].abs().max() > 0) is cfg.state_token  # s_t, through the state token only

    # suffix text: sees the prefix and itself, never the state/action tokens
    g_emb, g_state, g_noise = torch.autograd.grad(
        out[OUT_SUFFIX_HIDDEN].sum(),
        [emb, state, noise],
        allow_unused=True,
        materialize_grads=True,
        retain_graph=True,
    )
    assert g_emb[200:300].abs().max() > 0
    assert g_state[:, :-1].abs().max() == 0 and g_noise.abs().max() == 0

    # state/action tokens: see the prefix, never the suffix text
    g_emb, g_state = torch.autograd.grad(
        out[OUT_FLOW_PRED].sum(), [emb, state], materialize_grads=True, allow_unused=True
    )
    assert g_emb[200:300].abs().max() == 0
    assert g_emb[6:100].abs().max() > 0 and g_state.abs().max() > 0
