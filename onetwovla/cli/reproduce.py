"""Reproduce the capability table (paper Sec. 4) in simulation: every task x OneTwoVLA / flat / dual-system.

    onetwovla-reproduce
    onetwovla-reproduce tasks=[hotpot,grounding_single] train_steps=20000
    onetwovla-reproduce train_steps=null train_minutes=20   # each run sized to 20 min of wall time

For each task recipe: collect its demonstrations, train every method (the dual-system's System
One with the next-step prefix; its System Two is the task's OneTwoVLA model), evaluate all on
held-out seeds; then one report with the capability rows and the paper's targets. Each stage is
skipped or resumed when its output exists, so an interrupted study continues where it stopped.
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
    eval_overrides,
    run_jobs,
    store_cameras,
    train_cmd,
    train_sizing,
)

LONG_HORIZON = ("hotpot", "cocktail", "tomato_egg")
TARGETS = {
    "long_horizon_avg": ">= 85%, and >= 25 points above flat",
    "recovery": ">= 80% of injected errors recovered",
    "recovery_streaks": "(the same per streak: a miss and its retries' misses count one)",
    "interaction": ">= 95% of interactions handled",
    "interaction_followed": "(no target: the request carried out, success or not)",
    "grounding_single": ">= 85%, flat <= 20%",
}


def _task_cfg(task_id: str, root: Path) -> dict:
    return compose_recipe([f"task={task_id}", f"root={root}"])["task"]


def _eval_settings(cfg: dict) -> dict:
    """What decides an evaluation's outcome: the evaluator's settings (videos aside) and the method's."""
    return {
        "eval": {k: v for k, v in cfg["eval"].items() if k != "videos"},
        "method": cfg["method"],
    }


def _trained(run: Path, steps: int | None, settings: dict | None = None) -> bool:
    """Whether ``run`` holds a finished training; with a fixed step count, one of that many steps,
    and with ``settings`` (:func:`onetwovla.train.recipe.training_settings` of the recipe the study
    would train), one its recipe file says was trained with them. A run of another length or other
    settings under the same root is an error, not silently reused; a run without a recipe file
    (older) is judged by its steps alone."""
    from onetwovla.train.recipe import RECIPE_FILE, recorded_differences

    summary = run / "train_summary.json"
    if not summary.is_file():
        return False
    done = json.loads(summary.read_text())["step"]
    if steps is not None and done != int(steps):
        raise SystemExit(
            f"{summary}: a run of {done} steps, but this study trains {int(steps)}: "
            "give the study another root, or remove that run"
        )
    recipe = run / RECIPE_FILE
    if settings is not None and recipe.is_file():
        diff = recorded_differences(recipe, settings)
        if diff:
            raise SystemExit(
                f"{recipe}: a run trained with other settings than this study's ({'; '.join(diff[:4])}): "
                "give the study another root, or remove that run"
            )
    return True


def _evaluated(run: Path, episodes: int, settings: dict | None = None) -> bool:
    """An evaluation report with ``episodes`` episodes, written after the run's last training and,
    when ``settings`` is given (see ``_eval_settings``), by an evaluation with those settings."""
    rep, trained = run / "eval" / "report.json", run / "train_summary.json"
    if not (rep.is_file() and trained.is_file()) or rep.stat().st_mtime < trained.stat().st_mtime:
        return False
    report = json.loads(rep.read_text())
    summaries = list(report["summaries"].values())
    if not summaries or any(s["episodes"] != episodes for per in summaries for s in per.values()):
        return False
    return settings is None or ("config" in report and _eval_settings(report["config"]) == settings)


def capability_rows(summaries: dict[str, dict[str, dict]]) -> dict[str, dict[str, float | None]]:
    """The paper's capability rows from ``{method: {task_id: summary}}``."""
    rows: dict[str, dict[str, float | None]] = {}
    for m, per in summaries.items():
        lh = [per[t]["success_rate"] for t in LONG_HORIZON if t in per]
        err = sum(per[t]["errors_injected"] for t in per)
        rec = sum(per[t]["errors_recovered"] for t in per)
        streaks = sum(per[t].get("error_streaks", 0) for t in per)
        s_rec = sum(per[t].get("streaks_recovered", 0) for t in per)
        inter = sum(per[t]["interactions"] for t in per)
        handled = sum(per[t]["interactions_handled"] for t in per)
        followed = sum(per[t].get("interactions_followed", 0) for t in per)
        rows[m] = {
            "long_horizon_avg": sum(lh) / len(lh) if lh else None,
            "recovery": rec / err if err else None,
            "recovery_streaks": s_rec / streaks if streaks else None,
            "interaction": handled / inter if inter else None,
            "interaction_followed": followed / inter if inter else None,
            "grounding_single": per["grounding_single"]["success_rate"]
            if "grounding_single" in per
            else None,
        }
    return rows


def capability_table(rows: dict[str, dict[str, float | None]]) -> str:
    cols = list(TARGETS)
    lines = ["| method | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for m, r in rows.items():
        cells = ["-" if r[c] is None else f"{100 * r[c]:.0f}%" for c in cols]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines.append("| paper target | " + " | ".join(TARGETS[c] for c in cols) + " |")
    return "\n".join(lines)


@hydra.main(config_path="../recipes", config_name="reproduce", version_base=None)
def _main(cfg: DictConfig) -> None:
    from onetwovla.eval.episodes import EpisodeResult
    from onetwovla.eval.report import write_report
    from onetwovla.train.recipe import training_settings

    t0 = time.perf_counter()
    root = Path(cfg.root)
    logs = root / "logs"
    methods = list(cfg.methods)
    tasks = {t: _task_cfg(t, root) for t in cfg.tasks}
    timings: dict[str, float] = {}

    cameras = store_cameras(cfg.collect_cameras, cfg.model_size, "collect_cameras")
    cmds, lgs = [], []
    for tid, t in tasks.items():
        n = t["collect"]["episodes"] if cfg.collect_episodes is None else cfg.collect_episodes
        cmds.append(collect_cmd(t, n, cfg.collect_workers, cameras=cameras))
        lgs.append(logs / f"collect_{tid}.log")
    print(f"collecting {len(cmds)} datasets under {root / 'data'}", flush=True)
    timings["collect_s"] = run_jobs(cmds, lgs, 1, "collection")

    budget, sizing, size = train_sizing(cfg.train_minutes, cfg.train_steps)
    overrides = [*cfg.train_overrides, *sizing]
    order = [m for m in methods if m != "dual_system"] + [m for m in methods if m == "dual_system"]
    cmds, lgs = [], []
    for tid in tasks:
        for m in order:
            cmd = train_cmd(tid, m, root, cfg.model_size, budget, overrides)
            # the recipe this training composes (the overrides after the module's name)
            settings = training_settings(compose_recipe(cmd[3:]))
            if _trained(root / tid / m, cfg.train_steps, settings):
                continue
            cmds.append(cmd)
            lgs.append(logs / f"train_{tid}_{m}.log")
    print(f"training {len(cmds)} runs ({size} each, {cfg.max_parallel} at a time)", flush=True)
    timings["train_s"] = run_jobs(cmds, lgs, int(cfg.max_parallel), "training")

    cmds, lgs = [], []
    for tid in tasks:
        for m in methods:
            args = (tid, m, root, int(cfg.eval_episodes), int(cfg.eval_videos), cfg.eval_overrides)
            # the recipe this evaluation composes: a report of other settings is not reused
            expected = _eval_settings(compose_recipe(eval_overrides(*args)))
            if _evaluated(root / tid / m, int(cfg.eval_episodes), expected):
                continue
            cmds.append(eval_cmd(*args))
            lgs.append(logs / f"eval_{tid}_{m}.log")
    print(f"evaluating {len(cmds)} (task, method) pairs on {cfg.eval_episodes} held-out episodes", flush=True)
    timings["eval_s"] = run_jobs(cmds, lgs, int(cfg.max_parallel), "evaluation")

    summaries: dict[str, dict[str, dict]] = {m: {} for m in methods}
    episodes: dict[str, dict[str, list]] = {m: {} for m in methods}
    for tid in tasks:
        for m in methods:
            rep = json.loads((root / tid / m / "eval" / "report.json").read_text())
            ((task_name, s),) = rep["summaries"][m].items()
            summaries[m][tid] = s
            episodes[m][tid] = [EpisodeResult(**r) for r in rep["episodes"][m][task_name]]
    rows = capability_rows(summaries)
    timings["total_s"] = time.perf_counter() - t0
    paths = write_report(
        root / "report",
        summaries,
        episodes,
        extra={
            "capabilities": rows,
            "targets": TARGETS,
            "timings_s": timings,
            "config": OmegaConf.to_container(cfg, resolve=True),
        },
    )
    cap = capability_table(rows)
    (root / "report" / "capabilities.md").write_text(cap + "\n")
    print("\n" + paths["markdown"].read_text() + "\n" + cap)
    print(f"\ntotal {timings['total_s'] / 60:.0f} min; report in {root / 'report'}")


def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    _main()


if __name__ == "__main__":
    main()
