"""``onetwovla-synth-vl``: synthetic embodied-reasoning vision-language data for co-training
(paper Sec. 3.3; ``onetwovla.vl``).

    onetwovla-synth-vl root=runs/data/vl                      # the paper's 16,000 samples; what
                                                              # method=onetwovla_vl reads (root=runs)
    onetwovla-synth-vl root=datasets/vl_small num_samples=2000 seed=1 image_size=64
    onetwovla-synth-vl root=runs/data/vl merge_with=runs/data/grounding_open_world \
        merged=runs/data/grounding_open_world_vl          # also export robot + VL as one LeRobot folder

Deterministic from ``seed``; a killed run resumes (complete shards are kept). Prints a JSON summary
with the wall time and the number of pairs per reference type.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from typing import Any

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf


@dataclass
class SynthVLConfig:
    """Options of ``onetwovla-synth-vl`` (Hydra overrides ``name=value``)."""

    root: str = "datasets/vl"
    num_samples: int = 16_000  # the paper's size
    grounding_fraction: float = 0.375  # 6,000 of 16,000 images are grounding images
    interaction_fraction: float = 0.25  # long-horizon images with an interaction turn
    image_size: int = 64
    num_objects: int = 12  # object rows: must match the robot data
    seed: int = 0
    shard_size: int = 1000
    fisheye_prob: float = 0.3
    gripper_prob: float = 0.3
    merge_with: str | None = None  # a robot dataset folder: also write robot + VL episodes into `merged`
    merged: str | None = None  # the merged folder (LeRobot episodes; onetwovla.vl.export)
    merge_limit: int | None = None  # at most this many VL samples in the merged folder
    hydra: Any = field(default_factory=lambda: {"run": {"dir": "."}, "output_subdir": None})
    defaults: list[Any] = field(
        default_factory=lambda: [
            "_self_",
            {"override hydra/hydra_logging": "disabled"},
            {"override hydra/job_logging": "disabled"},
        ]
    )


def run(cfg: SynthVLConfig) -> dict:
    import torch
    from tqdm import tqdm

    from onetwovla.vl.augment import AugmentConfig
    from onetwovla.vl.generator import VLConfig, write_vl_dataset

    torch.set_num_threads(1)
    vl = VLConfig(
        num_samples=cfg.num_samples,
        grounding_fraction=cfg.grounding_fraction,
        interaction_fraction=cfg.interaction_fraction,
        image_size=cfg.image_size,
        num_objects=cfg.num_objects,
        seed=cfg.seed,
        shard_size=cfg.shard_size,
        augment=AugmentConfig(fisheye_prob=cfg.fisheye_prob, gripper_prob=cfg.gripper_prob),
    )
    with tqdm(total=vl.num_samples, desc="synthesize", unit="img") as bar:
        summary = write_vl_dataset(cfg.root, vl, progress=bar.update)
    if cfg.merge_with or cfg.merged:
        if not (cfg.merge_with and cfg.merged):
            raise ValueError("merging needs both merge_with=<robot dataset> and merged=<output folder>")
        from onetwovla.data.storage import DemoDataset
        from onetwovla.vl.export import merge_into_dataset

        n_vl = min(summary["samples"], cfg.merge_limit or summary["samples"])
        with tqdm(total=DemoDataset(cfg.merge_with).num_episodes + n_vl, desc="merge", unit="ep") as bar:
            summary["merged"] = merge_into_dataset(
                cfg.merge_with, cfg.root, cfg.merged, limit=cfg.merge_limit, progress=bar.update
            )
    return summary


ConfigStore.instance().store(name="synth_vl", node=SynthVLConfig)


@hydra.main(config_name="synth_vl", config_path=None, version_base=None)
def _main(cfg) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:  # LeRobot's per-episode "Map" bars would drown the progress bar
        import datasets

        datasets.disable_progress_bars()
    except ImportError:
        pass
    print(json.dumps(run(OmegaConf.to_object(cfg))))


def main() -> None:
    """Console entry point ``onetwovla-synth-vl``."""
    _main()


if __name__ == "__main__":
    main()
