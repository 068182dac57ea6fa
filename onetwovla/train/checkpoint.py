"""Resumable training checkpoints without pickles: safetensors for tensors, JSON for the rest.

Layout of one checkpoint ``<run>/checkpoints/step_000500/``::

    model/                      deployable weights in the model's own format (``save_pretrained``),
                                the EMA weights when EMA is on
    train_state/
        weights.safetensors     raw (non-EMA) parameters and buffers
        optimizer.safetensors   AdamW moments and step counters, keyed ``state.<param idx>.<name>``
        ema.safetensors         EMA shadow weights (when EMA is on)
        rng.safetensors         torch CPU (and CUDA) generator states
        state.json              step, optimizer param groups, scheduler, numpy/python RNG, sampler
                                state, training config

``<run>/checkpoints/latest.json`` names the newest complete checkpoint; it is replaced atomically
after the checkpoint folder has been renamed into place, so a process killed while saving leaves
the previous checkpoint intact.
"""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, load_model, save_file, save_model
from torch import nn

log = logging.getLogger(__name__)

LATEST = "latest.json"


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, torch.Tensor):
        return x.item() if x.numel() == 1 else x.tolist()
    if isinstance(x, np.integer | np.floating):
        return x.item()
    if isinstance(x, float | int | str | bool) or x is None:
        return x
    raise TypeError(f"cannot store {type(x).__name__} in a JSON checkpoint")


def _split_state(state: dict, prefix: str, tensors: dict, rest: dict) -> None:
    """Route the tensors of a (nested) state dict to ``tensors`` and the rest to ``rest``."""
    for k, v in state.items():
        key = f"{prefix}{k}"
        if isinstance(v, torch.Tensor):
            tensors[key] = v.detach().cpu().contiguous()
        elif isinstance(v, dict):
            sub: dict = {}
            rest[str(k)] = sub
            _split_state(v, f"{key}.", tensors, sub)
        else:
            rest[str(k)] = _jsonable(v)


def _merge_state(tensors: dict[str, torch.Tensor], rest: dict, prefix: str) -> dict:
    out: dict = {}
    for k, v in rest.items():
        out[k] = _merge_state(tensors, v, f"{prefix}{k}.") if isinstance(v, dict) else v
    for key, t in tensors.items():
        if key.startswith(prefix):
            tail = key[len(prefix) :]
            if "." not in tail:
                out[tail] = t
    return out


def optimizer_to_files(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    state_rest: dict = {}
    _split_state({str(k): v for k, v in sd["state"].items()}, "state.", tensors, state_rest)
    return tensors, {"param_groups": _jsonable(sd["param_groups"]), "state": state_rest}


def optimizer_from_files(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    merged = _merge_state(tensors, meta.get("state", {}), "state.")
    state = {int(k): v for k, v in merged.items()}
    groups = meta["param_groups"]
    for g, g0 in zip(groups, opt.state_dict()["param_groups"]):
        for k, v in g0.items():
            if isinstance(v, tuple) and k in g:
                g[k] = tuple(g[k])
    opt.load_state_dict({"state": state, "param_groups": groups})


def rng_state() -> tuple[dict[str, torch.Tensor], dict]:
    tensors = {"torch_cpu": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            tensors[f"torch_cuda_{i}"] = s
    np_state = np.random.get_state()  # noqa: NPY002 (the global RNG user code may rely on)
    meta = {
        "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])],
        "python": _jsonable(random.getstate()),
    }
    return tensors, meta


def set_rng_state(tensors: dict[str, torch.Tensor], meta: dict) -> None:
    torch.set_rng_state(tensors["torch_cpu"])
    cuda = [tensors[k] for k in sorted(t for t in tensors if t.startswith("torch_cuda_"))]
    if cuda and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(cuda)
    n = meta["numpy"]
    np.random.set_state((n[0], np.asarray(n[1], dtype=np.uint32), n[2], n[3], n[4]))  # noqa: NPY002
    py = meta["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))


def save_deployable(model: nn.Module, directory: Path, export=None) -> None:
    """Weights in the model's own format when it has one, else a plain ``model.safetensors``.

    ``export(model, directory)`` replaces the default (e.g. to save the tokenizer alongside)."""
    directory.mkdir(parents=True, exist_ok=True)
    if export is not None:
        export(model, directory)
    elif hasattr(model, "save_pretrained"):
        model.save_pretrained(directory)
    else:
        save_model(model, str(directory / "model.safetensors"))


def save_training_state(
    run_dir: str | Path,
    step: int,
    *,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    ema=None,
    sampler_state: dict | None = None,
    extra: dict | None = None,
    keep: int = 2,
    export=None,
) -> Path:
    """Write ``<run_dir>/checkpoints/step_<step>/`` atomically and point ``latest.json`` at it."""
    ckpt_root = Path(run_dir) / "checkpoints"
    ckpt_root.mkdir(parents=True, exist_ok=True)
    final = ckpt_root / f"step_{step:07d}"
    tmp = ckpt_root / f".step_{step:07d}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    ts = tmp / "train_state"
    ts.mkdir(parents=True)

    save_model(model, str(ts / "weights.safetensors"))
    opt_tensors, opt_meta = optimizer_to_files(optimizer)
    save_file(opt_tensors, str(ts / "optimizer.safetensors"))
    rng_tensors, rng_meta = rng_state()
    save_file(rng_tensors, str(ts / "rng.safetensors"))
    if ema is not None:
        save_file({k: v.contiguous() for k, v in ema.state_dict().items()}, str(ts / "ema.safetensors"))
        with ema.swapped_in(model):
            save_deployable(model, tmp / "model", export)
    else:
        save_deployable(model, tmp / "model", export)
    sched = {k: v for k, v in scheduler.state_dict().items() if k != "lr_lambdas"}
    meta = {
        "step": step,
        "optimizer": opt_meta,
        "scheduler": _jsonable(sched),
        "rng": rng_meta,
        "sampler": _jsonable(sampler_state) if sampler_state is not None else None,
        "extra": _jsonable(extra or {}),
    }
    (ts / "state.json").write_text(json.dumps(meta))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    latest_tmp = ckpt_root / f".{LATEST}.tmp"
    latest_tmp.write_text(json.dumps({"step": step, "path": final.name}))
    os.replace(latest_tmp, ckpt_root / LATEST)

    steps = sorted(p for p in ckpt_root.glob("step_*") if p.is_dir())
    for old in steps[: max(0, len(steps) - keep)]:
        if old != final:
            shutil.rmtree(old, ignore_errors=True)
    log.info("saved checkpoint %s", final)
    return final


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest complete checkpoint folder of a run, or ``None``."""
    latest = Path(run_dir) / "checkpoints" / LATEST
    if not latest.is_file():
        return None
    info = json.loads(latest.read_text())
    path = latest.parent / info["path"]
    if not (path / "train_state" / "state.json").is_file():
        raise FileNotFoundError(f"{latest} points at {path}, which holds no train_state/state.json")
    return path


def deployable_model_dir(run_or_ckpt: str | Path) -> Path:
    """The ``model/`` folder to load for evaluation, given a run folder or a checkpoint folder."""
    p = Path(run_or_ckpt)
    if (p / "model").is_dir() and (p / "train_state").is_dir():
        return p / "model"
    if (p / "final" / "model").is_dir():
        return p / "final" / "model"
    ckpt = latest_checkpoint(p)
    if ckpt is not None:
        return ckpt / "model"
    raise FileNotFoundError(f"no checkpoint under {p} (expected checkpoints/latest.json or model/)")


def load_training_state(
    ckpt: str | Path,
    *,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    ema=None,
) -> dict:
    """Restore everything :func:`save_training_state` wrote; returns the JSON metadata."""
    ts = Path(ckpt) / "train_state"
    meta = json.loads((ts / "state.json").read_text())
    missing, unexpected = load_model(model, str(ts / "weights.safetensors"), strict=True)
    optimizer_from_files(optimizer, load_file(str(ts / "optimizer.safetensors")), meta["optimizer"])
    sched = dict(meta["scheduler"])
    sd = scheduler.state_dict()
    sd.update(sched)
    scheduler.load_state_dict(sd)
    if ema is not None:
        ema_file = ts / "ema.safetensors"
        if not ema_file.is_file():
            raise FileNotFoundError(f"{ema_file} missing: the checkpoint was saved without EMA")
        ema.load_state_dict(load_file(str(ema_file)))
    set_rng_state(load_file(str(ts / "rng.safetensors")), meta["rng"])
    return meta
