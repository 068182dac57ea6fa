import dataclasses
import json

import pytest
import torch

from onetwovla.data import keys
from onetwovla.modules import GemmaConfig, OneTwoVLA, OneTwoVLAConfig, VisionConfig, pi0_parameter_name


def test_tiny_size_is_between_one_and_five_million():
    n = OneTwoVLA(OneTwoVLAConfig.tiny()).num_parameters()
    assert 1_000_000 <= n <= 5_000_000
    n_pix = OneTwoVLA(OneTwoVLAConfig.tiny_pixels()).num_parameters()
    assert 1_000_000 <= n_pix <= 5_000_000


def test_pi0_shape_on_meta_device():
    cfg = OneTwoVLAConfig.pi0()
    with torch.device("meta"):
        model = OneTwoVLA(cfg)
    n = model.num_parameters()
    assert 3.1e9 < n < 3.4e9  # PaliGemma 3B (SigLIP so400m + Gemma 2B) + Gemma 300M expert
    layer = model.backbone.layers[0].self_attn
    assert tuple(layer.q_proj.weight.shape) == (8 * 256, 2048)
    assert tuple(layer.k_proj.weight.shape) == (256, 2048)
    assert tuple(model.expert.layers[0].mlp.gate_proj.weight.shape) == (4096, 1024)
    assert tuple(model.backbone.embed_tokens.weight.shape) == (257152, 2048)
    assert cfg.num_obs_tokens == 2 * 2 * 256
    assert (
        pi0_parameter_name("backbone.layers.3.self_attn.q_proj.weight")
        == "paligemma_with_expert.paligemma.model.language_model.layers.3.self_attn.q_proj.weight"
    )
    assert pi0_parameter_name("flow.action_in_proj.weight") == "action_in_proj.weight"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(obs_mode="voxels"), "obs_mode"),
        (dict(expert=GemmaConfig(64, 3, 256, 4, 1, 32)), "same number of layers"),
        (dict(expert=GemmaConfig(64, 4, 256, 2, 1, 32)), "concatenated"),
        (dict(bor_id=2), "distinct"),
        (dict(boa_id=600), "vocab_size"),
        (dict(object_dim=2), "at least one feature"),
        (dict(reference_blank_columns=(1,)), "feature columns"),
        (dict(object_near_columns=(1,), object_near_scales=(0.02,)), "feature columns"),
        (dict(object_near_columns=(5,)), "set both"),
        (dict(object_near_columns=(5,), object_near_scales=(0.0,)), "scales positive"),
        (dict(num_object_categories=3, category_tokens=((7,), (8,))), "one name per category"),
        (dict(num_object_categories=2, category_tokens=((7,), (512,))), r"category 2\): \[512\]"),
        (dict(num_cameras=3), "cameras"),
        (dict(time_scale=0.9, time_offset=0.2), "flow times"),
    ],
)
def test_config_checks_explain_themselves(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OneTwoVLAConfig.tiny(**kwargs)


def test_gemma_and_vision_checks():
    with pytest.raises(ValueError, match="multiple of num_kv_heads"):
        GemmaConfig(64, 2, 128, 3, 2, 16)
    with pytest.raises(ValueError, match="cnn"):
        VisionConfig(kind="siglip", film=True)


def test_config_json_round_trip():
    cfg = OneTwoVLAConfig.tiny_pixels(num_cameras=1)
    back = OneTwoVLAConfig.from_dict(dataclasses.asdict(cfg))
    assert back == cfg
    named = OneTwoVLAConfig.tiny(num_object_categories=3, category_tokens=((7, 8), (), (9,)))
    assert OneTwoVLAConfig.from_dict(json.loads(named.to_json())) == named  # JSON lists back to tuples
    with pytest.raises(ValueError, match="unknown"):
        OneTwoVLAConfig.from_dict({**cfg.to_dict(), "colour": 1})


@pytest.mark.parametrize("obs_mode", ["objects", "pixels", "both"])
def test_fake_batch_matches_spec(obs_mode):
    cfg = OneTwoVLAConfig.tiny(obs_mode=obs_mode)
    spec = cfg.inputs_spec(3, 10, 7)
    td = cfg.fake_batch(3, 10, 7)
    assert set(spec) == set(td.keys(True, True))
    for key, (shape, dtype) in spec.items():
        assert tuple(td[key].shape) == shape and td[key].dtype == dtype, key
    assert (td[keys.PREFIX_TOKENS][:, 0] == cfg.bos_id).all()
    assert not td[keys.REASONING_MASK][:, 0].any()


def test_with_tokenizer_copies_vocab_and_special_ids():
    class Tok:
        vocab_size, pad_id, bos_id, eos_id, eop_id, bor_id, boa_id = 300, 5, 4, 3, 2, 1, 0

    cfg = OneTwoVLAConfig.tiny().with_tokenizer(Tok())
    assert cfg.vocab_size == 300 and cfg.special_ids == dict(pad=5, bos=4, eos=3, eop=2, bor=1, boa=0)
    with pytest.raises(AttributeError, match="eop_id"):
        OneTwoVLAConfig.tiny().with_tokenizer(type("T", (), {"vocab_size": 9})())
