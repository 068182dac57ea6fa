"""``onetwovla-main``: the README's first command, end to end on a CPU.

    onetwovla-main                       # Hotpot: collect, train OneTwoVLA + flat, evaluate, report
    onetwovla-main task=cocktail train_minutes=10 root=runs/cocktail
    onetwovla-main train_steps=7000      # a fixed step count instead of the wall-time budget

1. ``onetwovla-collect``: scripted-expert demonstrations with their reasoning annotation;
2. ``onetwovla-train`` for each method, side by side with one core each, each sized to
   ``train_minutes`` of wall time by measuring its own speed (``train.time_budget_s``), or
   ``train_steps`` fixed steps (the same models on any machine). With ``job_minutes`` (19 by
   default) a slow machine trains less: the budget is what is left of the job after collection,
   less an evaluation reserve: every held-out episode run to its step limit, each step costing
   ``eval_reserve`` times an evaluation step of the flat baseline measured here after the
   collection (``onetwovla.eval.probe``: the evaluator itself, a few seconds);
3. ``onetwovla-eval`` for each method on held-out seeds (collection seeds excluded);
4. one report (``report.json``, ``report.md``, plots) and the mp4 rollouts.

Models read object tokens (one token per object row of the simulator), the observation mode that
learns within minutes on two cores, and the demonstrations are then stored without camera frames
(``collect.cameras``); ``model_size=tiny_pixels`` runs the same on pixels, with the frames.
Every step resumes if the job is started again with the same arguments.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from onetwovla.cli._jobs import (
    collect_cmd,
    compose_recipe,
    eval_cmd,
    eval_reserve_s,
    job_train_budget,
    run_jobs,
    store_cameras,
    train_cmd,
    train_sizing,
)

log = logging.getLogger(__name__)


@hydra.main(config_path="../recipes", config_name="main", version_base=None)
def _main(cfg: DictConfig) -> None:
    from onetwovla.eval.episodes import EpisodeResult
    from onetwovla.eval.report import write_report

    t_start = time.perf_counter()
    if any(str(o).split("=", 1)[0].lstrip("+~") == "eval.max_steps" for o in cfg.eval_overrides):
        raise SystemExit(
            "onetwovla-main: set the evaluation's step limit with eval.max_steps=N, not in eval_overrides "
            "(the evaluation reserve is sized by it)"
        )
    root = Path(cfg.root)
    task = cfg.task
    timings = {}
    budget, sizing, size = train_sizing(cfg.train_minutes, cfg.train_steps)
    bounded = budget is not None and cfg.job_minutes is not None
    if bounded:
        size = f"up to {size}"
    print(
        f"onetwovla-main: task {task.name} ({task.id}), methods {list(cfg.methods)}, root {root}\n"
        f"  observation: object tokens"
        + ("" if cfg.model_size == "tiny" else f" ({cfg.model_size})")
        + f"; {cfg.collect.episodes} demonstrations; {size} of training per method"
        f"{' (side by side, one core each)' if cfg.parallel else ''}; {cfg.eval.episodes} held-out episodes"
        + (f"; the whole job within {cfg.job_minutes} min" if bounded else ""),
        flush=True,
    )

    # 1. demonstrations
    dataset = Path(task.dataset)
    cameras = store_cameras(cfg.collect.cameras, cfg.model_size, "collect.cameras")
    collect = collect_cmd(task, cfg.collect.episodes, cfg.collect.workers, cameras=cameras)
    print(
        f"[1/3] collecting {cfg.collect.episodes} expert episodes -> {dataset}"
        + ("" if cameras else " (object rows, no camera frames)"),
        flush=True,
    )
    timings["collect_s"] = run_jobs([collect], [root / "logs" / "collect.log"], 1, "collection")
    print(f"      done in {timings['collect_s']:.0f} s", flush=True)
    marker = dataset / "collect.json"
    if not cameras and marker.is_file() and json.loads(marker.read_text()).get("cameras", True):
        print("      (the dataset was begun with camera frames, so it keeps them)", flush=True)
    if bounded:
        # what the job bound leaves for training, less a reserve for evaluation scaled by how fast
        # this machine runs (a slow machine trains less rather than overrunning the bound)
        import gymnasium as gym

        from onetwovla.envs import env_id
        from onetwovla.eval.probe import eval_step_seconds

        recipe = compose_recipe(["method=flat", f"root={root / 'probe'}", f"model.size={cfg.model_size}"])
        recipe["task"] = OmegaConf.to_container(task, resolve=True)  # the job's task, overrides included
        copies = len(cfg.methods) if cfg.parallel else 1  # as many as will evaluate side by side
        timings["eval_step_s"] = eval_step_seconds(
            recipe,
            root / "probe",
            steps=int(cfg.probe_steps),
            num_envs=int(cfg.eval.num_envs),
            copies=copies,
        )
        # the step limit the evaluation runs at: eval.max_steps, else the task's registered one
        max_steps = int(cfg.eval.max_steps or gym.spec(env_id(task.name)).max_episode_steps)
        rounds = 1 if cfg.parallel else len(cfg.methods)
        step_s = timings["eval_step_s"]
        # every episode at its step limit at the probe's step; the reserve is eval_reserve times it
        timings["eval_limit_s"] = eval_reserve_s(1.0, step_s, cfg.eval.episodes, max_steps, rounds)
        reserve = timings["eval_reserve_s"] = cfg.eval_reserve * timings["eval_limit_s"]
        budget, floored = job_train_budget(
            cfg.train_minutes, cfg.job_minutes, time.perf_counter() - t_start, reserve
        )
        size = f"{budget / 60:.1f} min"
        print(
            f"      training sized to {size} each: what the job's {cfg.job_minutes} min leave after the "
            f"collection and an evaluation reserve of {reserve:.0f} s ({cfg.eval.episodes} episodes of up "
            f"to {max_steps} steps at {cfg.eval_reserve:g}x the {1e3 * timings['eval_step_s']:.1f} ms "
            f"a flat evaluation step measured here), at most {cfg.train_minutes} min"
            + ("; this machine is too slow to keep the bound" if floored else ""),
            flush=True,
        )

    # 2. training, one process per method
    overrides = [*cfg.train_overrides, *sizing]
    train_cmds = [train_cmd(task.id, m, root, cfg.model_size, budget, overrides) for m in cfg.methods]
    print(
        f"[2/3] training {', '.join(cfg.methods)} ({size} each); logs in {root / 'logs'}",
        flush=True,
    )
    timings["train_s"] = run_jobs(
        train_cmds,
        [root / "logs" / f"train_{m}.log" for m in cfg.methods],
        len(cfg.methods) if cfg.parallel else 1,
        "training",
    )
    trained = {}
    for m in cfg.methods:
        s = json.loads((root / task.id / m / "train_summary.json").read_text())
        trained[m] = {k: s[k] for k in ("step", "wall_s", "last_losses", "last_val")}
        print(
            f"      {m}: {s['step']} steps in {s['wall_s']:.0f} s, train loss "
            f"{s['last_losses'].get('loss', float('nan')):.3f}, "
            f"val loss {s['last_val'].get('loss', float('nan')):.3f}",
            flush=True,
        )

    # 3. evaluation on held-out seeds
    ev = cfg.eval
    extra = list(cfg.eval_overrides)
    if ev.max_steps is not None:
        extra.insert(0, f"eval.max_steps={int(ev.max_steps)}")
    eval_cmds = [
        eval_cmd(task.id, m, root, ev.episodes, ev.videos, [f"eval.num_envs={ev.num_envs}", *extra])
        for m in cfg.methods
    ]
    print(f"[3/3] evaluating on {ev.episodes} held-out episodes each", flush=True)
    timings["eval_s"] = run_jobs(
        eval_cmds,
        [root / "logs" / f"eval_{m}.log" for m in cfg.methods],
        len(cfg.methods) if cfg.parallel else 1,
        "evaluation",
    )

    summaries, episodes, videos = {}, {}, []
    for m in cfg.methods:
        rep = json.loads((root / task.id / m / "eval" / "report.json").read_text())
        summaries[m] = rep["summaries"][m]
        episodes[m] = {t: [EpisodeResult(**r) for r in rs] for t, rs in rep["episodes"][m].items()}
        videos += [r.video for rs in episodes[m].values() for r in rs if r.video]
    timings["total_s"] = time.perf_counter() - t_start
    paths = write_report(
        root / "report",
        summaries,
        episodes,
        extra={
            "timings_s": timings,
            "training": trained,
            "observation": cfg.model_size,
            "config": OmegaConf.to_container(cfg, resolve=True),
        },
    )
    print("\n" + paths["markdown"].read_text())
    print(
        f"time: collect {timings['collect_s']:.0f} s, train {timings['train_s']:.0f} s, "
        f"eval {timings['eval_s']:.0f} s, total {timings['total_s'] / 60:.1f} min"
    )
    if "eval_step_s" in timings:  # what the evaluation cost against its reserve's assumption
        steps = max(sum(r.steps for rs in episodes[m].values() for r in rs) for m in cfg.methods)
        per_step = timings["eval_s"] / max(1, steps * (1 if cfg.parallel else len(cfg.methods)))
        took = timings["eval_s"] / max(1e-9, timings["eval_limit_s"])  # in the reserve's own terms
        print(
            f"evaluation: {steps} env steps per method, {1e3 * per_step:.1f} ms each, "
            f"{per_step / timings['eval_step_s']:.1f}x the measured flat step; {timings['eval_s']:.0f} s "
            f"of its {timings['eval_reserve_s']:.0f} s reserve ({took:.2f}x every episode at its limit at "
            f"the flat step, the reserve assumed {cfg.eval_reserve:g}x)"
        )
    print("report: " + ", ".join(str(p) for p in paths.values()))
    print("videos:\n  " + "\n  ".join(videos))


def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    _main()


if __name__ == "__main__":
    main()
