"""Evaluate a trained method on a task from a recipe (the same task x method files as training).

Loads the deployable checkpoint of ``run_dir`` (model, tokenizer, ``policy.json``), builds the
policy of the method (Algorithm 1, flat, or dual-system with System Two from ``method.reasoner_run``),
runs :func:`onetwovla.eval.evaluate` on held-out seeds and writes ``<run_dir>/eval/``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path

import torch

from onetwovla.eval.evaluator import EVAL_SEED_BASE, EvalConfig, collection_seeds, evaluate
from onetwovla.eval.report import write_report
from onetwovla.policy import (
    DualSystemConfig,
    DualSystemPolicy,
    LatencyModel,
    ModelBackend,
    OneTwoPolicy,
    PolicyConfig,
    StateLayout,
)
from onetwovla.train.checkpoint import deployable_model_dir
from onetwovla.train.recipe import POLICY_FILE

log = logging.getLogger(__name__)


def load_backend(model_dir: str | Path, backend_cfg: Mapping | None = None) -> tuple[ModelBackend, dict]:
    from onetwovla.data.tokenizer import OneTwoTokenizer
    from onetwovla.modules import OneTwoVLA

    model_dir = Path(model_dir)
    model = OneTwoVLA.from_pretrained(model_dir)
    tok = OneTwoTokenizer.load(model_dir / "tokenizer")
    meta_file = model_dir / POLICY_FILE
    meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
    return ModelBackend(model, tok, **dict(backend_cfg or {})), meta


def build_policy(cfg: Mapping):
    """``(policy, layout, timing)`` for ``cfg["method"]`` from the checkpoint under ``cfg["run_dir"]``."""
    method, task = cfg["method"], cfg["task"]
    backend, meta = load_backend(deployable_model_dir(cfg["run_dir"]), method.get("backend"))
    mc = backend.cfg
    pol = dict(method.get("policy", {}))
    pol.setdefault("method", method["name"] if method["name"] in ("flat", "dual_system") else "onetwovla")
    if "state_offsets" in meta:
        pol["state_offsets"] = tuple(meta["state_offsets"])
    elif "state_offsets" in pol:
        pol["state_offsets"] = tuple(pol["state_offsets"])
    if task.get("required_fields") is not None:
        pol["required_fields"] = tuple(task["required_fields"])
    for k in ("finished_phrases",):
        if k in pol:
            pol[k] = tuple(pol[k])
    latency = pol.pop("latency", None)
    if isinstance(latency, str):
        pol["latency"] = LatencyModel.from_json(latency)
    elif isinstance(latency, Mapping):
        pol["latency"] = LatencyModel(**latency)
    pcfg = PolicyConfig(**pol)
    dual = pcfg.method == "dual_system"
    layout = StateLayout.for_model(mc, pcfg, dual_system=dual)
    if dual:
        reasoner_run = method.get("reasoner_run")
        if not reasoner_run:
            raise ValueError(
                "method dual_system needs method.reasoner_run: the run folder of a reasoning model "
                "(e.g. the onetwovla run of the same task)"
            )
        reasoner, _ = load_backend(deployable_model_dir(reasoner_run), method.get("backend"))
        rc = reasoner.cfg
        if (rc.max_objects, rc.object_dim, rc.uses_pixels) != (mc.max_objects, mc.object_dim, mc.uses_pixels):
            raise ValueError(
                f"System Two ({reasoner_run}) and System One ({cfg['run_dir']}) read different observations"
            )
        policy = DualSystemPolicy(
            reasoner, backend, pcfg, layout, DualSystemConfig(**dict(method.get("dual", {})))
        )
    else:
        policy = OneTwoPolicy(backend, pcfg, layout)
    return policy, layout, method.get("timing", "parallel" if dual else "sequential")


def eval_config(cfg: Mapping, timing: str) -> EvalConfig:
    """The evaluator's settings of a recipe (its ``eval`` block and the task's evaluation env)
    for a policy of ``timing`` (:func:`build_policy`)."""
    task, ev = cfg["task"], dict(cfg.get("eval", {}))
    return EvalConfig(
        task=task["name"],
        episodes=int(ev.get("episodes", 10)),
        seed_base=int(ev.get("seed_base", EVAL_SEED_BASE)),
        num_envs=int(ev.get("num_envs", 2)),
        env_kwargs=dict(task.get("eval_env_kwargs", task.get("env_kwargs", {}))),
        max_steps=ev.get("max_steps"),
        videos=int(ev.get("videos", 2)),
        timing=timing,
        exclude_seeds=collection_seeds(task["dataset"]) if task.get("dataset") else (),
    )


def evaluate_from_recipe(cfg: Mapping, progress: bool = False, out_dir: str | Path | None = None):
    """Evaluate and write the report; returns ``(summary, episode results, report paths)``.

    The report goes to ``out_dir``, else the recipe's ``eval.out_dir``, else ``<run_dir>/eval``
    (a second evaluation of a run, at another noise scale say, needs its own folder)."""
    torch.set_num_threads(int(cfg.get("threads", 1)))
    torch.manual_seed(int(cfg.get("eval", {}).get("torch_seed", 0)))
    policy, layout, timing = build_policy(cfg)
    task, ev = cfg["task"], dict(cfg.get("eval", {}))
    ecfg = eval_config(cfg, timing)
    out = Path(out_dir or ev.get("out_dir") or Path(cfg["run_dir"]) / "eval")
    name = cfg["method"]["name"]
    summary, results = evaluate(policy, layout, ecfg, out_dir=out, name=name, progress=progress)
    paths = write_report(
        out,
        {name: {task["name"]: summary}},
        {name: {task["name"]: results}},
        extra={"config": _jsonable(cfg)},
    )
    return summary, results, paths


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x if isinstance(x, str | int | float | bool) or x is None else str(x)
