"""Synthetic samples as LeRobot episodes next to robot demonstrations, and the OneTwoVLA-VL method
file of the recipes (paper Sec. 3.3 / 4.4)."""

from pathlib import Path

import numpy as np
import pytest

import onetwovla
from onetwovla.data.samples import FrameSource
from onetwovla.data.storage import DemoDataset, DemoWriter, demo_features
from onetwovla.data.synthetic import long_horizon_annotation, random_frames
from onetwovla.envs.base import OBJECT_DIM
from onetwovla.vl.export import merge_into_dataset
from onetwovla.vl.generator import VLConfig, write_vl_dataset


def test_merge_robot_and_vision_language_episodes(tmp_path):
    robot = tmp_path / "robot"
    rng = np.random.default_rng(0)
    with DemoWriter.create(robot, demo_features(16, max_objects=12, object_dim=OBJECT_DIM)) as w:
        for e in range(2):
            a = random_frames(40, rng, image_size=16, max_objects=12, object_dim=OBJECT_DIM)
            w.add_episode(a, long_horizon_annotation(e, 40))
    write_vl_dataset(tmp_path / "vl", VLConfig(num_samples=5, image_size=16, seed=0))
    out = merge_into_dataset(robot, tmp_path / "vl", tmp_path / "merged", limit=4)
    assert out == {"root": str(tmp_path / "merged"), "robot_episodes": 2, "vision_language_episodes": 4}
    ds = DemoDataset(tmp_path / "merged")
    assert ds.num_episodes == 6
    assert [a.vision_language for a in ds.annotations] == [False, False, True, True, True, True]
    assert ds.annotations[3].episode == 3 and ds.annotations[3].intervals[0].grounding
    src = FrameSource.from_dataset(ds)
    assert src.vision_language.sum() == 4 and len(src) == 80 + 4 * 2
    with pytest.raises(ValueError, match="object rows"):
        write_vl_dataset(tmp_path / "vl8", VLConfig(num_samples=2, image_size=16, num_objects=8))
        merge_into_dataset(robot, tmp_path / "vl8", tmp_path / "bad")


def test_onetwovla_vl_method_composes():
    from hydra import compose, initialize_config_dir

    recipes = Path(onetwovla.__file__).parent / "recipes"
    with initialize_config_dir(config_dir=str(recipes), version_base=None):
        cfg = compose("config", overrides=["task=grounding_open_world", "method=onetwovla_vl"])
        base = compose("config", overrides=["task=grounding_open_world", "method=onetwovla"])
    assert cfg.method.name == "onetwovla_vl" and cfg.method.prefix_mode == base.method.prefix_mode
    assert cfg.method.policy == base.method.policy and cfg.method.loss == base.method.loss
    assert cfg.sample.vl_ratio == 0.25 and cfg.method.vl.ratio == 0.25
    assert cfg.task.dataset == base.task.dataset  # the robot data; the VL shards are a second source
    assert cfg.method.vl.data.endswith("data/vl")
    assert cfg.run_dir.endswith("grounding_open_world/onetwovla_vl")
    assert "vl_ratio" not in base.sample
