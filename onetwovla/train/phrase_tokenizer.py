"""A phrase-level byte BPE for the small models trained from scratch here.

``OneTwoTokenizer.build`` splits text at word boundaries before BPE, so a token is at most a word
and the paper-style reasoning (scene description, plan, history, next step: ~100 words) costs
~100 tokens in the prefix and again in the suffix. The simulated tasks' texts are templated, so
letting merges cross word boundaries (byte-level BPE without the regex pre-split) turns recurring
phrases ("into the hotpot strainer.") into single tokens and shortens every sequence several
times over; attention and decoding costs fall with it. The result is a regular
:class:`~onetwovla.data.tokenizer.OneTwoTokenizer` (same special tokens and ids, same directory
format), so models trained with either load the same way.
"""

from __future__ import annotations

from collections.abc import Iterable

from onetwovla.data.tokenizer import BOA, BOR, BOS, EOP, EOS, PAD, SPECIAL_TOKENS, OneTwoTokenizer


def build_phrase_tokenizer(
    corpus: Iterable[str], vocab_size: int = 1024, min_frequency: int = 2, max_token_length: int = 48
) -> OneTwoTokenizer:
    """Byte-level BPE whose merges may span spaces (tokens up to ``max_token_length`` characters)."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False)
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
    return OneTwoTokenizer(hf, ids, source="built:phrase-bpe")
