"""``onetwovla-main``: the README's first command, end to end on a CPU.

    onetwovla-main                       # Hotpot: collect, train OneTwoVLA + flat, evaluate, report
    onetwovla-main task=cocktail train_minutes=10 root=runs/cocktail
    onetwovla-main train_steps=7000      # a fixed step count instead of the wall-time budget

1. ``onetwovla-collect``: scripted-expert demonstrations with their reasoning annotation;
2. ``onetwovla-train`` for each method, side by side with one core each, each sized to
   ``train_minutes`` of wall time by measuring its own speed (``train.time_budget_s``), or
   ``train_steps`` fixed steps (the same models on any machine). With ``job_minutes`` (19 by
   default) a slow machine trains less: the budget is what is left of the job after collection,
   less an evaluation reserve of ``eval_reserve`` times the collection's time;
3. ``onetwovla-eval`` for each method on held-out seeds (collection seeds excluded);
4. one report (``report.json``, ``report.md``, plots) and the mp4 rollouts.

Models read object tokens (one token per object row of the simulator), the observation mode that
learns within minutes on two cores; ``model_size=tiny_pixels`` runs the same on pixels.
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

from onetwovla.cli._jobs import collect_cmd, eval_cmd, job_train_budget, run_jobs, train_cmd, train_sizing

log = logging.getLogger(__name__)


@hydra.main(config_path="../recipes", config_name="main", version_base=None)
def _main(cfg: DictConfig) -> None:
    from onetwovla.eval.episodes import EpisodeResult
    from onetwovla.eval.report import write_report

    t_start = time.perf_counter()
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
    collect = collect_cmd(task, cfg.collect.episodes, cfg.collect.workers)
    print(f"[1/3] collecting {cfg.collect.episodes} expert episodes -> {dataset}", flush=True)
    timings["collect_s"] = run_jobs([collect], [root / "logs" / "collect.log"], 1, "collection")
    print(f"      done in {timings['collect_s']:.0f} s", flush=True)
    if bounded:
        # what the job bound leaves for training, with a reserve for evaluation scaled by how fast
        # this machine collected (a slow machine trains less rather than overrunning the bound)
        budget, floored = job_train_budget(
            cfg.train_minutes,
            cfg.job_minutes,
            time.perf_counter() - t_start,
            timings["collect_s"],
            cfg.eval_reserve,
        )
        size = f"{budget / 60:.1f} min"
        print(
            f"      training sized to {size} each: what the job's {cfg.job_minutes} min leave after the "
            f"collection and an evaluation reserve of {cfg.eval_reserve:g}x its time, at most "
            f"{cfg.train_minutes} min" + ("; this machine is too slow to keep the bound" if floored else ""),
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
    print("report: " + ", ".join(str(p) for p in paths.values()))
    print("videos:\n  " + "\n  ".join(videos))


def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    _main()


if __name__ == "__main__":
    main()
