"""A policy that reads no camera: the env renders only the recorded episodes, and nothing else changes."""

import gymnasium as gym
import numpy as np

import onetwovla.envs  # noqa: F401
from onetwovla.eval.evaluator import CamerasOnlyFor


def _blank(obs) -> bool:
    return not obs["base_image"].any() and not obs["wrist_image"].any()


def test_cameras_render_only_for_the_given_seeds():
    plain = gym.make("onetwovla/GroundingSingle-v0")
    env = CamerasOnlyFor(gym.make("onetwovla/GroundingSingle-v0"), seeds=[5])
    action = np.zeros(plain.action_space.shape, np.float32)
    for seed, recorded in ((5, True), (6, False), (5, True), (None, False)):
        obs, _ = env.reset(seed=seed)
        ref, _ = plain.reset(seed=seed)
        assert _blank(obs) is not recorded
        if recorded:
            np.testing.assert_array_equal(obs["base_image"], ref["base_image"])
        if seed is not None:  # the episode is the same with or without its frames
            np.testing.assert_array_equal(obs["objects"], ref["objects"])
            for _ in range(3):
                obs, *_ = env.step(action)
                ref, *_ = plain.step(action)
            assert _blank(obs) is not recorded
            np.testing.assert_array_equal(obs["objects"], ref["objects"])
            np.testing.assert_array_equal(obs["proprio"], ref["proprio"])


def test_an_env_made_blank_stays_blank():
    env = CamerasOnlyFor(gym.make("onetwovla/GroundingSingle-v0", render_cameras=False), seeds=[5])
    obs, _ = env.reset(seed=5)
    assert _blank(obs)
