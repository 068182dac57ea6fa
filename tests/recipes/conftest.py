import os

import pytest
import torch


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
