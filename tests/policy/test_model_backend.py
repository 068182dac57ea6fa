"""The policies on a real (randomly initialised) tiny OneTwoVLA: prefix building, KV-cache subsets."""

from functools import partial

import pytest
import torch
from fake_env import D_OBJ, FakeTask, K
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig
from onetwovla.policy import ModelBackend, OneTwoPolicy, PolicyConfig, StateLayout
from onetwovla.policy import layout as L
from onetwovla.policy.backend import subset_cache
from onetwovla.policy.env import make_env
from onetwovla.train.phrase_tokenizer import build_phrase_tokenizer


def _backend(**overrides):
    tok = build_phrase_tokenizer(
        ["Instruction: Reach 1.0.", "Scene description: A goal.", "Human: Hurry up."], 300
    )
    cfg = OneTwoVLAConfig.tiny(
        max_objects=K, object_dim=D_OBJ, action_horizon=4, num_object_categories=4, **overrides
    ).with_tokenizer(tok)
    torch.manual_seed(0)
    return ModelBackend(OneTwoVLA(cfg), tok, max_reasoning_tokens=6)


def test_cache_subset_matches_encoding_the_subset():
    be = _backend()
    lay = StateLayout(max_objects=K, object_dim=D_OBJ, action_horizon=4, ensemble_slots=1)
    from onetwovla.policy.backend import ObsBatch

    objects = torch.randn(3, K, D_OBJ)
    objects[..., 0], objects[..., 1] = torch.tensor([1.0, 2.0, 0.0, 3.0]), 1.0  # category ids, visible
    obs = ObsBatch(state=torch.randn(3, 3, 7), objects=objects, ref_objects=objects.flip(0))
    texts = ["Instruction: Reach 1.0.", "Instruction: Reach 1.0.\nHuman: Hurry up.", "Instruction: x"]
    cache, n_in = be.encode(obs, texts)
    idx = torch.tensor([2, 0])
    sub = subset_cache(cache, idx)
    ref, _ = be.encode(obs.index(idx), [texts[2], texts[0]])
    # the subset keeps the full batch's padding; compare on the real keys
    for a, b in ((sub.hidden, ref.hidden),):
        assert torch.allclose(a, b, atol=1e-5)
    noise = torch.zeros(2, 4, 7)
    a1 = be.model.sample_actions(sub, obs.state[idx], noise=noise)
    a2 = be.model.sample_actions(ref, obs.state[idx], noise=noise)
    assert torch.allclose(a1, a2, atol=1e-4)
    assert lay.action_horizon == be.action_horizon


def test_the_backends_decision_reads_the_observed_state_with_decision_state():
    be = _backend(decision_state=True)
    with torch.no_grad():
        be.model.decision_state[-1].weight.normal_(std=0.5)  # as after training
    from onetwovla.policy.backend import ObsBatch

    objects = torch.randn(2, K, D_OBJ)
    objects[..., 0], objects[..., 1] = torch.tensor([1.0, 2.0, 0.0, 3.0]), 1.0
    state = torch.randn(2, 3, 7)
    texts = ["Instruction: Reach 1.0."] * 2
    closed = state.clone()
    closed[:, -1, -1] += 3.0  # the gripper opening of s_t
    logits = [
        be.model.decision_logits(be.encode(ObsBatch(state=s, objects=objects, ref_objects=objects), texts)[0])
        for s in (state, closed)
    ]
    assert (logits[0] - logits[1]).abs().min() > 1e-3
    # the subset of a cache keeps each sample's own decision feature
    cache, _ = be.encode(ObsBatch(state=state, objects=objects, ref_objects=objects), texts)
    sub = subset_cache(cache, torch.tensor([1]))
    torch.testing.assert_close(be.model.decision_logits(sub), logits[0][1:], rtol=0, atol=1e-6)


def test_real_model_policy_in_collector_with_mixed_decisions():
    be = _backend()
    be.decide = lambda cache: torch.full((cache.batch_size,), keys.BOA)  # only the forced reasoning
    lay = StateLayout(max_objects=K, object_dim=D_OBJ, action_horizon=4, ensemble_slots=1)
    env = SerialEnv(
        2, [partial(make_env, partial(FakeTask, horizon=h), lay, seeds=[s]) for h, s in ((5, 1), (40, 2))]
    )
    pol = OneTwoPolicy(be, PolicyConfig(replan_every=4, state_offsets=(5, 1, 0)), lay)
    coll = Collector(env, pol, frames_per_batch=24, total_frames=24, auto_register_policy_transforms=False)
    (batch,) = list(coll)
    coll.shutdown()
    dec = batch[L.DECISION]
    # env 0 restarts at step 5 and 10 with forced reasoning while env 1 acts at the same query steps
    assert dec[0, 5] == keys.BOR and dec[1, 5] == keys.BOA
    assert torch.isfinite(batch["action"]).all()
    # six random tokens do not parse: R stays empty, the calls are counted
    assert batch["next", L.NUM_UNPARSEABLE][0, 4] == 1 and batch["next", L.REASONING_LEN].max() == 0


def test_noise_scale_scales_the_flow_samplers_starting_noise():
    from onetwovla.policy.backend import ObsBatch

    be = _backend()
    objects = torch.randn(2, K, D_OBJ)
    objects[..., 0], objects[..., 1] = torch.tensor([1.0, 2.0, 0.0, 3.0]), 1.0
    obs = ObsBatch(state=torch.randn(2, 3, 7), objects=objects, ref_objects=objects)
    cache, _ = be.encode(obs, ["Instruction: Reach 1.0."] * 2)
    shape = (2, 4, 7)
    # scale 0: one deterministic chunk, the flow integrated from zero noise
    be.noise_scale, be.generator = 0.0, torch.Generator().manual_seed(1)
    a0 = be.act(cache, obs.state)
    be.generator = torch.Generator().manual_seed(2)
    assert torch.equal(a0, be.act(cache, obs.state))
    assert torch.allclose(a0, be.model.sample_actions(cache, obs.state, noise=torch.zeros(shape)), atol=1e-6)
    # scale 0.5: the generator's draw, halved
    be.noise_scale, be.generator = 0.5, torch.Generator().manual_seed(3)
    a_half = be.act(cache, obs.state)
    ref = be.model.sample_actions(
        cache, obs.state, noise=0.5 * torch.randn(shape, generator=torch.Generator().manual_seed(3))
    )
    assert torch.allclose(a_half, ref, atol=1e-6) and not torch.allclose(a_half, a0, atol=1e-3)
    # scale 1 keeps the model's own sampling (same draw as before the option existed)
    be.noise_scale, be.generator = 1.0, torch.Generator().manual_seed(4)
    a1 = be.act(cache, obs.state)
    ref1 = be.model.sample_actions(cache, obs.state, generator=torch.Generator().manual_seed(4))
    assert torch.equal(a1, ref1)
    with pytest.raises(ValueError, match="noise_scale"):
        ModelBackend(be.model, be.tok, noise_scale=-1.0)
    # one scale per row: row 0 from zero noise, row 1 from the generator's unit draw
    be.generator = torch.Generator().manual_seed(5)
    mixed = be.act(cache, obs.state, noise_scale=torch.tensor([0.0, 1.0]))
    draw = torch.randn(shape, generator=torch.Generator().manual_seed(5))
    draw[0] = 0.0
    assert torch.allclose(mixed, be.model.sample_actions(cache, obs.state, noise=draw), atol=1e-6)
    assert torch.allclose(mixed[0], a0[0], atol=1e-6)
