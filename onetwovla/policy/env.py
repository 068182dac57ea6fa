"""Task envs for the policies: text as byte tensors, the robot's speech, the policy state, seeds.

``make_env`` builds, for one env::

    gymnasium.make(env_id) -> EpisodeSeeds (held-out seed per episode) -> GymWrapper
      -> TextToBytes (instruction / human_utterance strings -> uint8 tensors)
      -> Speech (the policy's ``policy.utterance`` -> ``env.unwrapped.say(text)``)
      -> TensorDictPrimer (declares and resets the policy state, see ``layout``)

Several of them batch with ``SerialEnv`` / ``ParallelEnv``; everything in the tensordict is a tensor.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
import torch
from tensordict import NonTensorData, NonTensorStack, TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, GymWrapper, Transform, TransformedEnv

from onetwovla.policy import layout as L
from onetwovla.policy.text import decode_text, encode_text

log = logging.getLogger(__name__)


class EpisodeSeeds(gym.Wrapper):
    """Reset episode ``k`` with ``seeds[k]`` (then continue the env's own RNG); ``info["episode_seed"]``."""

    def __init__(self, env: gym.Env, seeds: Sequence[int]) -> None:
        super().__init__(env)
        self.seeds = [int(s) for s in seeds]
        self.k = 0
        self.current_seed = -1

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self.k < len(self.seeds):
            seed = self.seeds[self.k]
        self.k += 1
        self.current_seed = -1 if seed is None else int(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        info["episode_seed"] = np.int64(self.current_seed)
        return obs, info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        info["episode_seed"] = np.int64(self.current_seed)
        return obs, r, term, trunc, info


def _as_str(v) -> str:
    if isinstance(v, NonTensorData):
        v = v.data
    elif isinstance(v, NonTensorStack):
        v = v.tolist()
    if isinstance(v, list):
        if len(v) != 1:
            raise ValueError(f"TextToBytes works on single envs; got {len(v)} strings")
        v = v[0]
    return "" if v is None else str(v)


class TextToBytes(Transform):
    """Replace string observations by ``<key>.bytes`` (uint8, (L,)) and ``<key>.len`` (int64, ())."""

    def __init__(self, text_keys: Sequence[str] = (L.OBS_INSTRUCTION, L.OBS_UTTERANCE), max_bytes: int = 256):
        super().__init__(in_keys=list(text_keys), out_keys=[])
        self.text_keys = list(text_keys)
        self.max_bytes = max_bytes

    def _convert(self, td: TensorDictBase) -> TensorDictBase:
        for key in self.text_keys:
            if key not in td.keys():
                continue
            text = _as_str(td.get(key))
            t, n = encode_text(text, self.max_bytes)
            if n < len(text.encode("utf-8")):
                log.warning("%s of %d bytes cut to %d", key, len(text.encode("utf-8")), self.max_bytes)
            td.set(f"{key}.bytes", t.expand(*td.batch_size, -1).clone())
            td.set(f"{key}.len", torch.full(td.batch_size, n, dtype=torch.int64))
            td.del_(key)
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._convert(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._convert(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in self.text_keys:
            if key in observation_spec.keys():
                del observation_spec[key]
            shape = observation_spec.shape
            observation_spec[f"{key}.bytes"] = Unbounded(shape=(*shape, self.max_bytes), dtype=torch.uint8)
            observation_spec[f"{key}.len"] = Unbounded(shape=shape, dtype=torch.int64)
        return observation_spec


def _gym_env(env) -> gym.Env:
    base = env
    while hasattr(base, "base_env"):
        base = base.base_env
    inner = getattr(base, "_env", None)
    if inner is None:
        raise TypeError(f"{type(base).__name__} does not wrap a gymnasium env")
    return inner.unwrapped


class Speech(Transform):
    """Deliver the robot's utterance (``policy.utterance`` bytes) to ``env.unwrapped.say`` before a step."""

    def __init__(self) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.said: list[str] = []

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if L.UTTERANCE_OUT_LEN not in tensordict.keys():
            return tensordict
        n = int(tensordict.get(L.UTTERANCE_OUT_LEN).reshape(-1)[0])
        if n > 0:
            text = decode_text(
                tensordict.get(L.UTTERANCE).reshape(-1, tensordict.get(L.UTTERANCE).shape[-1])[0], n
            )
            env = _gym_env(self.parent)
            if not hasattr(env, "say"):
                raise AttributeError(
                    f"{type(env).__name__} has no say(text): the robot's question cannot be heard"
                )
            env.say(text)
            self.said.append(text)
        return tensordict


def make_env(
    env_id: str | Callable[[], gym.Env],
    layout: L.StateLayout,
    *,
    seeds: Sequence[int] = (),
    env_kwargs: dict | None = None,
    text_bytes: int = 256,
    info_keys: Sequence[str] = (),
    gym_wrappers: Sequence[Callable[[gym.Env], gym.Env]] = (),
) -> TransformedEnv:
    """One task env ready for the policies (see the module docstring)."""
    import onetwovla.envs  # noqa: F401  (registers the tasks)

    g = gym.make(env_id, **(env_kwargs or {})) if isinstance(env_id, str) else env_id()
    rows = getattr(g.observation_space, "spaces", {}).get(L.OBS_OBJECTS)
    want = (layout.max_objects, layout.object_dim)
    if layout.use_objects and rows is not None and tuple(rows.shape) != want:
        name = env_id if isinstance(env_id, str) else type(g.unwrapped).__name__
        raise ValueError(
            f"{name}: the env gives {tuple(rows.shape)} object rows, the policy reads {want} (its "
            f"training data's): make the env with num_objects={layout.max_objects} (in a recipe, "
            f"task.eval_env_kwargs.num_objects={layout.max_objects}, with a leading + where the task "
            f"file does not set it) or collect the data with the env's num_objects"
        )
    for w in gym_wrappers:
        g = w(g)
    g = EpisodeSeeds(g, seeds)
    base = GymWrapper(g, device="cpu")
    if info_keys:
        from torchrl.envs.libs.gym import default_info_dict_reader

        base.set_info_dict_reader(default_info_dict_reader(list(info_keys)))
    return TransformedEnv(base, Compose(TextToBytes(max_bytes=text_bytes), Speech(), layout.primer()))
