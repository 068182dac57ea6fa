"""A scripted stand-in for ModelBackend: records every call, decides/reasons/acts by rules."""

from __future__ import annotations

import torch

from onetwovla.data import keys
from onetwovla.data.reasoning import ReasoningContent

GOOD = ReasoningContent(
    scene="A goal marker.", plan=("Reach the goal.",), history=(), next_step="Reach the goal."
)


class FakeBackend:
    action_horizon = 4
    action_dim = 7
    state_history = 3
    uses_objects = True
    uses_pixels = False
    noise_scale = 0.0

    def __init__(self, decide=None, reason=None, chunk_value=None):
        self.decide_fn = decide or (lambda text: keys.BOA)
        self.reason_fn = reason or (lambda text: GOOD.render())
        self.chunk_value = chunk_value
        self.prefixes: list[str] = []
        self.reason_prefixes: list[str] = []
        self.act_states: list[torch.Tensor] = []
        self.act_noise: list[torch.Tensor | None] = []  # the per-row noise scale of each act call
        self._texts: list[str] = []
        self._objects = None

    def encode(self, obs, texts):
        self._texts = list(texts)
        self._objects = obs.objects
        self.prefixes += list(texts)
        return {"row": torch.arange(len(texts))}, torch.tensor([len(t) for t in texts])

    def decide(self, cache):
        return torch.tensor([self.decide_fn(self._texts[int(r)]) for r in cache["row"]])

    def reason(self, cache):
        texts = [self.reason_fn(self._texts[int(r)]) for r in cache["row"]]
        self.reason_prefixes += [self._texts[int(r)] for r in cache["row"]]
        return texts, [len(t.split()) for t in texts]

    def act(self, cache, state, noise_scale=None):
        self.act_states.append(state.clone())
        self.act_noise.append(None if noise_scale is None else noise_scale.clone())
        rows = cache["row"]
        out = torch.zeros(len(rows), self.action_horizon, self.action_dim)
        if self.chunk_value is not None:
            out[..., 0] = self.chunk_value
        else:
            goal = self._objects[rows, 0, 2]
            x = state[:, -1, 0]
            out[..., 0] = ((goal - x) / self.action_horizon)[:, None]
        out[..., 6] = 0.04
        return out
