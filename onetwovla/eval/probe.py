"""What an evaluation env step costs on this machine, measured before any model is trained.

A job that bounds its wall time (``onetwovla-main``) has to reserve its evaluation's time before it
trains. An env step with a policy in the loop costs the simulation, TorchRL's env and collector
machinery and the model's calls, and how these compare differs between CPUs (the scripted expert
alone ran 0.30-0.45 ms per step on one 2-core VM and 1.2-2.1 ms on another, whose evaluations cost
35x and 13-25x that).
So the measure is the evaluator itself: :func:`eval_step_seconds` trains the flat baseline for one
step on the job's dataset (an untrained flat model costs what a trained one does: it acts at every
query, and its calls are the same matmuls) and runs the evaluator on ``num_envs`` envs for
``steps`` steps each. The time includes the envs' start-up, spread over the steps: at 64 steps per
env two probes side by side read 7.8-13.0 ms per step in seven readings on one 2-core VM, at 256 steps
7.0-8.1 ms in four (the default). The main job evaluates its methods side by side, and on a 2-core VM two
processes slow each other down (the same probe read 3.2-3.7 ms per step alone and 6.1-7.4 ms beside
a training run), so ``copies=2`` runs two probes at once, each in its own process, and returns
the slower one's step.

>>> step_s = eval_step_seconds(recipe, tmp_dir, copies=2)   # doctest: +SKIP
"""

from __future__ import annotations

import copy
import logging
import multiprocessing as mp
import shutil
from collections.abc import Mapping
from pathlib import Path

import torch

PROBE_TRAIN = {
    "steps": 1,
    "batch_size": 2,
    "warmup_steps": 0,
    "val_every": 10**9,
    "checkpoint_every": 10**9,
    "log_every": 10**9,
    "time_budget_s": None,
    "time_limit_s": None,
    "logger": "csv",
}


def eval_step_seconds(
    recipe: Mapping, work_dir: str | Path, steps: int = 256, num_envs: int = 4, copies: int = 1
) -> float:
    """Wall seconds per env step of the evaluator here, for the flat baseline of ``recipe``.

    ``recipe`` is a composed training recipe (task, method, model, sample, train, ...) of the flat
    method (``method=flat``). A one-step training run goes to ``work_dir`` (removed afterwards); the
    evaluator then runs ``num_envs`` envs for ``steps`` steps each without cameras or videos, with
    one torch thread. The time includes the evaluator's start-up (env construction), as a real
    evaluation's does. ``copies`` > 1: that many probes, each in a spawned process with its own
    ``work_dir/<k>``, start their evaluations together once all are set up; the slowest one's
    step is returned. One probe takes a few seconds after the dataset is read; spawned ones add
    the processes' imports.
    """
    if steps < 1 or num_envs < 1 or copies < 1:
        raise ValueError(f"steps ({steps}), num_envs ({num_envs}) and copies ({copies}) must be >= 1")
    method = recipe.get("method", {})
    if method.get("name") != "flat":
        raise ValueError(
            f"eval_step_seconds probes the flat baseline (it acts at every query, trained or not); "
            f"the recipe's method is {method.get('name')!r}: compose it with method=flat"
        )
    work_dir = Path(work_dir)
    if copies == 1:
        return _probe(recipe, work_dir, steps, num_envs)
    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(copies), ctx.Queue()
    procs = [
        ctx.Process(target=_worker, args=(recipe, work_dir / str(k), steps, num_envs, barrier, results))
        for k in range(copies)
    ]
    for p in procs:
        p.start()
    try:
        times = _gather(results, procs, timeout_s=600.0)
    finally:
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
        shutil.rmtree(work_dir, ignore_errors=True)
    failed = [t for t in times if isinstance(t, str)]
    if failed:
        raise RuntimeError(f"an evaluation probe failed: {failed[0]}")
    return max(times)


def _gather(results, procs, timeout_s: float) -> list:
    """One result per process; a process that dies without one (killed, out of memory) is an
    error naming its exit code, not a wait until the timeout."""
    import queue
    import time

    out, deadline = [], time.monotonic() + timeout_s
    while len(out) < len(procs):
        try:
            out.append(results.get(timeout=0.5))
            continue
        except queue.Empty:
            pass
        dead = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
        if dead:
            raise RuntimeError(f"an evaluation probe process died (exit code {dead[0]}) before its result")
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"the evaluation probes gave {len(out)} of {len(procs)} results in {timeout_s:g} s"
            )
    return out


def _worker(recipe, work_dir, steps, num_envs, barrier, results) -> None:
    import torchrl  # noqa: F401  (it sets its logger's level when imported)

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its buffers' INFO lines: not the job's output
    try:
        results.put(_probe(recipe, work_dir, steps, num_envs, barrier))
    except BaseException as e:  # reported to the parent, which raises
        barrier.abort()
        results.put(f"{type(e).__name__}: {e}")


def _probe(recipe: Mapping, work_dir: Path, steps: int, num_envs: int, barrier=None) -> float:
    from onetwovla.eval.evaluator import evaluate
    from onetwovla.eval.recipe import build_policy, eval_config
    from onetwovla.train.recipe import train_from_recipe

    cfg = copy.deepcopy(dict(recipe))
    cfg["run_dir"] = str(work_dir / "flat")
    cfg["threads"] = 1
    cfg["train"] = {**dict(cfg.get("train", {})), **PROBE_TRAIN}
    cfg["eval"] = {**dict(cfg.get("eval", {})), "episodes": num_envs, "num_envs": num_envs}
    cfg["eval"].update(max_steps=int(steps), videos=0)
    threads = torch.get_num_threads()
    try:
        train_from_recipe(cfg)
        policy, layout, timing = build_policy(cfg)
        ecfg = eval_config(cfg, timing)
        if barrier is not None:
            barrier.wait(timeout=600)
        summary, results = evaluate(policy, layout, ecfg)
    finally:
        torch.set_num_threads(threads)
        shutil.rmtree(work_dir, ignore_errors=True)
    return float(summary["eval_wall_s"]) / max(1, sum(r.steps for r in results))
