"""Recipe paths and a Hydra compose helper for the recipe tests (a uniquely named module: test
folders each have a conftest, so ``from conftest import ...`` could pick another folder's)."""

from pathlib import Path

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
