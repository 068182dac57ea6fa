"""Run a scripted expert through an env and keep what a dataset and its annotation need."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from onetwovla.envs.experts import make_expert


@dataclass
class Demo:
    """One expert episode: per-frame arrays (frame t = observation t and the action taken at t)
    and the simulator's record (reasoning points, events, robot speech).

    ``arrays``: ``images.base`` / ``images.wrist`` (T, H, W, 3) uint8, ``proprio`` (T, 7),
    ``objects`` (T, K, D_obj), ``action`` (T, 7) float32.
    """

    task: str
    seed: int
    instruction: str
    arrays: dict[str, np.ndarray]
    success: bool
    truncated: bool
    points: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    speech: list[tuple[int, str]] = field(default_factory=list)
    utterances: list[str] = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return len(self.arrays["action"])


def run_expert(
    env,
    seed: int,
    expert_seed: int | None = None,
    max_steps: int | None = None,
    noise: float = 0.0015,
    perturb: float = 0.0,
) -> Demo:
    """Reset ``env`` with ``seed`` and roll out its task's scripted expert until the episode ends.

    ``noise`` (m per step) is part of the expert's own actions, so the recorded actions carry it.
    ``perturb`` (m per step) is DART's noise injection (Laskey et al., 2017): while the expert
    makes a free move (``ScriptedExpert.moving``: more than 1.5 cm from its waypoint) the env
    executes its translation plus Gaussian noise of that scale, and the recorded action is the
    expert's own, so the demonstrations hold states off the expert's path with the correction the
    expert makes from them (its next step aims at the waypoint from wherever the gripper is).
    The perturbations are drawn from their own generator, seeded from ``seed``."""
    if perturb < 0:
        raise ValueError(f"perturb must be >= 0 (m per step), got {perturb!r}")
    u = env.unwrapped
    obs, _ = env.reset(seed=int(seed))
    expert = make_expert(env, seed=int(seed if expert_seed is None else expert_seed), noise=noise)
    kick = np.random.default_rng([int(seed), 0xDA27])
    limit = max_steps or getattr(getattr(env, "spec", None), "max_episode_steps", None) or u.default_max_steps
    cols: dict[str, list] = {
        "images.base": [],
        "images.wrist": [],
        "proprio": [],
        "objects": [],
        "action": [],
    }
    utterances: list[str] = []
    success = truncated = False
    for _ in range(int(limit)):
        action = expert.act(obs)
        cols["images.base"].append(obs["base_image"])
        cols["images.wrist"].append(obs["wrist_image"])
        cols["proprio"].append(obs["proprio"])
        cols["objects"].append(obs["objects"])
        cols["action"].append(action)
        utterances.append(obs["human_utterance"])
        executed = action
        if perturb > 0 and expert.moving:
            executed = action.copy()
            executed[:3] += kick.normal(0.0, perturb, 3).astype(executed.dtype)
        obs, _, terminated, truncated, info = env.step(executed)
        success = bool(info["success"])
        if terminated or truncated:
            break
    else:
        truncated = True
    arrays = {k: np.stack(v) for k, v in cols.items()}
    return Demo(
        task=u.task_id,
        seed=int(seed),
        instruction=u.instruction,
        arrays=arrays,
        success=success,
        truncated=bool(truncated),
        points=list(u.reasoning_points),
        events=list(u.event_log),
        speech=list(u.robot_speech),
        utterances=utterances,
    )
