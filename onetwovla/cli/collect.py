"""``onetwovla-collect``: scripted-expert demonstrations with their reasoning annotation, written as
a LeRobot dataset (paper Sec. 3.2; the simulated stand-in for teleoperated data and VLM labels).

    onetwovla-collect task=Hotpot episodes=100 root=datasets/hotpot seed=0 failures=0.3 interaction=0.2
    onetwovla-collect recipe=grounding_single root=datasets/grounding_single

* ``recipe``: a task recipe's id (``recipes/task/<id>.yaml``): its env and its ``collect`` block
  (episodes, seed, failures, interaction, object rows, env switches) become the defaults, so the
  data match what the recipe trains and evaluates on; options given on the command line still
  win; ``root`` defaults to ``datasets/<id>``;

* ``failures``: fraction of episodes with the task's injected failure (Hotpot: misaligned strainer
  grasp; TomatoEgg: oil bottle slip), so the data holds recovery behaviour;
* ``interaction``: fraction of episodes with the task's interaction (Hotpot: "Could you also dip
  another vegetable for me?"; Cocktail: half "Make me a cocktail." to be clarified, half the
  orange-to-lemon vodka interruption);
* deterministic from ``seed``: episode ``i`` draws its variant and env seeds from ``(seed, i)``,
  so the same command writes the same dataset, and a killed run resumes where its last commit
  ended (``DemoWriter``), producing the same episodes it would have without the interruption;
* ``workers`` > 1 rolls out in parallel processes; episodes are written in order;
* ``cameras=false`` stores no camera frames (the env renders none): a dataset for object-token
  models only, collected several times faster (the main job's default in object mode).

The summary printed at the end gives ``rollout_s_per_step``: the workers' wall time per simulated
step (failed attempts included), a measure of this machine's speed (docs/results.md compares it
with the main job's evaluation cost per step; the job's reserve comes from an evaluation step it
measures, ``onetwovla.eval.probe``).
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

log = logging.getLogger(__name__)

FAILURE_KWARG = {"Hotpot": "misalign_prob", "TomatoEgg": "slip_prob"}


@dataclass
class CollectConfig:
    """Options of ``onetwovla-collect`` (every field is a Hydra override ``name=value``)."""

    task: str = "Hotpot"  # one of onetwovla.envs.TASKS
    recipe: str | None = None  # a task recipe id: its env and collect block as defaults
    episodes: int = 10  # episodes the dataset should hold when done (resume continues to this count)
    root: str = "datasets/${task}"  # dataset folder
    seed: int = 0
    failures: float = 0.0  # fraction of episodes with the injected failure (0..1)
    interaction: float = 0.0  # fraction of episodes with human interaction (0..1)
    image_size: int = 64
    num_objects: int = 12  # object rows K
    workers: int = 1
    commit_every: int = 10  # episodes between durable commits
    use_videos: bool = False  # store camera frames as AV1 videos instead of PNG images
    cameras: bool = True  # store camera frames (false: none rendered; object-token models only)
    max_attempts: int = 5  # rollouts tried per episode before giving up (unsuccessful ones are skipped)
    noise: float = 0.0015  # expert action noise (m per step), part of the recorded actions
    perturb: float = 0.0  # DART: executed-only translation noise (m per step) on the expert's free moves
    env: dict[str, Any] = field(default_factory=dict)  # extra env constructor kwargs
    hydra: Any = field(default_factory=lambda: {"run": {"dir": "."}, "output_subdir": None})
    defaults: list[Any] = field(
        default_factory=lambda: [
            "_self_",
            {"override hydra/hydra_logging": "disabled"},
            {"override hydra/job_logging": "disabled"},
        ]
    )


def episode_variant(
    task: str, seed: int, index: int, failures: float, interaction: float
) -> tuple[dict, list[int]]:
    """Env kwargs and the env seeds of the attempts for episode ``index`` (pure function of its inputs)."""
    rng = np.random.default_rng([int(seed), int(index)])
    fail = bool(rng.random() < failures)
    inter = bool(rng.random() < interaction)
    pick = float(rng.random())
    seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=16)]
    kw: dict[str, Any] = {}
    if task in FAILURE_KWARG:
        kw[FAILURE_KWARG[task]] = 1.0 if fail else 0.0
    if inter and task == "Hotpot":
        kw["interaction"] = True
    elif inter and task == "Cocktail":
        kw["ask" if pick < 0.5 else "interruption"] = True
    return kw, seeds


def from_recipe(cfg: CollectConfig, given: set[str] = frozenset()) -> CollectConfig:
    """``cfg`` with its task recipe's env and ``collect`` block filled in where the command line
    gave no value (``given``: the option names it set); ``cfg`` itself when it names no recipe.
    The result names no recipe (its values are filled in), which is what :func:`collect` takes."""
    if cfg.recipe is None:
        return cfg
    import dataclasses

    import onetwovla.recipes

    folder = Path(onetwovla.recipes.__file__).parent / "task"
    path = folder / f"{cfg.recipe}.yaml"
    if not path.is_file():
        known = sorted(q.stem for q in folder.glob("*.yaml"))
        raise ValueError(f"recipe={cfg.recipe!r}: no task recipe {path}; known: {known}")
    task = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    block = dict(task.get("collect") or {})
    fields = {f.name for f in dataclasses.fields(CollectConfig)} - {
        "task",
        "recipe",
        "root",
        "hydra",
        "defaults",
    }
    unknown = sorted(set(block) - fields)
    if unknown:
        raise ValueError(
            f"{path}: collect options {unknown} are not onetwovla-collect options {sorted(fields)}"
        )
    name = task.get("name")
    if "task" in given and cfg.task != name:
        raise ValueError(
            f"recipe={cfg.recipe} collects task {name} ({path}), the command line says task={cfg.task}: "
            "give one of them"
        )
    out = {"task": name, "recipe": None}
    if "root" not in given:
        out["root"] = f"datasets/{cfg.recipe}"
    for k, v in block.items():
        if k == "env":
            out["env"] = {**dict(v or {}), **dict(cfg.env)}  # the command line's switches win
        elif k not in given:
            out[k] = v
    return dataclasses.replace(cfg, **out)


def _given_options() -> set[str]:
    """Top-level option names set on this run's command line (``+env.x=1`` -> ``env``)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(HydraConfig.get().overrides.task))
    return {o.key_or_group.split(".", 1)[0] for o in parsed}


_ENVS: dict = {}


def _rollout(job: tuple) -> dict:
    """Worker: roll out episode ``index`` (tries up to ``max_attempts`` seeds) and annotate it."""
    import gymnasium as gym
    import torch

    import onetwovla.envs
    from onetwovla.envs.annotate import annotate
    from onetwovla.envs.rollout import run_expert

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    cfg, index = job
    kw, seeds = episode_variant(cfg["task"], cfg["seed"], index, cfg["failures"], cfg["interaction"])
    kwargs = {**cfg["env"], **kw, "image_size": cfg["image_size"], "num_objects": cfg["num_objects"]}
    if not cfg["cameras"]:
        kwargs["render_cameras"] = False
    key = json.dumps(kwargs, sort_keys=True)
    if key not in _ENVS:
        _ENVS[key] = gym.make(onetwovla.envs.env_id(cfg["task"]), **kwargs)
    env = _ENVS[key]
    out = {"index": index, "arrays": None, "annotation": None, "seed": None, "variant": kw, "steps": 0}
    for attempt, s in enumerate(seeds[: cfg["max_attempts"]]):
        demo = run_expert(env, seed=s, noise=cfg["noise"], perturb=cfg["perturb"])
        out["steps"] += len(demo.arrays["action"])
        out["attempt"] = attempt
        if demo.success:
            arrays = demo.arrays
            if not cfg["cameras"]:  # blank frames: not worth sending to the writer
                arrays = {k: v for k, v in arrays.items() if not k.startswith("images")}
            out.update(arrays=arrays, annotation=annotate(demo, episode=index), seed=s)
            break
    else:
        out["attempt"] = cfg["max_attempts"]
    out["rollout_s"] = time.perf_counter() - t0
    return out


def collect(cfg: CollectConfig) -> dict:
    """Collect until ``cfg.root`` holds ``cfg.episodes`` episodes; returns a summary dict."""
    from tqdm import tqdm

    import onetwovla.envs
    from onetwovla.data import keys
    from onetwovla.data.storage import DemoWriter, demo_features
    from onetwovla.envs.base import OBJECT_DIM, PROPRIO_DIM

    if cfg.recipe is not None:
        raise ValueError(f"recipe={cfg.recipe!r}: fill it in first, collect(from_recipe(cfg, given))")
    if cfg.task not in onetwovla.envs.TASKS:
        raise ValueError(f"task={cfg.task!r} is not one of {sorted(onetwovla.envs.TASKS)}")
    for name in ("failures", "interaction"):
        v = float(getattr(cfg, name))
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"{name}={v} must lie in [0, 1]")
    if float(cfg.perturb) < 0:
        raise ValueError(f"perturb={cfg.perturb} must be >= 0 (m per step)")
    root = Path(cfg.root)
    # the settings that decide the episodes' content (a resume must use the same ones)
    ignore = ("episodes", "workers", "root", "commit_every", "recipe", "hydra", "defaults")
    settings = {k: v for k, v in asdict(cfg).items() if k not in ignore}
    settings["env"] = dict(settings["env"])
    marker = root / "collect.json"
    if marker.exists():
        # datasets collected before the cameras option had their frames, before perturb none
        old = {"cameras": True, "perturb": 0.0, **json.loads(marker.read_text())}
        if old["cameras"] and not settings["cameras"] and {**old, "cameras": False} == settings:
            # frames serve an object-token model too: keep the dataset's layout
            log.info("%s holds camera frames: its new episodes get them too (cameras=false asked)", root)
            settings["cameras"] = True
        if old != settings:
            raise ValueError(
                f"{root} was collected with other settings {old}; resuming needs the same ones "
                f"(got {settings})"
            )
    features = demo_features(
        cfg.image_size,
        proprio_dim=PROPRIO_DIM,
        action_dim=7,
        max_objects=cfg.num_objects,
        object_dim=OBJECT_DIM,
        cameras=keys.CAMERAS if settings["cameras"] else (),
        use_videos=cfg.use_videos,
    )
    writer = DemoWriter.open_or_create(
        root, features, commit_every=cfg.commit_every, use_videos=cfg.use_videos
    )
    marker.write_text(json.dumps(settings, indent=1))
    start = writer.num_episodes
    todo = list(range(start, int(cfg.episodes)))
    job_cfg = {**settings, "max_attempts": cfg.max_attempts}
    skipped = 0
    frames = 0
    rollout_s, steps = 0.0, 0
    try:
        jobs = [(job_cfg, i) for i in todo]
        if cfg.workers > 1 and len(todo) > 1:
            ctx = mp.get_context("spawn")
            pool = ctx.Pool(cfg.workers)
            results = pool.imap(_rollout, jobs)
        else:
            pool = None
            results = map(_rollout, jobs)
        with tqdm(total=len(todo), desc=f"collect {cfg.task}", unit="ep", initial=0) as bar:
            for res in results:
                bar.update(1)
                rollout_s += res["rollout_s"]
                steps += res["steps"]
                if res["arrays"] is None:
                    skipped += 1
                    log.warning(
                        "episode %d: no successful rollout in %d attempts; skipped",
                        res["index"],
                        res["attempt"],
                    )
                    continue
                writer.add_episode(res["arrays"], res["annotation"])
                frames += len(res["arrays"]["action"])
        if pool is not None:
            pool.close()
            pool.join()
    finally:
        writer.close()
    return {
        "root": str(root),
        "episodes": writer.num_episodes,
        "new_episodes": len(todo) - skipped,
        "skipped": skipped,
        "new_frames": frames,
        "cameras": settings["cameras"],
        "rollout_s_per_step": rollout_s / steps if steps else None,
    }


ConfigStore.instance().store(name="collect", node=CollectConfig)


@hydra.main(config_name="collect", config_path=None, version_base=None)
def _main(cfg) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:  # LeRobot's per-episode "Map" bars would drown the collection progress bar
        import datasets

        datasets.disable_progress_bars()
    except ImportError:
        pass
    conf = from_recipe(OmegaConf.to_object(cfg), _given_options())
    summary = collect(conf)
    print(json.dumps(summary))


def main() -> None:
    """Console entry point ``onetwovla-collect``."""
    _main()


if __name__ == "__main__":
    main()
