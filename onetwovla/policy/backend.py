"""The model calls the policies make, behind one small interface (paper Fig. 3, "Inference flow").

:class:`ModelBackend` wraps a :class:`onetwovla.modules.OneTwoVLA` and its tokenizer: prefix text
-> prefix tokens, observations -> the model's input keys, then ``encode_prefix`` once and the
decision, reasoning decoding or flow sampling on that KV cache. The policies only see
``encode / decide / reason / act``, so their logic is tested with a scripted backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict

from onetwovla.data import keys


@dataclass
class ObsBatch:
    """Model observations of ``N`` envs: ``objects``/``ref_objects`` (N, K, D_obj) and/or
    ``images``/``ref_images`` (N, C, 3, H, W) uint8, ``state`` (N, T_s, D_s)."""

    state: torch.Tensor
    objects: torch.Tensor | None = None
    ref_objects: torch.Tensor | None = None
    images: torch.Tensor | None = None
    ref_images: torch.Tensor | None = None

    def index(self, idx: torch.Tensor) -> ObsBatch:
        def f(x):
            return None if x is None else x[idx]

        return ObsBatch(
            f(self.state), f(self.objects), f(self.ref_objects), f(self.images), f(self.ref_images)
        )


class ModelBackend:
    """Model + tokenizer for the policies.

    Args:
        model: a ``OneTwoVLA``.
        tokenizer: its ``OneTwoTokenizer``.
        max_reasoning_tokens: bound on decoded tokens per reasoning call (authors: 256).
        temperature, top_p: reasoning decoding (greedy by default, as the authors deploy).
        decision_temperature: 0 = greedy decision over {BOA, BOR} (authors), > 0 samples.
        num_flow_steps: Euler steps (``None`` = the model's default, pi0: 10).
        noise_scale: multiplier of the flow sampler's starting noise (1 = sample the learned
            distribution, as pi0; below 1 draws closer to its centre, 0 = one deterministic chunk).
    """

    def __init__(
        self,
        model,
        tokenizer,
        *,
        max_reasoning_tokens: int = 256,
        temperature: float = 0.0,
        top_p: float = 1.0,
        decision_temperature: float = 0.0,
        num_flow_steps: int | None = None,
        noise_scale: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> None:
        if noise_scale < 0:
            raise ValueError(f"noise_scale must be >= 0, got {noise_scale}")
        self.model = model.eval()
        self.tok = tokenizer
        self.cfg = model.config
        self.max_reasoning_tokens = max_reasoning_tokens
        self.temperature = temperature
        self.top_p = top_p
        self.decision_temperature = decision_temperature
        self.num_flow_steps = num_flow_steps
        self.noise_scale = float(noise_scale)
        self.generator = generator

    # -------------------------------------------------------------- shapes
    @property
    def action_horizon(self) -> int:
        return self.cfg.action_horizon

    @property
    def action_dim(self) -> int:
        return self.cfg.action_dim

    @property
    def state_history(self) -> int:
        return self.cfg.state_history

    @property
    def uses_objects(self) -> bool:
        return self.cfg.uses_objects

    @property
    def uses_pixels(self) -> bool:
        return self.cfg.uses_pixels

    # --------------------------------------------------------------- calls
    def _prefix(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        toks, masks = zip(*(self.tok.encode_prefix(t, self.cfg.max_prefix_len) for t in texts))
        tokens = torch.as_tensor(np.stack(toks), dtype=torch.long)
        mask = torch.as_tensor(np.stack(masks), dtype=torch.bool)
        width = int(mask.sum(1).max())
        return tokens[:, :width], mask[:, :width]  # (N, L_p)

    @torch.no_grad()
    def encode(self, obs: ObsBatch, texts: Sequence[str]):
        """Encode the prefix once; returns ``(cache, n_prefix_tokens (N,))``."""
        dev = next(self.model.parameters()).device
        tokens, mask = self._prefix(texts)
        d = {keys.PREFIX_TOKENS: tokens, keys.PREFIX_MASK: mask, keys.STATE: obs.state.float()}
        if self.cfg.uses_objects:
            d[keys.OBJECTS] = obs.objects.float()
            d[keys.REF_OBJECTS] = obs.ref_objects.float()
        if self.cfg.uses_pixels:
            d[keys.IMAGES] = obs.images
            d[keys.REF_IMAGES] = obs.ref_images
        td = TensorDict(d, batch_size=[tokens.shape[0]]).to(dev)
        return self.model.encode_prefix(td), mask.sum(1)

    @torch.no_grad()
    def decide(self, cache) -> torch.Tensor:
        """``(N,)`` with ``keys.BOR`` / ``keys.BOA``."""
        logits = self.model.decision_logits(cache)  # (N, 2): [BOA, BOR]
        if self.decision_temperature > 0:
            probs = torch.softmax(logits / self.decision_temperature, -1)
            return torch.multinomial(probs, 1, generator=self.generator).squeeze(-1).cpu()
        return logits.argmax(-1).cpu()

    @torch.no_grad()
    def reason(self, cache) -> tuple[list[str], list[int]]:
        out = self.model.generate_reasoning(
            cache,
            max_new_tokens=self.max_reasoning_tokens,
            temperature=self.temperature,
            top_p=self.top_p,
            generator=self.generator,
        )
        texts, lens = [], []
        for row, n in zip(out.tokens.cpu(), out.lengths.cpu()):
            texts.append(self.tok.decode(row[: int(n)].tolist()))
            lens.append(int(n))
        return texts, lens

    @torch.no_grad()
    def act(self, cache, state: torch.Tensor, noise_scale: torch.Tensor | None = None) -> torch.Tensor:
        """An action chunk per row; ``noise_scale`` (B,) overrides the backend's scale per row."""
        dev = next(self.model.parameters()).device
        return self.model.sample_actions(
            cache,
            state.to(dev).float(),
            num_steps=self.num_flow_steps,
            generator=self.generator,
            noise_scale=self.noise_scale if noise_scale is None else noise_scale.to(dev),
        ).cpu()


def subset_cache(cache, idx: torch.Tensor):
    """The cache of rows ``idx`` (works for any dataclass of batch-first tensors)."""
    import dataclasses

    if dataclasses.is_dataclass(cache):
        return dataclasses.replace(
            cache,
            **{
                f.name: getattr(cache, f.name)[idx.to(getattr(cache, f.name).device)]
                for f in dataclasses.fields(cache)
                if isinstance(getattr(cache, f.name), torch.Tensor)
            },
        )
    if isinstance(cache, torch.Tensor):
        return cache[idx]
    if isinstance(cache, dict):
        return {k: subset_cache(v, idx) for k, v in cache.items()}
    raise TypeError(f"cannot index a cache of type {type(cache).__name__}")
