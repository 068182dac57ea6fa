import os
from pathlib import Path

import pytest
import torch

RECIPES = Path(__file__).resolve().parents[2] / "onetwovla" / "recipes"
TASKS = sorted(p.stem for p in (RECIPES / "task").glob("*.yaml"))
METHODS = sorted(p.stem for p in (RECIPES / "method").glob("*.yaml"))


def compose(overrides=(), name="config"):
    from hydra import compose as _compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(RECIPES), version_base=None):
        cfg = _compose(config_name=name, overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.fixture(scope="session")
def hotpot_dataset(tmp_path_factory):
    """Two Hotpot expert episodes (one with the interaction) written by the collection code."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    torch.set_num_threads(1)
    from onetwovla.cli.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("data") / "hotpot"
    collect(
        CollectConfig(
            task="Hotpot",
            episodes=2,
            root=str(root),
            seed=0,
            interaction=0.5,
            workers=1,
            hydra=None,
            defaults=[],
        )
    )
    return root
