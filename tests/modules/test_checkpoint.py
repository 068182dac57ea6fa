import json
from pathlib import Path

import pytest
import torch

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig
from onetwovla.modules.objects import ObjectEncoder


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


def test_constant_state_dimension_is_only_shifted():
    model = OneTwoVLA(OneTwoVLAConfig.tiny())
    model.set_normalization({keys.STATE: {"mean": [1.0] * 7, "std": [0.0] + [2.0] * 6}})
    x = torch.full((1, 1, 7), 3.0)
    assert model.normalize_state(x)[0, 0, 0] == 2.0
    assert model.normalize_state(x)[0, 0, 1] == 1.0


def test_constant_action_dimension_unnormalises_to_its_value():
    """A dimension the demonstrations never move (rotation deltas of an expert that never turns)
    has target 0 after normalisation; a residual of the sampler there must not become a command."""
    model = OneTwoVLA(OneTwoVLAConfig.tiny())
    std = [0.01, 0.01, 0.01, 0.0, 0.0, 0.0, 0.04]
    model.set_normalization({keys.ACTION: {"mean": [0.0] * 6 + [0.04], "std": std}})
    demo = torch.tensor([[[0.02, -0.01, 0.0, 0.0, 0.0, 0.0, 0.08]]])
    assert model.normalize_action(demo)[0, 0, 3:6].abs().max() == 0.0
    residual = torch.full((1, 1, 7), 0.5)  # normalised units, as left by an imperfect flow
    raw = model.unnormalize_action(residual)
    assert raw[0, 0, 3:6].abs().max() < 1e-5  # radians: the gripper does not turn
    torch.testing.assert_close(raw[0, 0, :3], torch.full((3,), 0.005))
    torch.testing.assert_close(model.unnormalize_action(model.normalize_action(demo)), demo)


def test_object_features_are_standardised_and_optional_in_checkpoints(tmp_path):
    """Object-token features are standardised with the data's per-column stats (raw metres give a
    linear projection little to read); checkpoints without those stats still load (identity)."""
    cfg = OneTwoVLAConfig.tiny(obs_mode="objects")
    model = OneTwoVLA(cfg)
    n = cfg.object_dim - keys.OBJ_FEATURES
    mean, std = torch.full((n,), 0.1), torch.full((n,), 0.05)
    std[-1] = 0.0  # a constant column: shift only
    model.set_normalization({keys.OBJECTS: {"mean": mean, "std": std}})
    rows = torch.zeros(1, 2, cfg.object_dim)
    rows[0, 0, keys.OBJ_CATEGORY], rows[0, 0, keys.OBJ_VISIBLE] = 1.0, 1.0
    rows[0, 0, keys.OBJ_FEATURES :] = 0.15
    rows[0, 1, keys.OBJ_CATEGORY] = 1.0  # hidden: features must stay zero
    enc = model.objects
    w = enc.feature_proj.weight
    tokens, _ = enc(rows, 0)
    base = enc.category_embed.weight[1] + enc.frame_embed.weight[0] + enc.feature_proj.bias
    expect = torch.full((n,), 1.0)
    expect[-1] = 0.05
    torch.testing.assert_close(tokens[0, 0], base + enc.visible_embed.weight[1] + w @ expect)
    feats_hidden = (-mean / enc.feature_std) * 0.0
    torch.testing.assert_close(tokens[0, 1], base + enc.visible_embed.weight[0] + w @ feats_hidden)
    with pytest.raises(ValueError, match="object feature normalisation"):
        model.set_normalization({keys.OBJECTS: {"mean": [0.0], "std": [1.0]}})
    model.save_pretrained(tmp_path / "m")
    torch.testing.assert_close(OneTwoVLA.from_pretrained(tmp_path / "m").objects.feature_std, enc.feature_std)
    # a checkpoint written before the statistics existed
    from safetensors.torch import load_file, save_file

    w_path = tmp_path / "m" / "model.safetensors"
    new_keys = ("objects.feature_mean", "objects.feature_std")
    state = {k: v for k, v in load_file(str(w_path)).items() if k not in new_keys}
    save_file(state, str(w_path))
    old = OneTwoVLA.from_pretrained(tmp_path / "m")
    torch.testing.assert_close(old.objects.feature_std, torch.ones(n))


def test_object_category_norm_adds_the_features_standardised_per_category(tmp_path):
    """With ``object_category_norm`` a token adds ``category_proj`` of its features standardised by
    its own category's stats (set per category id; others stay identity); the stats are saved."""
    cfg = OneTwoVLAConfig.tiny(obs_mode="objects", object_category_norm=True)
    model = OneTwoVLA(cfg)
    n = cfg.object_dim - keys.OBJ_FEATURES
    stats = {
        "mean": torch.zeros(n),
        "std": torch.ones(n),
        "category_ids": torch.tensor([2]),
        "category_mean": torch.full((1, n), 0.3),
        "category_std": torch.full((1, n), 0.02),
    }
    model.set_normalization({keys.OBJECTS: stats})
    enc = model.objects
    rows = torch.zeros(1, 3, cfg.object_dim)
    rows[0, :, keys.OBJ_VISIBLE] = 1.0
    rows[0, 0, keys.OBJ_CATEGORY] = 2.0
    rows[0, 1, keys.OBJ_CATEGORY] = 1.0  # stats never set: identity
    rows[0, 2, keys.OBJ_CATEGORY] = 2.0
    rows[0, 2, keys.OBJ_VISIBLE] = 0.0  # hidden: zero
    rows[0, :, keys.OBJ_FEATURES :] = 0.32
    z = enc.category_features(rows, 0)
    torch.testing.assert_close(z[0, 0], torch.full((n,), 1.0))
    torch.testing.assert_close(z[0, 1], torch.full((n,), 0.32))
    torch.testing.assert_close(z[0, 2], torch.zeros(n))
    plain = OneTwoVLA(OneTwoVLAConfig.tiny(obs_mode="objects"))
    plain.objects.load_state_dict(
        {
            k: v
            for k, v in enc.state_dict().items()
            if not k.startswith(("category_mean", "category_std", "category_proj"))
        }
    )
    tokens, _ = enc(rows, 0)
    ref, _ = plain.objects(rows, 0)
    torch.testing.assert_close(tokens, ref + enc.category_proj(z))
    with pytest.raises(KeyError, match="category_ids"):
        model.set_normalization({keys.OBJECTS: {"mean": torch.zeros(n), "std": torch.ones(n)}})
    model.save_pretrained(tmp_path / "m")
    loaded = OneTwoVLA.from_pretrained(tmp_path / "m").objects
    torch.testing.assert_close(loaded.category_std, enc.category_std)


def test_object_near_features_resolve_centimetres_from_the_gripper(tmp_path):
    """With ``object_near_columns`` / ``object_near_scales`` a token adds ``near_proj`` of
    ``tanh(raw / s)`` of those columns at each scale: 0 for hidden rows and, in the reference rows,
    for the columns blanked there; a checkpoint rebuilds it from its config."""
    near, scales = (5, 6), (0.01, 0.1)
    cfg = OneTwoVLAConfig.tiny(
        obs_mode="objects", object_near_columns=near, object_near_scales=scales, reference_blank_columns=(6,)
    )
    model = OneTwoVLA(cfg)
    enc = model.objects
    rows = torch.zeros(1, 2, cfg.object_dim)
    rows[0, :, keys.OBJ_CATEGORY] = 1.0
    rows[0, 0, keys.OBJ_VISIBLE] = 1.0  # row 1 hidden
    rows[0, :, 5], rows[0, :, 6] = 0.02, -0.005
    z = enc.near_features(rows, 0)  # column-major: (col 5 at 1 cm, at 10 cm, col 6 at 1 cm, at 10 cm)
    want = torch.tanh(torch.tensor([2.0, 0.2, -0.5, -0.05]))
    torch.testing.assert_close(z[0, 0], want)
    torch.testing.assert_close(z[0, 1], torch.zeros(4))
    torch.testing.assert_close(enc.near_features(rows, 1)[0, 0], torch.cat([want[:2], torch.zeros(2)]))
    # a centimetre moves the 1 cm feature by far more than the standardised column moves
    moved = rows.clone()
    moved[0, 0, 5] += 0.01
    assert float(enc.near_features(moved, 0)[0, 0, 0] - z[0, 0, 0]) > 0.03
    plain = OneTwoVLA(OneTwoVLAConfig.tiny(obs_mode="objects", reference_blank_columns=(6,))).objects
    plain.load_state_dict({k: v for k, v in enc.state_dict().items() if not k.startswith("near_proj")})
    for frame in (0, 1):
        tokens, _ = enc(rows, frame)
        ref, _ = plain(rows, frame)
        torch.testing.assert_close(tokens, ref + enc.near_proj(enc.near_features(rows, frame)))
    model.save_pretrained(tmp_path / "m")
    loaded = OneTwoVLA.from_pretrained(tmp_path / "m")
    assert loaded.config.object_near_columns == near and loaded.config.object_near_scales == scales
    torch.testing.assert_close(loaded.objects(rows, 0)[0], enc(rows, 0)[0])
    with pytest.raises(RuntimeError, match="no near columns"):
        plain.near_features(rows, 0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(reference_blank=(1,)), r"reference_blank_columns \[1\] must be feature columns"),
        (
            dict(near_columns=(99,), near_scales=(0.01,)),
            r"object_near_columns \[99\] must be feature columns",
        ),
        (dict(near_columns=(5,)), "set both"),
        (dict(near_columns=(5,), near_scales=(-0.01,)), "scales positive"),
    ],
)
def test_object_encoder_built_directly_checks_its_columns(kwargs, match):
    """``ObjectEncoder`` checks its columns as ``OneTwoVLAConfig`` does (the same helpers), so a
    user building it directly gets the config's error, not an IndexError."""
    cfg = OneTwoVLAConfig.tiny(obs_mode="objects")
    with pytest.raises(ValueError, match=match):
        ObjectEncoder(cfg.object_dim, cfg.num_object_categories, 8, **kwargs)


def test_named_categories_embed_through_the_text_table(tmp_path):
    """With ``category_tokens`` an object token's category part is its name's mean token embedding
    (the prefix text's, scaled as Gemma scales it): a loss on object tokens trains the name's text
    embeddings, and a checkpoint rebuilds the table from its config."""
    cfg = OneTwoVLAConfig.tiny(max_objects=3, num_object_categories=3, category_tokens=((7, 8), (9,), ()))
    model = OneTwoVLA(cfg)
    assert not hasattr(model.objects, "category_embed")
    rows = torch.zeros(1, 3, cfg.object_dim)
    rows[0, :, keys.OBJ_CATEGORY] = torch.tensor([1.0, 2.0, 3.0])
    rows[0, :, keys.OBJ_VISIBLE] = 1.0
    enc = model.objects
    names = enc.name_embeddings(model.backbone.embed)
    tokens, mask = enc(rows, 0, name_embed=names)
    assert mask.all()
    emb = model.backbone.embed(torch.tensor([7, 8, 9]))
    rest = enc.visible_embed.weight[1] + enc.feature_proj.bias + enc.frame_embed.weight[0]
    torch.testing.assert_close(tokens[0, 0], emb[:2].mean(0) + rest)
    torch.testing.assert_close(tokens[0, 1], emb[2] + rest)
    torch.testing.assert_close(tokens[0, 2], rest)  # an unnamed category adds nothing
    with pytest.raises(ValueError, match="name_embed"):
        enc(rows, 0)
    tokens[0, 0].sum().backward()
    grad = model.backbone.embed_tokens.weight.grad
    assert grad[[7, 8]].abs().sum() > 0 and grad[9].abs().sum() == 0 and grad[10:].abs().sum() == 0

    model.eval().save_pretrained(tmp_path / "m")
    loaded = OneTwoVLA.from_pretrained(tmp_path / "m").eval()
    assert loaded.config.category_tokens == ((7, 8), (9,), ())
    td = cfg.fake_batch(2)
    with torch.no_grad():
        a, b = model.embed_prefix(td)[0], loaded.embed_prefix(td)[0]
    torch.testing.assert_close(a, b)


def test_object_mentions_mark_where_the_prefix_names_each_category(tmp_path):
    """``mention_tokens``: a token carries whether its category is named in the instruction line,
    first after it (the reasoning's target) or later; padding and unnamed categories read 0, and a
    checkpoint rebuilds the tables from its config."""
    from onetwovla.modules.objects import MENTION_CODES

    # names: category 1 = (7, 8), 2 = (9,), 3 unnamed, 4 = (8,) (a suffix of category 1's name)
    cfg = OneTwoVLAConfig.tiny(
        max_objects=4,
        num_object_categories=4,
        mention_tokens=((7, 8), (9,), (), (8,)),
        line_break_tokens=(20,),
    )
    model = OneTwoVLA(cfg)
    enc = model.objects
    text = torch.tensor(
        [
            [30, 9, 31, 20, 32, 7, 8, 33, 9, 0, 0],  # instruction names 2; after: 1, then 2 again
            [30, 31, 20, 9, 32, 7, 33, 8, 7, 8, 9],  # after: 2 first, then 1 (7 8 at 8-9); 7 alone is not 1
            [30, 7, 8, 31, 32, 33, 34, 35, 36, 37, 38],  # no line break: all in the instruction
        ]
    )
    mask = torch.ones_like(text, dtype=torch.bool)
    mask[0, 9:] = False
    codes = enc.mention_codes(text, mask)
    # columns: row 0 (empty), categories 1..4
    assert codes.tolist() == [
        [0, 1, 5, 0, 2],  # 1 first after the break (at 5); 4's name (8) at 6 and 2 at 8 come later
        [0, 2, 1, 0, 2],
        [0, 3, 0, 0, 3],
    ]
    assert MENTION_CODES[5] == "in the instruction, later after it"
    masked = enc.mention_codes(text, mask & (torch.arange(11) < 6))  # 1's name cut at its second id
    assert masked[0].tolist() == [0, 0, 3, 0, 0]

    rows = torch.zeros(3, 4, cfg.object_dim)
    rows[:, :, keys.OBJ_CATEGORY] = torch.tensor([1.0, 2.0, 3.0, 0.0])
    rows[:, :, keys.OBJ_VISIBLE] = 1.0
    plain, _ = enc(rows, 0, mentions=torch.zeros_like(codes))
    marked, _ = enc(rows, 0, mentions=codes)
    diff = marked - plain
    torch.testing.assert_close(diff[0, 0], enc.mention_embed.weight[1] - enc.mention_embed.weight[0])
    torch.testing.assert_close(diff[1, 1], enc.mention_embed.weight[1] - enc.mention_embed.weight[0])
    torch.testing.assert_close(diff[:, 2], torch.zeros_like(diff[:, 2]))  # unnamed category
    with pytest.raises(ValueError, match="mentions"):
        enc(rows, 0)

    td = cfg.fake_batch(2)
    model.eval().save_pretrained(tmp_path / "m")
    loaded = OneTwoVLA.from_pretrained(tmp_path / "m").eval()
    assert loaded.config.mention_tokens == ((7, 8), (9,), (), (8,))
    assert loaded.config.line_break_tokens == (20,)
    with torch.no_grad():
        torch.testing.assert_close(model.embed_prefix(td)[0], loaded.embed_prefix(td)[0])
