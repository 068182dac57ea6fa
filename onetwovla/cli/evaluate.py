"""``onetwovla-eval``: evaluate a trained method on held-out seeds (Hydra recipe ``recipes/config.yaml``).

    onetwovla-eval task=hotpot method=onetwovla eval.episodes=20
    onetwovla-eval task=hotpot_recovery method=flat
    onetwovla-eval task=hotpot method=dual_system method.dual.call_every=10

Writes ``<run_dir>/eval/report.{json,md}`` (``eval.out_dir=...`` elsewhere), plots and mp4
rollouts; prints the table.
"""

from __future__ import annotations

import json
import logging
import os

import hydra
from omegaconf import DictConfig, OmegaConf


@hydra.main(config_path="../recipes", config_name="config", version_base=None)
def _main(cfg: DictConfig) -> None:
    from onetwovla.eval.recipe import evaluate_from_recipe

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    summary, results, paths = evaluate_from_recipe(OmegaConf.to_container(cfg, resolve=True), progress=True)
    print(paths["markdown"].read_text())
    print(json.dumps({k: str(v) for k, v in paths.items()}, indent=1))
    videos = [r.video for r in results if r.video]
    if videos:
        print("videos:\n  " + "\n  ".join(videos))


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    _main()


if __name__ == "__main__":
    main()
