"""``onetwovla-train``: train one method on one task (Hydra recipe ``recipes/config.yaml``).

    onetwovla-train task=hotpot method=onetwovla
    onetwovla-train task=hotpot method=flat train.steps=500 root=runs/study
    onetwovla-train task=hotpot method=onetwovla model.size=tiny_pixels     # pixels instead of objects

Re-running the same command resumes from the run's latest checkpoint; a command whose training
settings differ from the ones the run's ``recipe.json`` records stops with the differing keys.
"""

from __future__ import annotations

import json
import logging
import os

import hydra
from omegaconf import DictConfig, OmegaConf


@hydra.main(config_path="../recipes", config_name="config", version_base=None)
def _main(cfg: DictConfig) -> None:
    from onetwovla.train.recipe import train_from_recipe

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    res = train_from_recipe(OmegaConf.to_container(cfg, resolve=True), progress=True)
    print(
        json.dumps(
            {
                "run_dir": str(cfg.run_dir),
                "step": res.step,
                "resumed_from": res.resumed_from,
                "checkpoint": str(res.checkpoint),
                "wall_s": round(res.wall_s, 1),
                "train": res.last_losses,
                "val": res.last_val,
            },
            indent=1,
        )
    )


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    _main()


if __name__ == "__main__":
    main()
