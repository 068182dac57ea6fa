"""Simulated tabletop tasks for the paper's four capabilities (Sec. 4): long-horizon planning,
error recovery, human-robot interaction and visual grounding.

Importing the package registers the gymnasium ids::

    onetwovla/Hotpot-v0  onetwovla/Cocktail-v0  onetwovla/TomatoEgg-v0
    onetwovla/GroundingSingle-v0  onetwovla/GroundingOpenWorld-v0

>>> import gymnasium as gym, onetwovla.envs
>>> env = gym.make("onetwovla/Hotpot-v0", misalign_prob=1.0)
>>> sorted(env.observation_space.spaces)[:3]
['base_image', 'human_utterance', 'instruction']
"""

from __future__ import annotations

import gymnasium as gym

from onetwovla.envs.base import OBJECT_COLUMNS, OBJECT_DIM, PROPRIO_DIM, TabletopEnv

TASKS: dict[str, tuple[str, int]] = {
    "Hotpot": ("onetwovla.envs.tasks.hotpot:HotpotEnv", 400),
    "Cocktail": ("onetwovla.envs.tasks.cocktail:CocktailEnv", 800),
    "TomatoEgg": ("onetwovla.envs.tasks.tomato_egg:TomatoEggEnv", 600),
    "GroundingSingle": ("onetwovla.envs.tasks.grounding:GroundingSingleEnv", 150),
    "GroundingOpenWorld": ("onetwovla.envs.tasks.grounding:GroundingOpenWorldEnv", 150),
}


def env_id(task: str) -> str:
    if task not in TASKS:
        raise KeyError(f"unknown task {task!r}; known: {sorted(TASKS)}")
    return f"onetwovla/{task}-v0"


for _task, (_entry, _steps) in TASKS.items():
    if env_id(_task) not in gym.registry:
        gym.register(env_id(_task), entry_point=_entry, max_episode_steps=_steps)

__all__ = ["OBJECT_COLUMNS", "OBJECT_DIM", "PROPRIO_DIM", "TASKS", "TabletopEnv", "env_id"]
