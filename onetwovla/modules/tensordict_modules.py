"""TensorDict modules of one control step (paper Sec. 3.1, Algorithm 1).

``PrefixEncoder`` -> ``DecisionHead`` -> (``Reasoner`` | ``ActionExpert``): each declares the keys it
reads and writes and raises a ``KeyError`` naming the first missing key. They share one
:class:`~onetwovla.modules.model.OneTwoVLA` and communicate through the prefix cache stored under
``("cache", field)``.

>>> from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig
>>> model = OneTwoVLA(OneTwoVLAConfig.tiny()).eval()
>>> td = model.config.fake_batch(2)
>>> td = DecisionHead(model)(PrefixEncoder(model)(td))
>>> td["decision"].shape
torch.Size([2])
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from onetwovla.data import keys
from onetwovla.modules.cache import CACHE, CACHE_FIELDS, PrefixCache
from onetwovla.modules.model import OneTwoVLA, _multinomial

CACHE_KEYS = tuple((CACHE, f) for f in CACHE_FIELDS)
DECISION_LOGITS = "decision.logits"
"""(B, 2) logits over (``[BOA]``, ``[BOR]``)."""
DECISION_OUT = "decision"
"""(B,) int64 predicted decision, ``keys.BOA`` or ``keys.BOR``."""
REASONING_TOKENS = "reasoning.tokens"
"""(B, L) int64 decoded reasoning ids (pad after the end; no [BOR], no [EOS])."""
REASONING_LENGTHS = "reasoning.lengths"
"""(B,) int64 number of reasoning tokens per sample."""


class _KeyedModule(TensorDictModuleBase):
    in_keys: list
    out_keys: list

    def __init__(self, model: OneTwoVLA) -> None:
        super().__init__()
        self.model = model

    def _check_keys(self, td: TensorDictBase) -> None:
        present = set(td.keys(include_nested=True))
        for key in self.in_keys:
            if key not in present:
                raise KeyError(
                    f"{type(self).__name__} needs key {key!r}, missing from the tensordict "
                    f"(declared in_keys: {self.in_keys})"
                )

    def _cache(self, td: TensorDictBase) -> PrefixCache:
        return PrefixCache.from_tensordict(td, owner=type(self).__name__)


class PrefixEncoder(_KeyedModule):
    """Observation + prefix text -> prefix KV cache (``("cache", field)``)."""

    def __init__(self, model: OneTwoVLA) -> None:
        super().__init__(model)
        c = model.config
        obs: list[str] = []
        if c.uses_pixels:
            obs += [keys.IMAGES] + ([keys.REF_IMAGES] if c.use_reference else [])
        if c.uses_objects:
            obs += [keys.OBJECTS] + ([keys.REF_OBJECTS] if c.use_reference else [])
        if c.state_token or c.decision_state:
            obs.append(keys.STATE)
        self.in_keys = [*obs, keys.PREFIX_TOKENS, keys.PREFIX_MASK]
        self.out_keys = list(CACHE_KEYS)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        self._check_keys(td)
        cache = self.model.encode_prefix(td)
        for name, value in cache.to_dict().items():
            td.set((CACHE, name), value)
        return td


class DecisionHead(_KeyedModule):
    """``[BOA]``/``[BOR]`` logits at [EOP] and the decision: greedy, or sampled at ``temperature``."""

    def __init__(
        self,
        model: OneTwoVLA,
        sample: bool = False,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(model)
        if sample and temperature <= 0:
            raise ValueError("DecisionHead: sampling needs temperature > 0")
        self.sample, self.temperature, self.generator = sample, temperature, generator
        self.in_keys = [(CACHE, "hidden")]
        self.out_keys = [DECISION_LOGITS, DECISION_OUT]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        self._check_keys(td)
        logits = torch.nn.functional.linear(td.get((CACHE, "hidden")), self.model.decision_weight())
        if self.sample:
            probs = torch.softmax(logits.float() / self.temperature, dim=-1)
            decision = _multinomial(probs, self.generator)
        else:
            decision = logits.argmax(-1)
        td.set(DECISION_LOGITS, logits)
        td.set(DECISION_OUT, decision)  # index 0 = keys.BOA, 1 = keys.BOR
        return td


class Reasoner(_KeyedModule):
    """Autoregressive reasoning on the cache: greedy (``temperature=0``), temperature and top-p."""

    def __init__(
        self,
        model: OneTwoVLA,
        max_new_tokens: int = 256,
        temperature: float = 0.0,
        top_p: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(model)
        self.max_new_tokens, self.temperature, self.top_p, self.generator = (
            max_new_tokens,
            temperature,
            top_p,
            generator,
        )
        self.in_keys = list(CACHE_KEYS)
        self.out_keys = [REASONING_TOKENS, REASONING_LENGTHS]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        self._check_keys(td)
        out = self.model.generate_reasoning(
            self._cache(td), self.max_new_tokens, self.temperature, self.top_p, self.generator
        )
        td.set(REASONING_TOKENS, out.tokens)
        td.set(REASONING_LENGTHS, out.lengths)
        return td


class ActionExpert(_KeyedModule):
    """Action chunk (raw units) from the cache and the proprio history by Euler flow sampling."""

    def __init__(
        self,
        model: OneTwoVLA,
        num_steps: int | None = None,
        out_key: str = keys.ACTION,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(model)
        self.num_steps, self.generator = num_steps, generator
        self.in_keys = [*CACHE_KEYS, keys.STATE]
        self.out_keys = [out_key]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        self._check_keys(td)
        actions = self.model.sample_actions(
            self._cache(td), td.get(keys.STATE), self.num_steps, generator=self.generator
        )
        td.set(self.out_keys[0], actions)
        return td
