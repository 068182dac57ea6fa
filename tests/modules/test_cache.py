"""The prefix cache: cached decoding and denoising equal full recomputation.

Tolerance: 1e-5 absolute on float32 logits/actions (different kernel shapes reorder sums).
"""

import torch

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig
from onetwovla.modules.model import OUT_DECISION_LOGITS, OUT_SUFFIX_HIDDEN, sample_from_logits

ATOL = 1e-5


def test_cached_decision_equals_training_forward(model, cfg):
    td = cfg.fake_batch(4, seed=2)
    with torch.no_grad():
        cache = model.encode_prefix(td)
        full = model(td)
    torch.testing.assert_close(model.decision_logits(cache), full[OUT_DECISION_LOGITS], rtol=0, atol=ATOL)


def test_cached_greedy_decoding_equals_recompute(model, cfg):
    td = cfg.fake_batch(3, seed=3)
    with torch.no_grad():
        cache = model.encode_prefix(td)
        fast = model.generate_reasoning(cache, max_new_tokens=12, stop_at_eos=False)
        slow = model.generate_reasoning(cache, max_new_tokens=12, stop_at_eos=False, use_cache=False)
    assert torch.equal(fast.tokens, slow.tokens) and torch.equal(fast.lengths, slow.lengths)
    assert fast.tokens.shape == (3, 12)
    assert len(set(fast.tokens.flatten().tolist())) > 3  # a non-degenerate sequence

    # teacher-forced training forward over [BOR] + decoded tokens gives the same logits chain
    suffix = torch.cat([torch.full((3, 1), cfg.bor_id), fast.tokens], dim=1)
    td_tf = td.clone()
    td_tf[keys.SUFFIX_TOKENS] = suffix
    td_tf[keys.SUFFIX_MASK] = torch.ones_like(suffix, dtype=torch.bool)
    del td_tf[keys.ACTION]
    with torch.no_grad():
        logits = model.lm_head(model(td_tf)[OUT_SUFFIX_HIDDEN])  # (B, 13, V)
    assert torch.equal(logits[:, :-1].argmax(-1), fast.tokens)


def test_cached_step_logits_match_recompute_within_tolerance(model, cfg):
    from onetwovla.modules.backbone import mixture_forward
    from onetwovla.modules.cache import GrowingKV

    td = cfg.fake_batch(2, seed=4)
    ids = torch.randint(6, cfg.vocab_size, (2, 6))
    with torch.no_grad():
        cache = model.encode_prefix(td)
        kv = GrowingKV(cache, 6)
        cached = []
        for j in range(6):
            mask = kv.key_mask(1)[:, None, :]
            (h,) = mixture_forward(
                [model.backbone],
                [model.backbone.embed(ids[:, j : j + 1])],
                [(cache.next_pos + j)[:, None]],
                mask,
                kv,
            )
            kv.advance()
            cached.append(model.lm_head(h[:, -1]))
        _, suffix_out, _ = model._joint(cache.embeds, cache.mask, ids, torch.ones_like(ids, dtype=torch.bool))
        full = model.lm_head(suffix_out)
    torch.testing.assert_close(torch.stack(cached, 1), full, rtol=0, atol=ATOL)


def test_sampled_decoding_is_reproducible_and_cache_independent(model, cfg):
    td = cfg.fake_batch(2, seed=5)
    with torch.no_grad():
        cache = model.encode_prefix(td)
        a = model.generate_reasoning(
            cache,
            10,
            temperature=1.0,
            top_p=0.9,
            generator=torch.Generator().manual_seed(7),
            stop_at_eos=False,
        )
        b = model.generate_reasoning(
            cache,
            10,
            temperature=1.0,
            top_p=0.9,
            use_cache=False,
            generator=torch.Generator().manual_seed(7),
            stop_at_eos=False,
        )
    assert torch.equal(a.tokens, b.tokens)


def test_decoding_stops_at_eos_per_sample(model, cfg):
    td = cfg.fake_batch(2, seed=6)
    with torch.no_grad():
        cache = model.encode_prefix(td)
        ref = model.generate_reasoning(cache, 8, stop_at_eos=False)
        # make the 3rd token of sample 0 an [EOS] by swapping the LM-head rows of that token and EOS
        tok = int(ref.tokens[0, 2])
        w = model.lm_head.weight
        w[[tok, cfg.eos_id]] = w[[cfg.eos_id, tok]]
        out = model.generate_reasoning(cache, 8)
        w[[tok, cfg.eos_id]] = w[[cfg.eos_id, tok]]
    assert out.lengths[0] == 2
    assert (out.tokens[0, 2:] == cfg.pad_id).all()
    assert torch.equal(out.tokens[0, :2], ref.tokens[0, :2])


def test_top_p_and_greedy_sampling():
    logits = torch.tensor([[0.0, 5.0, 1.0, 4.9]])
    assert sample_from_logits(logits).item() == 1
    g = torch.Generator().manual_seed(0)
    draws = {sample_from_logits(logits, 1.0, 0.9, g).item() for _ in range(50)}
    assert draws == {1, 3}  # the nucleus of mass 0.9 holds the two large logits only
    draws = {sample_from_logits(logits, 1.0, 0.01, g).item() for _ in range(20)}
    assert draws == {1}


def test_cached_and_uncached_action_chunks_agree(model, cfg):
    td = cfg.fake_batch(3, seed=7)
    noise = torch.randn(3, cfg.action_horizon, cfg.action_dim)
    with torch.no_grad():
        cache = model.encode_prefix(td)
        fast = model.sample_actions(cache, td[keys.STATE], num_steps=5, noise=noise)
        model.generate_reasoning(cache, 5)  # decoding must not modify the cache
        again = model.sample_actions(cache, td[keys.STATE], num_steps=5, noise=noise)
        slow = model.sample_actions(cache, td[keys.STATE], num_steps=5, noise=noise, use_cache=False)
    assert fast.shape == (3, cfg.action_horizon, cfg.action_dim)
    assert torch.equal(fast, again)
    torch.testing.assert_close(fast, slow, rtol=0, atol=ATOL)


def test_actions_are_returned_in_raw_units(model, cfg):
    td = cfg.fake_batch(2, seed=8)
    noise = torch.randn(2, cfg.action_horizon, cfg.action_dim)
    with torch.no_grad():
        cache = model.encode_prefix(td)
        base = model.sample_actions(cache, td[keys.STATE], noise=noise)
        model.set_normalization({keys.ACTION: {"mean": [1.0] * 7, "std": [2.0] * 7}})
        scaled = model.sample_actions(cache, td[keys.STATE], noise=noise)
    torch.testing.assert_close(scaled, base * 2.0 + 1.0)


def test_slot_positions_keep_the_suffix_in_place_whatever_the_prefix_holds():
    """``positions="slots"``: hiding object rows or lengthening the text moves no later token, so the
    state/action tokens keep their distance to every observation slot; ``"packed"`` (pi0) shifts them."""
    starts = {}
    for mode in ("packed", "slots"):
        cfg = OneTwoVLAConfig.tiny(max_objects=4, positions=mode)
        model = OneTwoVLA(cfg).eval()
        td = cfg.fake_batch(4, seed=7)
        with torch.no_grad():
            cache = model.encode_prefix(td)
        starts[mode] = cache.next_pos
        if mode == "slots":
            assert cache.next_pos.tolist() == [cfg.num_obs_tokens + cfg.max_prefix_len] * 4
            pos, _ = model.positions(cache.mask)
            assert pos[0].tolist() == list(range(cache.mask.shape[1]))
    # fake_batch varies visible rows and text lengths per sample
    assert len(set(starts["packed"].tolist())) > 1
