"""Recipe paths and a Hydra compose helper for the recipe tests (a uniquely named module: test
folders each have a conftest, so ``from conftest import ...`` could pick another folder's)."""

import dataclasses
from pathlib import Path

RECIPES = Path(__file__).resolve().parents[2] / "onetwovla" / "recipes"
TASKS = sorted(p.stem for p in (RECIPES / "task").glob("*.yaml"))
METHODS = sorted(p.stem for p in (RECIPES / "method").glob("*.yaml"))

# recipe overrides for a two-step training and a one-episode, 12-step evaluation
TINY = [
    "train.steps=2",
    "train.batch_size=4",
    "train.log_every=1",
    "train.checkpoint_every=2",
    "train.val_every=2",
    "train.val_batches=1",
    "val_fraction=0.5",
    "eval.episodes=1",
    "eval.max_steps=12",
    "eval.videos=0",
    "eval.num_envs=1",
    "threads=1",
]


def collect_hotpot(root, **options) -> dict:
    """Two Hotpot expert episodes (one with the interaction) into ``root``, written by the
    collection code; ``options``: further ``CollectConfig`` fields (``cameras=False``)."""
    import os

    import torch

    os.environ.setdefault("MUJOCO_GL", "egl")
    torch.set_num_threads(1)
    from onetwovla.cli.collect import CollectConfig, collect

    cfg = CollectConfig(
        task="Hotpot", episodes=2, root=str(root), seed=0, interaction=0.5, workers=1, hydra=None, defaults=[]
    )
    return collect(dataclasses.replace(cfg, **options))


def compose(overrides=(), name="config"):
    from hydra import compose as _compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(RECIPES), version_base=None):
        cfg = _compose(config_name=name, overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)
