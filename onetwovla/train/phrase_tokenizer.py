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

from collections.abc import Iterable, Sequence

from onetwovla.data.tokenizer import OneTwoTokenizer


def build_phrase_tokenizer(
    corpus: Iterable[str],
    vocab_size: int = 1024,
    min_frequency: int = 2,
    max_token_length: int = 48,
    isolate: Sequence[str] = (),
) -> OneTwoTokenizer:
    """Byte-level BPE whose merges may span spaces (tokens up to ``max_token_length`` characters);
    the phrases in ``isolate`` (object names) are never merged with their neighbours."""
    return OneTwoTokenizer.build(
        corpus,
        vocab_size,
        min_frequency=min_frequency,
        span_words=True,
        max_token_length=max_token_length,
        isolate=isolate,
    )
