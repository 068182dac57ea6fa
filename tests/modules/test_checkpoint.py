import json
from pathlib import Path

import pytest
import torch

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig


class _Tokenizer:
    def __init__(self, cfg):
        self.vocab_size, self.bor_id, self.eos_id = cfg.vocab_size, cfg.bor_id, cfg.eos_id

    def save(self, directory):
        Path(directory).mkdir(parents=True, exist_ok=True)
        (Path(directory) / "tokenizer.json").write_text("{}")


@pytest.mark.parametrize("tied", [True, False])
def test_round_trip_gives_identical_outputs(tmp_path, tied):
    cfg = OneTwoVLAConfig.tiny(tie_word_embeddings=tied, max_objects=4)
    model = OneTwoVLA(cfg).eval()
    model.set_normalization(
        {
            keys.STATE: {"mean": torch.arange(7.0), "std": torch.full((7,), 2.0)},
            keys.ACTION: {"mean": [0.5] * 7, "std": [3.0] * 7},
        }
    )
    model.save_pretrained(tmp_path, tokenizer=_Tokenizer(cfg))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json", "model.safetensors", "tokenizer"]
    assert json.loads((tmp_path / "config.json").read_text())["config"]["vocab_size"] == cfg.vocab_size
    loaded = OneTwoVLA.from_pretrained(tmp_path).eval()
    assert loaded.config == cfg
    assert (loaded.lm_head.weight is loaded.backbone.embed_tokens.weight) == tied
    td = cfg.fake_batch(2)
    noise = torch.randn(2, cfg.action_horizon, cfg.action_dim)
    with torch.no_grad():
        outs = []
        for m in (model, loaded):
            c = m.encode_prefix(td)
            outs.append(
                (
                    m.decision_logits(c),
                    m.generate_reasoning(c, 6).tokens,
                    m.sample_actions(c, td[keys.STATE], noise=noise),
                )
            )
    for a, b in zip(*outs):
        assert torch.equal(a, b)
    assert torch.equal(loaded.state_mean, torch.arange(7.0))


def test_mismatched_tokenizer_and_bad_directories_fail(tmp_path):
    cfg = OneTwoVLAConfig.tiny()
    model = OneTwoVLA(cfg)
    tok = _Tokenizer(cfg)
    tok.bor_id = 99
    with pytest.raises(ValueError, match="bor_id"):
        model.save_pretrained(tmp_path / "a", tokenizer=tok)
    with pytest.raises(FileNotFoundError, match="config.json"):
        OneTwoVLA.from_pretrained(tmp_path / "missing")
    model.save_pretrained(tmp_path / "b")
    payload = json.loads((tmp_path / "b" / "config.json").read_text())
    payload["config"]["backbone"]["width"] = 64
    (tmp_path / "b" / "config.json").write_text(json.dumps(payload))
    with pytest.raises((ValueError, RuntimeError)):
        OneTwoVLA.from_pretrained(tmp_path / "b")


def test_set_normalization_checks_shapes():
    model = OneTwoVLA(OneTwoVLAConfig.tiny())
    with pytest.raises(ValueError, match="expected 7"):
        model.set_normalization({keys.ACTION: {"mean": [0.0] * 3, "std": [1.0] * 3}})
    with pytest.raises(KeyError, match="std"):
        model.set_normalization({keys.STATE: {"mean": [0.0] * 7}})


def test_constant_dimension_is_only_shifted():
    model = OneTwoVLA(OneTwoVLAConfig.tiny())
    model.set_normalization({keys.ACTION: {"mean": [1.0] * 7, "std": [0.0] + [2.0] * 6}})
    x = torch.full((1, 1, 7), 3.0)
    assert model.normalize_action(x)[0, 0, 0] == 2.0
    torch.testing.assert_close(model.unnormalize_action(model.normalize_action(x)), x)
