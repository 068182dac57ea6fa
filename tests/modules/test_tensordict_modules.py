import pytest
import torch
from tensordict.nn import TensorDictSequential

from onetwovla.data import keys
from onetwovla.modules import (
    DECISION_LOGITS,
    DECISION_OUT,
    REASONING_LENGTHS,
    REASONING_TOKENS,
    ActionExpert,
    DecisionHead,
    OneTwoVLA,
    OneTwoVLAConfig,
    PrefixEncoder,
    Reasoner,
)


def _inference_td(cfg, B=2):
    td = cfg.fake_batch(B, seed=3)
    return td.select(keys.OBJECTS, keys.REF_OBJECTS, keys.STATE, keys.PREFIX_TOKENS, keys.PREFIX_MASK)


def test_modules_compose_into_one_control_step(model, cfg):
    td = _inference_td(cfg)
    step = TensorDictSequential(PrefixEncoder(model), DecisionHead(model))
    td = step(td)
    assert td[DECISION_LOGITS].shape == (2, 2)
    assert set(td[DECISION_OUT].tolist()) <= {keys.BOA, keys.BOR}
    td = Reasoner(model, max_new_tokens=5)(td)
    assert td[REASONING_TOKENS].shape[0] == 2 and td[REASONING_LENGTHS].max() <= 5
    td = ActionExpert(model, num_steps=3)(td)
    assert td[keys.ACTION].shape == (2, cfg.action_horizon, cfg.action_dim)
    with torch.no_grad():
        direct = model.decision_logits(model.encode_prefix(td))
    torch.testing.assert_close(td[DECISION_LOGITS], direct)


def test_sampled_decision_follows_logits(model, cfg):
    td = PrefixEncoder(model)(_inference_td(cfg, 1))
    td["cache", "hidden"] = td["cache", "hidden"] * 0  # logits 0, 0: both decisions possible
    head = DecisionHead(model, sample=True, generator=torch.Generator().manual_seed(0))
    seen = {int(head(td.clone())[DECISION_OUT]) for _ in range(30)}
    assert seen == {keys.BOA, keys.BOR}


@pytest.mark.parametrize(
    "module_cls, drop",
    [
        (PrefixEncoder, keys.PREFIX_MASK),
        (PrefixEncoder, keys.REF_OBJECTS),
        (DecisionHead, ("cache", "hidden")),
        (Reasoner, ("cache", "k")),
        (ActionExpert, keys.STATE),
        (ActionExpert, ("cache", "next_pos")),
    ],
)
def test_missing_key_is_named(model, cfg, module_cls, drop):
    td = PrefixEncoder(model)(_inference_td(cfg))
    module = module_cls(model)
    assert drop in module.in_keys
    td = td.exclude(drop)
    with pytest.raises(
        KeyError, match=str(drop[-1] if isinstance(drop, tuple) else drop).replace(".", r"\.")
    ):
        module(td)


def test_pixel_model_with_film_reads_the_instruction():
    cfg = OneTwoVLAConfig.tiny_pixels(num_cameras=2, image_size=32, max_objects=2)
    torch.manual_seed(0)
    model = OneTwoVLA(cfg).eval()
    for lin in model.vision.film_proj:  # non-trivial FiLM (it starts as the identity)
        torch.nn.init.normal_(lin.weight, std=0.5)
    td = cfg.fake_batch(2, seed=1)
    assert PrefixEncoder(model).in_keys[:2] == [keys.IMAGES, keys.REF_IMAGES]
    with torch.no_grad():
        embeds, pad, _ = model.embed_prefix(td)
        td2 = td.clone()
        td2[keys.PREFIX_TOKENS][:, 1] = 77
        embeds2, _, _ = model.embed_prefix(td2)
    n_img = 2 * 2 * 16  # then the text
    assert embeds.shape[1] == n_img + td[keys.PREFIX_TOKENS].shape[1] and pad[:, :n_img].all()
    assert not torch.allclose(embeds[:, :n_img], embeds2[:, :n_img])  # image tokens depend on the text
    bad = td.clone()
    bad[keys.IMAGES] = torch.zeros(2, 2, 3, 16, 16, dtype=torch.uint8)
    with pytest.raises(ValueError, match=r"observation\.images"):
        model.encode_prefix(bad)


def test_bad_object_rows_are_reported(model, cfg):
    td = cfg.fake_batch(2)
    td[keys.OBJECTS][0, 0, keys.OBJ_CATEGORY] = 1.5
    with pytest.raises(ValueError, match=r"observation\.objects"):
        model.encode_prefix(td)
