"""The training forward computes the backbone's last layer only for the rows it reads."""

import torch

from onetwovla.data import keys
from onetwovla.modules.model import _last_true


def test_pruned_last_layer_equals_full_forward(model, cfg):
    batch = cfg.fake_batch(batch_size=3, prefix_len=14, suffix_len=9, seed=3)
    # ragged prefixes: padding inside the batch must not move the kept [EOP] row
    batch[keys.PREFIX_MASK][0, 10:] = False
    batch[keys.PREFIX_MASK][2, 6:] = False
    embeds, pad, last = model.embed_prefix(batch)
    s_tok, s_mask = batch[keys.SUFFIX_TOKENS], batch[keys.SUFFIX_MASK].bool()
    state = model.normalize_state(batch[keys.STATE].float())
    actions = model.normalize_action(batch[keys.ACTION].float())
    time = torch.full((3,), 0.3)
    expert = model.flow.embed(state, 0.3 * torch.randn_like(actions) + 0.7 * actions, time)
    with torch.no_grad():
        full_p, full_s, full_e = model._joint(embeds, pad, s_tok, s_mask, expert)
        kept_p, kept_s, kept_e = model._joint(embeds, pad, s_tok, s_mask, expert, prefix_rows=last[:, None])
    assert kept_p.shape == (3, 1, full_p.shape[-1])
    torch.testing.assert_close(kept_p[:, 0], full_p[torch.arange(3), last], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(kept_s, full_s, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(kept_e, full_e, atol=1e-5, rtol=1e-5)
    assert torch.equal(last, _last_true(pad))
