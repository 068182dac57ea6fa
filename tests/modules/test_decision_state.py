"""``decision_state``: the proprio reaches the [BOA]/[BOR] decision and nothing else in the backbone."""

import dataclasses

import pytest
import torch
from tensordict import TensorDict

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig
from onetwovla.modules.model import OUT_DECISION_LOGITS, OUT_FLOW_PRED, OUT_SUFFIX_HIDDEN
from onetwovla.modules.tensordict_modules import PrefixEncoder


@pytest.fixture
def cfg() -> OneTwoVLAConfig:
    return OneTwoVLAConfig.tiny(
        tie_word_embeddings=False, max_objects=4, action_horizon=6, decision_state=True
    )


def _trained_like(cfg: OneTwoVLAConfig) -> OneTwoVLA:
    """A model whose decision-only head is not at its zero start (as after training)."""
    torch.manual_seed(0)
    model = OneTwoVLA(cfg).eval()
    with torch.no_grad():
        last = model.decision_state[-1]
        last.weight.normal_(std=0.5)
        last.bias.normal_(std=0.5)
    return model


def _draws(cfg, B):
    g = torch.Generator().manual_seed(3)
    return torch.randn(B, cfg.action_horizon, cfg.action_dim, generator=g), torch.full((B,), 0.5)


def _run(model, td, noise, time):
    with torch.no_grad():
        return model(td, noise=noise, time=time)


def test_default_is_off_and_a_fresh_head_decides_as_without_it(cfg):
    assert not OneTwoVLAConfig.tiny().decision_state
    torch.manual_seed(0)
    on = OneTwoVLA(cfg).eval()
    off = OneTwoVLA(dataclasses.replace(cfg, decision_state=False)).eval()
    missing, unexpected = off.load_state_dict(on.state_dict(), strict=False)
    assert not missing and all(k.startswith("decision_state.") for k in unexpected) and unexpected
    td = cfg.fake_batch(3, seed=1)
    noise, time = _draws(cfg, 3)
    a, b = _run(on, td, noise, time), _run(off, td, noise, time)
    for k in (OUT_DECISION_LOGITS, OUT_SUFFIX_HIDDEN, OUT_FLOW_PRED):
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    assert on.config.num_obs_tokens == off.config.num_obs_tokens  # no prefix token for s_t


def test_the_state_moves_the_decision_and_leaves_reasoning_and_history_rows(cfg):
    model = _trained_like(cfg)
    td = cfg.fake_batch(4, seed=1)
    noise, time = _draws(cfg, 4)
    base = _run(model, td, noise, time)
    changed = td.clone()
    changed[keys.STATE][:, -1, -1] += 3.0  # the gripper opening of s_t
    out = _run(model, changed, noise, time)
    assert (out[OUT_DECISION_LOGITS] - base[OUT_DECISION_LOGITS]).abs().min() > 1e-3
    # the reasoning tokens attend to the prefix, which holds no s_t
    torch.testing.assert_close(out[OUT_SUFFIX_HIDDEN], base[OUT_SUFFIX_HIDDEN], rtol=0, atol=0)
    # the earlier proprio rows are the action expert's only
    older = td.clone()
    older[keys.STATE][:, :-1] += 3.0
    out = _run(model, older, noise, time)
    torch.testing.assert_close(out[OUT_DECISION_LOGITS], base[OUT_DECISION_LOGITS], rtol=0, atol=0)


def test_a_sample_without_proprio_skips_the_term(cfg):
    model = _trained_like(cfg)
    off = OneTwoVLA(dataclasses.replace(cfg, decision_state=False)).eval()
    off.load_state_dict(model.state_dict(), strict=False)
    td = cfg.fake_batch(4, seed=1)
    td[keys.STATE_IS_PAD] = torch.tensor([True, False, True, False])
    noise, time = _draws(cfg, 4)
    a = _run(model, td, noise, time)[OUT_DECISION_LOGITS]
    moved = td.clone()
    moved[keys.STATE][:, -1] += 3.0
    b = _run(model, moved, noise, time)[OUT_DECISION_LOGITS]
    plain = _run(off, td, noise, time)[OUT_DECISION_LOGITS]
    torch.testing.assert_close(a[[0, 2]], b[[0, 2]], rtol=0, atol=0)  # padded: s_t is not read
    torch.testing.assert_close(a[[0, 2]], plain[[0, 2]], rtol=0, atol=1e-6)
    assert not torch.allclose(a[[1, 3]], b[[1, 3]])


def test_cached_decision_equals_training_forward_and_the_encoder_asks_for_the_state(cfg):
    model = _trained_like(cfg)
    td = cfg.fake_batch(3, seed=2)
    forward = _run(model, td, *_draws(cfg, 3))[OUT_DECISION_LOGITS]
    cached = model.decision_logits(model.encode_prefix(td))
    torch.testing.assert_close(cached, forward, rtol=1e-5, atol=1e-5)
    encoder = PrefixEncoder(model)
    assert keys.STATE in encoder.in_keys
    without = TensorDict({k: v for k, v in td.items() if k != keys.STATE}, batch_size=td.batch_size)
    with pytest.raises(KeyError, match=keys.STATE):
        encoder(without)


def test_round_trip_keeps_the_head(cfg, tmp_path):
    model = _trained_like(cfg)
    model.save_pretrained(tmp_path / "m")
    back = OneTwoVLA.from_pretrained(tmp_path / "m").eval()
    assert back.config.decision_state
    td = cfg.fake_batch(2, seed=4)
    torch.testing.assert_close(
        back.decision_logits(back.encode_prefix(td)), model.decision_logits(model.encode_prefix(td))
    )


def test_decision_history_reads_every_proprio_frame_and_only_for_the_decision(cfg):
    hist_cfg = dataclasses.replace(cfg, decision_history=True)
    model = _trained_like(hist_cfg)
    width = model.config.backbone.width
    assert model.decision_state[0].in_features == width + cfg.state_dim * cfg.state_history
    td = hist_cfg.fake_batch(4, seed=1)
    noise, time = _draws(hist_cfg, 4)
    base = _run(model, td, noise, time)
    older = td.clone()
    older[keys.STATE][:, 0] += 3.0  # the oldest frame: a robot that moved to the same s_t
    out = _run(model, older, noise, time)
    assert (out[OUT_DECISION_LOGITS] - base[OUT_DECISION_LOGITS]).abs().min() > 1e-3
    torch.testing.assert_close(out[OUT_SUFFIX_HIDDEN], base[OUT_SUFFIX_HIDDEN], rtol=0, atol=0)
    cached = model.decision_logits(model.encode_prefix(older))
    torch.testing.assert_close(cached, out[OUT_DECISION_LOGITS], rtol=1e-5, atol=1e-5)
    # a sample without proprio still skips the term
    older[keys.STATE_IS_PAD] = torch.tensor([True, False, False, False])
    plain = OneTwoVLA(dataclasses.replace(cfg, decision_state=False)).eval()
    plain.load_state_dict(model.state_dict(), strict=False)
    torch.testing.assert_close(
        _run(model, older, noise, time)[OUT_DECISION_LOGITS][0],
        _run(plain, older, noise, time)[OUT_DECISION_LOGITS][0],
        rtol=0,
        atol=1e-6,
    )


def test_decision_history_without_decision_state_builds_no_head(cfg):
    plain = dataclasses.replace(cfg, decision_state=False)
    torch.manual_seed(0)
    a = OneTwoVLA(dataclasses.replace(plain, decision_history=True)).eval()
    torch.manual_seed(0)
    b = OneTwoVLA(plain).eval()
    assert not hasattr(a, "decision_state") and a.state_dict().keys() == b.state_dict().keys()
    td = cfg.fake_batch(2, seed=5)
    torch.testing.assert_close(a.decision_logits(a.encode_prefix(td)), b.decision_logits(b.encode_prefix(td)))
