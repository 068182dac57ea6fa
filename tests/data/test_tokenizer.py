import json

import numpy as np
import pytest

from onetwovla.data.synthetic import long_horizon_annotation
from onetwovla.data.tokenizer import BOA, BOR, EOP, SPECIAL_TOKENS, OneTwoTokenizer

CORPUS = [
    "Instruction: Put the red cube in the bowl.",
    "Scene description: The red cube is left of the bowl.\n"
    "Plan: 1. Pick up the red cube. 2. Put it in the bowl.",
    "What I have done: Nothing.\nNow I need to: Pick up the red cube.",
] * 5


@pytest.fixture(scope="module")
def tok():
    return OneTwoTokenizer.build(CORPUS, vocab_size=400)


def test_special_ids_and_vocab(tok):
    ids = [tok.pad_id, tok.bos_id, tok.eos_id, tok.eop_id, tok.bor_id, tok.boa_id]
    assert ids == list(range(6))
    assert 262 <= tok.vocab_size <= 400


@pytest.mark.parametrize(
    "text",
    ["Pick up the red cube.", "unseen wörds: ½ 🍅 zebra\n  tabs\tok", "", "[BOR] is text here", "  leading"],
)
def test_round_trip_any_text(tok, text):
    ids = tok.encode(text)
    assert all(0 <= i < tok.vocab_size for i in ids)
    assert not set(ids) & set(range(6))
    assert tok.decode(ids) == text


def test_prefix_and_suffix_layout(tok):
    tokens, mask = tok.encode_prefix("Instruction: Go.", max_len=32)
    n = int(mask.sum())
    assert tokens[0] == tok.bos_id and tokens[n - 1] == tok.eop_id and (tokens[n:] == tok.pad_id).all()
    tokens, mask = tok.encode_prefix("word " * 100, max_len=16)
    assert mask.all() and tokens[-1] == tok.eop_id and tokens[0] == tok.bos_id
    s, m, r = tok.encode_suffix(tok.bor_id, "Now I need to: go.", max_len=40)
    n = int(m.sum())
    assert s[0] == tok.bor_id and s[n - 1] == tok.eos_id
    assert not r[0] and r[1:n].all() and not r[n:].any()
    assert tok.decode(s[1:]) == "Now I need to: go."
    s, m, r = tok.encode_suffix(tok.boa_id, None, max_len=8)
    assert s[0] == tok.boa_id and m.sum() == 1 and not r.any()


def test_save_load_round_trip(tok, tmp_path):
    tok.save(tmp_path / "tok")
    assert (tmp_path / "tok" / "tokenizer.json").exists()
    back = OneTwoTokenizer.load(tmp_path / "tok")
    assert back.special_ids == tok.special_ids
    text = long_horizon_annotation().intervals[2].updated.render()
    assert back.encode(text) == tok.encode(text) and back.decode(back.encode(text)) == text
    # a plain transformers user can open it
    from transformers import AutoTokenizer

    plain = AutoTokenizer.from_pretrained(str(tmp_path / "tok"), local_files_only=True)
    assert plain.convert_tokens_to_ids("[BOR]") == tok.bor_id


NAMED = [
    "I need to pick up the black mouse, which is to the left of the blue cube.",
    "Pick up the black mouse.",
    "Hand me the blue cube, then the black mouse.",
] * 6


def test_isolated_names_encode_alike_inside_sentences(tmp_path):
    """Merging across words joins a name to its neighbours ("the black mouse,"); with the names
    isolated it encodes to the same ids alone and in any sentence, and the tokenizer keeps that
    when saved."""
    from onetwovla.train.phrase_tokenizer import build_phrase_tokenizer

    merged = build_phrase_tokenizer(NAMED, vocab_size=400)
    with pytest.raises(ValueError, match="'black mouse'.*isolate"):
        merged.name_ids("black mouse")
    tok = build_phrase_tokenizer(NAMED, vocab_size=400, isolate=["black mouse", "blue cube", "cube"])
    mouse, cube = tok.name_ids("black mouse"), tok.name_ids("blue cube")
    for text in NAMED[:3]:
        ids = tok.encode(text)
        assert tok.decode(ids) == text
        windows = {tuple(ids[i : i + len(mouse)]) for i in range(len(ids))}
        assert tuple(mouse) in windows
    assert tuple(cube) != tuple(tok.encode("cube"))  # the longer name wins over the one inside it
    tok.save(tmp_path / "tok")
    back = OneTwoTokenizer.load(tmp_path / "tok")
    assert back.name_ids("black mouse") == mouse and back.encode(NAMED[2]) == tok.encode(NAMED[2])


def _foreign_dir(tmp_path, extra_tokens):
    """A tokenizer directory that knows nothing of our special tokens (like a user's PaliGemma)."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {"<pad>": 0, "<eos>": 1, "<bos>": 2, "<unk>": 3, "go": 4, "red": 5}
    for t in extra_tokens:
        vocab[t] = len(vocab)
    t = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    t.pre_tokenizer = pre_tokenizers.Whitespace()
    hf = PreTrainedTokenizerFast(
        tokenizer_object=t, bos_token="<bos>", eos_token="<eos>", pad_token="<pad>", unk_token="<unk>"
    )
    d = tmp_path / "foreign"
    hf.save_pretrained(str(d))
    return d


def test_adapter_maps_paligemma_location_tokens(tmp_path):
    d = _foreign_dir(tmp_path, ["<loc1020>", "<loc1021>", "<loc1022>"])
    tok = OneTwoTokenizer.from_pretrained_dir(d)
    assert (tok.pad_id, tok.eos_id, tok.bos_id) == (0, 1, 2)
    assert (tok.bor_id, tok.boa_id, tok.eop_id) == (6, 7, 8)
    assert tok.vocab_size == 9  # no resize
    assert tok.encode("go red") == [4, 5]
    tok.save(tmp_path / "saved")
    assert OneTwoTokenizer.load(tmp_path / "saved").special_ids == tok.special_ids


def test_adapter_explicit_ids_and_errors(tmp_path):
    d = _foreign_dir(tmp_path, [])
    with pytest.raises(ValueError, match=r"no id for \[EOP\]|no id for \[BOR\]"):
        OneTwoTokenizer.from_pretrained_dir(d)
    tok = OneTwoTokenizer.from_pretrained_dir(d, special_ids={BOR: 3, BOA: 4, EOP: 5})
    assert (tok.bor_id, tok.boa_id, tok.eop_id) == (3, 4, 5)
    grown = OneTwoTokenizer.from_pretrained_dir(d, add_missing=True)
    assert grown.vocab_size == 9 and len({grown.bor_id, grown.boa_id, grown.eop_id}) == 3
    with pytest.raises(ValueError, match="distinct"):
        OneTwoTokenizer.from_pretrained_dir(d, special_ids={BOR: 3, BOA: 3, EOP: 5})
    with pytest.raises(ValueError, match="outside the vocabulary"):
        OneTwoTokenizer.from_pretrained_dir(d, special_ids={BOR: 300, BOA: 4, EOP: 5})
    with pytest.raises(FileNotFoundError):
        OneTwoTokenizer.load(tmp_path / "nowhere")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "onetwovla_tokenizer.json").write_text(json.dumps({"x": 1}))
    with pytest.raises(ValueError, match="onetwovla_tokenizer.json"):
        OneTwoTokenizer.load(tmp_path / "broken")


def test_specials_constant():
    assert SPECIAL_TOKENS[4:] == (BOR, BOA) and EOP in SPECIAL_TOKENS
    assert np.dtype(np.int64)
