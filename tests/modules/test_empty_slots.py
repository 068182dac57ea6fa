"""Empty object slots leave the prefix: with packed positions every output is what the full layout
gives, and the prefix is shorter by the slots no sample of the batch uses."""

import dataclasses

import pytest
import torch

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig, OneTwoVLALoss
from onetwovla.modules import model as model_mod
from onetwovla.train.trainer import total_loss


def _batch(cfg: OneTwoVLAConfig, seed: int = 4):
    """Rows empty in scattered slots, and the last slot empty in every sample of both frames."""
    batch = cfg.fake_batch(batch_size=3, prefix_len=10, suffix_len=7, seed=seed)
    for key in (keys.OBJECTS, keys.REF_OBJECTS):
        rows = batch[key]
        rows[0, 1] = 0.0  # a hole before real rows: they move forward, keeping their order
        rows[2, 0] = 0.0
        rows[:, -1] = 0.0
    batch[keys.REF_OBJECTS][1, :4] = 0.0  # the frames differ in what they hold
    return batch


def _outputs(model: OneTwoVLA, batch):
    torch.manual_seed(11)
    with torch.no_grad():
        out = model(batch)
        cache = model.encode_prefix(batch)
        decision = model.decision_logits(cache)
        c = model.config
        noise = torch.randn(3, c.action_horizon, c.action_dim, generator=torch.Generator().manual_seed(5))
        actions = model.sample_actions(cache, batch[keys.STATE], noise=noise)
        reasoning = model.generate_reasoning(cache, max_new_tokens=6, stop_at_eos=False)
    return out, decision, actions, reasoning


@pytest.mark.parametrize("state_token", [False, True])
def test_dropping_empty_slots_changes_no_output(state_token):
    cfg = OneTwoVLAConfig.tiny(
        tie_word_embeddings=False, max_objects=6, action_horizon=4, state_token=state_token
    )
    torch.manual_seed(0)
    model = OneTwoVLA(cfg).eval()
    full_model = OneTwoVLA(dataclasses.replace(cfg, drop_empty_slots=False)).eval()
    full_model.load_state_dict(model.state_dict())
    batch = _batch(cfg)
    embeds, pad, _ = model.embed_prefix(batch)
    n_obs_full = 2 * cfg.max_objects + int(state_token)
    frames = (keys.OBJECTS, keys.REF_OBJECTS)
    used = [int((batch[k][..., keys.OBJ_CATEGORY] > 0).sum(1).max()) for k in frames]
    assert max(used) < cfg.max_objects
    assert embeds.shape[1] == sum(used) + int(state_token) + batch[keys.PREFIX_TOKENS].shape[1]
    short = _outputs(model, batch)
    assert full_model.embed_prefix(batch)[0].shape[1] == n_obs_full + batch[keys.PREFIX_TOKENS].shape[1]
    full = _outputs(full_model, batch)
    for name in ("decision_logits", "suffix_hidden", "flow_pred"):
        torch.testing.assert_close(short[0][name], full[0][name], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(short[1], full[1], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(short[2], full[2], atol=1e-5, rtol=1e-5)
    assert torch.equal(short[3].tokens, full[3].tokens)


def test_slots_layout_keeps_every_slot():
    cfg = OneTwoVLAConfig.tiny(max_objects=6, positions="slots")
    model = OneTwoVLA(cfg).eval()
    batch = _batch(cfg)
    embeds, _, _ = model.embed_prefix(batch)
    assert embeds.shape[1] == 2 * cfg.max_objects + batch[keys.PREFIX_TOKENS].shape[1]


def test_drop_empty_slots_keeps_order_and_cuts_to_the_fullest_sample():
    tokens = torch.arange(2 * 4, dtype=torch.float32).reshape(2, 4, 1)
    mask = torch.tensor([[False, True, False, True], [True, False, False, False]])
    out, m = model_mod._drop_empty_slots(tokens, mask)
    assert out[..., 0].tolist() == [[1.0, 3.0], [4.0, 5.0]]
    assert m.tolist() == [[True, True], [True, False]]
    full = torch.ones(2, 4, dtype=torch.bool)
    assert model_mod._drop_empty_slots(tokens, full)[0] is tokens


def test_dropping_empty_slots_leaves_the_gradients():
    cfg = OneTwoVLAConfig.tiny(max_objects=6, action_horizon=4)
    torch.manual_seed(0)
    model = OneTwoVLA(cfg)
    full_model = OneTwoVLA(dataclasses.replace(cfg, drop_empty_slots=False))
    full_model.load_state_dict(model.state_dict())
    batch = _batch(cfg)
    for m in (model, full_model):
        torch.manual_seed(3)  # the same flow noise and time
        total_loss(OneTwoVLALoss(m)(batch)).backward()
    grads = dict(full_model.named_parameters())
    for name, p in model.named_parameters():
        if p.grad is not None:
            torch.testing.assert_close(p.grad, grads[name].grad, atol=1e-5, rtol=1e-4, msg=name)
    assert model.objects.category_embed.weight.grad.abs().sum() > 0
