"""A tiny gymnasium env with the package's observation contract, for policy tests (no MuJoCo)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

K, D_OBJ = 4, 6


class FakeTask(gym.Env):
    """The gripper must reach x = 1 along one axis; a human speaks at step 3 and hears the robot."""

    def __init__(self, horizon: int = 12, image_size: int = 8) -> None:
        img = gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(
            {
                "base_image": img,
                "wrist_image": img,
                "objects": gym.spaces.Box(-np.inf, np.inf, (K, D_OBJ), np.float32),
                "proprio": gym.spaces.Box(-np.inf, np.inf, (7,), np.float32),
                "instruction": gym.spaces.Text(128, min_length=0),
                "human_utterance": gym.spaces.Text(128, min_length=0),
                "utterance_count": gym.spaces.Discrete(64),
            }
        )
        self.action_space = gym.spaces.Box(-1, 1, (7,), np.float32)
        self.horizon = horizon
        self.heard: list[str] = []
        self.resets = 0

    def _obs(self):
        objects = np.zeros((K, D_OBJ), np.float32)
        objects[0, :3] = [1.0, 1.0, self.goal]
        proprio = np.zeros(7, np.float32)
        proprio[0] = self.x
        proprio[6] = 0.04
        img = np.full(self.observation_space["base_image"].shape, int(self.t) % 255, np.uint8)
        return {
            "base_image": img,
            "wrist_image": img.copy(),
            "objects": objects,
            "proprio": proprio,
            "instruction": f"Reach {self.goal:.1f}.",
            "human_utterance": self.utt,
            "utterance_count": self.count,
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        self.goal = float(self.np_random.uniform(0.5, 1.5))
        self.x, self.t, self.utt, self.count = 0.0, 0, "", 0
        self.heard = []
        return self._obs(), {"success": False}

    def say(self, text):
        self.heard.append(text)

    def step(self, action):
        self.t += 1
        self.x += float(action[0])
        if self.t == 3:
            self.utt, self.count = "Hurry up.", 1
        success = abs(self.x - self.goal) < 0.05
        return self._obs(), float(success), bool(success), self.t >= self.horizon, {"success": success}
