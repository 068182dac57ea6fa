"""Text tokenizer with the decision tokens of OneTwoVLA (paper Sec. 3.1).

Special tokens: ``[BOR]`` (begin of reasoning), ``[BOA]`` (begin of action), ``[EOS]`` (end of
reasoning), ``[EOP]`` (end of prefix: the decision is predicted at this position), ``[PAD]`` and
``[BOS]``. Sequences are laid out as::

    prefix:  [BOS] instruction / interaction / R [EOP] [PAD]...
    suffix:  [BOR] reasoning [EOS] [PAD]...        or     [BOA] [PAD]...

Two ways to get one:

* ``OneTwoTokenizer.build(corpus, vocab_size)`` trains a small byte-level BPE (every byte is in the
  alphabet, so unseen words still encode) for the small models trained here; ``save(dir)`` writes a
  standard ``transformers`` tokenizer directory (``tokenizer.json`` + configs) that
  ``PreTrainedTokenizerFast.from_pretrained`` opens, plus ``onetwovla_tokenizer.json`` naming the
  special ids.
* ``OneTwoTokenizer.from_pretrained_dir(dir)`` adapts a tokenizer a user already has (e.g.
  PaliGemma's) without resizing its vocabulary: like the authors' code it maps ``[BOR]``, ``[BOA]``
  and ``[EOP]`` onto existing ids (PaliGemma's ``<loc1020>``..``<loc1022>``, i.e. ids 257020-257022)
  and uses the tokenizer's own BOS/EOS/PAD.

>>> tok = OneTwoTokenizer.build(["pick up the red cube"], vocab_size=300)
>>> tok.decode(tok.encode("pick up the green cube"))
'pick up the green cube'
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

PAD, BOS, EOS, EOP, BOR, BOA = "[PAD]", "[BOS]", "[EOS]", "[EOP]", "[BOR]", "[BOA]"
SPECIAL_TOKENS: tuple[str, ...] = (PAD, BOS, EOS, EOP, BOR, BOA)
META_FILE = "onetwovla_tokenizer.json"
# The authors reuse three PaliGemma location tokens for the decision / end-of-prefix tokens.
PALIGEMMA_IDS = {BOR: 257020, BOA: 257021, EOP: 257022}
PALIGEMMA_TOKENS = {BOR: "<loc1020>", BOA: "<loc1021>", EOP: "<loc1022>"}


class OneTwoTokenizer:
    """A ``transformers`` fast tokenizer plus the ids of the six special tokens."""

    def __init__(self, hf_tokenizer, special_ids: Mapping[str, int], source: str = "built"):
        missing = [t for t in SPECIAL_TOKENS if t not in special_ids]
        if missing:
            raise ValueError(f"tokenizer: special ids missing for {missing}")
        ids = [int(special_ids[t]) for t in SPECIAL_TOKENS]
        decision = [int(special_ids[t]) for t in (BOR, BOA, EOP, EOS)]
        if len(set(decision)) != len(decision):
            raise ValueError(f"tokenizer: [BOR], [BOA], [EOP], [EOS] must have distinct ids, got {decision}")
        self.hf = hf_tokenizer
        self.source = source
        self.special_ids = {t: int(special_ids[t]) for t in SPECIAL_TOKENS}
        self.pad_id, self.bos_id, self.eos_id, self.eop_id, self.bor_id, self.boa_id = ids
        n = len(hf_tokenizer)
        bad = {t: i for t, i in self.special_ids.items() if not 0 <= i < n}
        if bad:
            raise ValueError(f"tokenizer: special ids {bad} are outside the vocabulary of size {n}")
        self._special_set = frozenset(ids)

    # ------------------------------------------------------------------ properties
    @property
    def vocab_size(self) -> int:
        """Number of ids (the model's embedding rows)."""
        return len(self.hf)

    # ------------------------------------------------------------------ encode / decode
    def encode(self, text: str) -> list[int]:
        """Ids of ``text`` without any special token (a literal "[BOR]" in the text stays text)."""
        return list(self.hf.encode(text, add_special_tokens=False, split_special_tokens=True))

    def encode_batch(self, texts: Sequence[str]) -> list[list[int]]:
        if not texts:
            return []
        return [
            list(x)
            for x in self.hf(list(texts), add_special_tokens=False, split_special_tokens=True)["input_ids"]
        ]

    def decode(self, ids: Iterable[int], stop_at_eos: bool = True) -> str:
        """Text of ``ids``; special tokens are dropped and decoding stops at the first ``[EOS]``."""
        out: list[int] = []
        for i in ids:
            i = int(i)
            if stop_at_eos and i == self.eos_id:
                break
            if i in self._special_set:
                continue
            out.append(i)
        return self.hf.decode(out, skip_special_tokens=False, clean_up_tokenization_spaces=False)

    def encode_prefix(
        self, text: str, max_len: int, ids: Sequence[int] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``[BOS] text [EOP]`` right-padded with ``[PAD]`` to ``max_len``: ``(tokens int64, mask bool)``.

        Too long text is cut so that ``[EOP]`` (where the decision is read) is always the last real
        token. ``ids`` may pass pre-encoded text."""
        body = self.encode(text) if ids is None else list(ids)
        if max_len < 2:
            raise ValueError(f"encode_prefix: max_len={max_len} leaves no room for [BOS] and [EOP]")
        if len(body) + 2 > max_len:
            log.warning("prefix of %d tokens cut to max_len=%d", len(body) + 2, max_len)
            body = body[: max_len - 2]
        seq = [self.bos_id, *body, self.eop_id]
        return self._pad(seq, max_len)

    def encode_suffix(
        self,
        decision_id: int,
        reasoning: str | None,
        max_len: int,
        supervise_decision: bool = True,
        supervise_reasoning: bool = True,
        ids: Sequence[int] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``[decision] reasoning [EOS]`` (or just the decision) padded to ``max_len``.

        Returns ``(tokens, mask, reasoning_mask)``; ``reasoning_mask[j]`` marks supervised reasoning
        targets (the reasoning tokens and ``[EOS]``; never position 0, whose decision target is
        ``target.decision``)."""
        seq = [int(decision_id)]
        if reasoning is not None or ids is not None:
            body = self.encode(reasoning or "") if ids is None else list(ids)
            if len(body) + 2 > max_len:
                log.warning("reasoning of %d tokens cut to max_len=%d", len(body) + 2, max_len)
                body = body[: max_len - 2]
            seq += [*body, self.eos_id]
        if len(seq) > max_len:
            raise ValueError(f"encode_suffix: max_len={max_len} is too short")
        tokens, mask = self._pad(seq, max_len)
        rmask = mask.copy()
        rmask[0] = False
        if not supervise_reasoning:
            rmask[:] = False
        del supervise_decision  # the decision target lives in target.decision
        return tokens, mask, rmask

    def _pad(self, seq: list[int], max_len: int) -> tuple[np.ndarray, np.ndarray]:
        tokens = np.full(max_len, self.pad_id, dtype=np.int64)
        mask = np.zeros(max_len, dtype=bool)
        tokens[: len(seq)] = seq
        mask[: len(seq)] = True
        return tokens, mask

    # ------------------------------------------------------------------ build / save / load
    @classmethod
    def build(
        cls,
        corpus: Iterable[str],
        vocab_size: int = 1024,
        min_frequency: int = 1,
        span_words: bool = False,
        max_token_length: int | None = None,
        isolate: Sequence[str] = (),
    ) -> OneTwoTokenizer:
        """Train a byte-level BPE on ``corpus``; ids 0-5 are the special tokens in ``SPECIAL_TOKENS``
        order, then the 256 byte symbols, then merges up to ``vocab_size``.

        ``span_words=True`` lets merges cross word boundaries (no regex pre-split), so recurring
        phrases of templated text become single tokens; ``max_token_length`` caps a token's length.
        ``isolate``: phrases (object names) split off before BPE wherever they occur as whole words,
        so no merge joins them to their neighbours: a name encodes to the same ids inside a sentence
        as on its own (what ``OneTwoVLAConfig.category_tokens`` relies on).
        """
        from tokenizers import Regex, Tokenizer, decoders, models, pre_tokenizers, trainers
        from transformers import PreTrainedTokenizerFast

        tok = Tokenizer(models.BPE())
        byte_level = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=not span_words)
        names = sorted({str(n) for n in isolate if str(n).strip()}, key=lambda n: (-len(n), n))
        if names:
            # longest first, so "blue cube" is split off before a shorter name inside it could be
            pattern = r"(?<![\w-])(?:" + "|".join(_regex_escape(n) for n in names) + r")(?![\w-])"
            split = pre_tokenizers.Split(Regex(pattern), behavior="isolated")
            tok.pre_tokenizer = pre_tokenizers.Sequence([split, byte_level])
        else:
            tok.pre_tokenizer = byte_level
        tok.decoder = decoders.ByteLevel()
        min_size = len(SPECIAL_TOKENS) + 256
        if vocab_size < min_size:
            raise ValueError(f"vocab_size={vocab_size} must be at least {min_size} (specials + 256 bytes)")
        trainer = trainers.BpeTrainer(
            vocab_size=vocab_size,
            min_frequency=min_frequency,
            special_tokens=list(SPECIAL_TOKENS),
            initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
            show_progress=False,
            max_token_length=max_token_length,
        )
        tok.train_from_iterator((str(t) for t in corpus), trainer=trainer)
        hf = PreTrainedTokenizerFast(
            tokenizer_object=tok,
            bos_token=BOS,
            eos_token=EOS,
            pad_token=PAD,
            additional_special_tokens=[EOP, BOR, BOA],
            clean_up_tokenization_spaces=False,
        )
        ids = {t: tok.token_to_id(t) for t in SPECIAL_TOKENS}
        return cls(hf, ids, source="built:phrase-bpe" if span_words else "built")

    def name_ids(self, name: str) -> list[int]:
        """Ids of ``name`` on its own, checked to be what it encodes to inside a sentence (a
        tokenizer built with ``isolate`` holding ``name``); ValueError otherwise."""
        ids = self.encode(name)
        probe = self.encode(f"Pick up the {name}, then")
        if not ids or not any(probe[i : i + len(ids)] == ids for i in range(len(probe) - len(ids) + 1)):
            raise ValueError(
                f"tokenizer ({self.source}): {name!r} encodes to {ids} alone but not inside a sentence "
                f"({probe}); build it with isolate=[..., {name!r}]"
            )
        return ids

    def line_break_ids(self) -> list[int]:
        """Ids of the tokens whose text holds a line break (special tokens excluded): what ends the
        prefix's instruction line (``OneTwoVLAConfig.line_break_tokens``)."""
        return [i for i in range(len(self.hf)) if i not in self._special_set and "\n" in self.hf.decode([i])]

    def save(self, directory: str | os.PathLike) -> None:
        """Write a standard tokenizer directory plus ``onetwovla_tokenizer.json`` (special ids)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.hf.save_pretrained(str(directory))
        meta = {"special_ids": self.special_ids, "source": self.source}
        (directory / META_FILE).write_text(json.dumps(meta, indent=1))

    @classmethod
    def load(cls, directory: str | os.PathLike) -> OneTwoTokenizer:
        """Open a directory written by ``save`` (or any directory ``from_pretrained_dir`` accepts)."""
        directory = Path(directory)
        meta_path = directory / META_FILE
        if not meta_path.exists():
            return cls.from_pretrained_dir(directory)
        try:
            meta = json.loads(meta_path.read_text())
            ids = meta["special_ids"]
        except (json.JSONDecodeError, KeyError) as err:
            raise ValueError(f"{meta_path}: not a valid tokenizer metadata file ({err})") from err
        return cls(_load_hf(directory), ids, source=meta.get("source", "built"))

    @classmethod
    def from_pretrained_dir(
        cls,
        directory: str | os.PathLike,
        special_ids: Mapping[str, int] | None = None,
        add_missing: bool = False,
    ) -> OneTwoTokenizer:
        """Adapt an existing tokenizer directory (e.g. PaliGemma's) without downloading anything.

        For each of ``[BOR]``, ``[BOA]``, ``[EOP]`` the id is, in order: ``special_ids[token]``; the
        token itself if the vocabulary has it; PaliGemma's ``<loc1020>``..``<loc1022>`` if present (as
        the authors' code does); else, with ``add_missing``, a new token appended (the model's
        vocabulary grows); else an error. ``[BOS]``/``[EOS]``/``[PAD]`` default to the tokenizer's own
        (a missing PAD becomes id 0, as in the authors' code)."""
        directory = Path(directory)
        hf = _load_hf(directory)
        given = dict(special_ids or {})
        unknown = sorted(set(given) - set(SPECIAL_TOKENS))
        if unknown:
            raise ValueError(
                f"from_pretrained_dir: unknown special token names {unknown}; use {SPECIAL_TOKENS}"
            )
        vocab = hf.get_vocab()
        ids: dict[str, int] = {}
        own = {BOS: hf.bos_token_id, EOS: hf.eos_token_id, PAD: hf.pad_token_id}
        for t in SPECIAL_TOKENS:
            if t in given:
                ids[t] = int(given[t])
            elif t in vocab:
                ids[t] = vocab[t]
            elif t in own and own[t] is not None:
                ids[t] = int(own[t])
            elif t in PALIGEMMA_TOKENS and PALIGEMMA_TOKENS[t] in vocab:
                ids[t] = vocab[PALIGEMMA_TOKENS[t]]
            elif t == PAD:
                ids[t] = 0
            elif add_missing:
                hf.add_tokens([t], special_tokens=True)
                ids[t] = hf.convert_tokens_to_ids(t)
            else:
                raise ValueError(
                    f"{directory}: the tokenizer has no id for {t}; pass special_ids={{{t!r}: id}} "
                    "or add_missing=True (which grows the vocabulary)"
                )
        return cls(hf, ids, source=f"pretrained:{directory}")


def _load_hf(directory: Path):
    from transformers import PreTrainedTokenizerFast

    if not directory.is_dir():
        raise FileNotFoundError(f"tokenizer directory {directory} does not exist")
    if not (directory / "tokenizer.json").exists():
        raise FileNotFoundError(
            f"{directory}: no tokenizer.json (a fast tokenizer directory is needed; convert a "
            "SentencePiece model with transformers first)"
        )
    return PreTrainedTokenizerFast.from_pretrained(str(directory), local_files_only=True)


def _regex_escape(text: str) -> str:
    """``text`` as a literal in the tokenizers library's (Oniguruma) regular expressions."""
    return "".join("\\" + c if not (c.isalnum() or c == " ") else c for c in text)
