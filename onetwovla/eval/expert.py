"""The scripted expert as a stand-in policy, to check the evaluation machinery against known behaviour.

``ExpertDriven`` executes the task's scripted expert (``onetwovla.envs.experts``, which reads the
simulator state) instead of the action it is given; ``NullPolicy`` gives a zero action and leaves
the policy state at its reset values. Together they run the expert through the same envs,
collector and bookkeeping as a learnt policy.
"""

from __future__ import annotations

import gymnasium as gym
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase


class ExpertDriven(gym.Wrapper):
    """Executes the scripted expert's action at every step; ``actions`` holds those executed since
    the last reset (what a policy's proposals can be compared with)."""

    def __init__(self, env: gym.Env, noise: float = 0.0015) -> None:
        super().__init__(env)
        self.noise = noise
        self._obs = None
        self.expert = None
        self.actions: list = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from onetwovla.envs.experts import make_expert

        obs, info = self.env.reset(seed=seed, options=options)
        self.expert = make_expert(self.env, seed=0 if seed is None else int(seed), noise=self.noise)
        self._obs = obs
        self.actions = []
        return obs, info

    def step(self, action):
        expert_action = self.expert.act(self._obs)
        self.actions.append(expert_action)
        obs, r, term, trunc, info = self.env.step(expert_action)
        self._obs = obs
        return obs, r, term, trunc, info


class NullPolicy(TensorDictModuleBase):
    in_keys: list = []
    out_keys = ["action"]

    def __init__(self, action_dim: int = 7) -> None:
        super().__init__()
        self.action_dim = action_dim

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", torch.zeros(*td.batch_size, self.action_dim))
        return td
