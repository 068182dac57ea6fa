"""The trainer shared by every method: one loop, parametrised by a loss module and a batch sampler.

Paper appendix "Policy Training". Each step::

    batch = sampler.sample(B)            # TensorDict in the onetwovla.data.keys schema
    losses = loss_module(batch)          # TensorDict of loss_* terms (TorchRL LossModule)
    sum(loss_*).backward(); clip; AdamW step; LR schedule step; EMA update

Every ``log_every`` steps the mean losses go to a TorchRL logger, every ``val_every`` steps the
validation loss on held-out episodes (EMA weights, fixed seed), every ``checkpoint_every`` steps
a resumable checkpoint (see :mod:`onetwovla.train.checkpoint`). Restarting the same run folder
resumes from the latest checkpoint: weights, optimizer, schedule, EMA, RNG and step.
"""

from __future__ import annotations

import json
import logging
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn

from onetwovla.train.checkpoint import latest_checkpoint, load_training_state, save_training_state
from onetwovla.train.config import TrainConfig
from onetwovla.train.ema import EMA
from onetwovla.train.loggers import make_logger, truncate_csv_logs
from onetwovla.train.schedule import WarmupCosine

log = logging.getLogger(__name__)


@runtime_checkable
class BatchSampler(Protocol):
    """Anything with ``sample(batch_size) -> TensorDict`` (e.g. ``onetwovla.data.samples`` samplers).

    Optional ``state_dict() -> dict`` / ``load_state_dict(dict)`` (JSON-able) are checkpointed too.
    """

    def sample(self, batch_size: int) -> TensorDictBase: ...


@dataclass
class TrainResult:
    step: int
    """Optimizer steps completed (over all resumptions)."""
    checkpoint: Path
    """The final checkpoint folder (its ``model/`` holds the deployable weights)."""
    wall_s: float
    """Wall time of this process's training loop."""
    last_losses: dict[str, float] = field(default_factory=dict)
    last_val: dict[str, float] = field(default_factory=dict)
    resumed_from: int = 0


def total_loss(losses: TensorDictBase) -> torch.Tensor:
    terms = [v for k, v in losses.items() if isinstance(k, str) and k.startswith("loss_")]
    if not terms:
        raise KeyError(f"the loss module returned no loss_* terms (keys: {list(losses.keys())})")
    return torch.stack([t.sum() for t in terms]).sum()


class Trainer:
    """Train ``model`` through ``loss_module`` on batches from ``sampler``; resumable.

    Args:
        model: the module whose parameters are optimised, checkpointed and exported.
        loss_module: ``loss_module(batch) -> TensorDict`` with ``loss_*`` terms (other keys are
            logged as diagnostics).
        sampler: training batches.
        run_dir: the run folder (logs, checkpoints, ``train_config.json``).
        cfg: :class:`TrainConfig`.
        val_sampler: batches from held-out episodes (``None`` disables validation).
        extra_meta: JSON stored with every checkpoint (e.g. recipe, method, dataset path).
        progress: show a tqdm bar (CLIs only; library code stays quiet).
        export: ``export(model, directory)`` writes the deployable weights (default: ``save_pretrained``).

    >>> trainer = Trainer(model, loss, sampler, "runs/x", TrainConfig(steps=100))  # doctest: +SKIP
    >>> result = trainer.fit()                                                     # doctest: +SKIP
    """

    def __init__(
        self,
        model: nn.Module,
        loss_module: Callable[[TensorDictBase], TensorDictBase],
        sampler: BatchSampler,
        run_dir: str | Path,
        cfg: TrainConfig,
        *,
        val_sampler: BatchSampler | None = None,
        extra_meta: dict | None = None,
        progress: bool = False,
        export: Callable[[nn.Module, Path], None] | None = None,
    ) -> None:
        if not hasattr(sampler, "sample"):
            raise TypeError(f"sampler {type(sampler).__name__} has no sample(batch_size) method")
        self.model = model
        self.loss_module = loss_module
        self.sampler = sampler
        self.val_sampler = val_sampler
        self._val_batches: list | None = None
        self.run_dir = Path(run_dir)
        self.cfg = cfg
        self.extra_meta = extra_meta or {}
        self.progress = progress
        self.export = export
        params = [p for p in model.parameters() if p.requires_grad]
        if not params:
            raise ValueError("the model has no trainable parameters")
        # the fused kernel (CPU and CUDA) makes one pass over all parameters: on the tiny model it
        # takes the optimizer step from ~8.5 to ~2.4 ms of a ~66 ms CPU training step
        fused = all(p.device.type in ("cpu", "cuda") and p.dtype.is_floating_point for p in params)
        self.optimizer = torch.optim.AdamW(
            params, lr=cfg.lr, betas=cfg.betas, eps=cfg.eps, weight_decay=cfg.weight_decay, fused=fused
        )
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, WarmupCosine(cfg.warmup_steps, cfg.steps, cfg.min_lr_ratio)
        )
        self.ema = EMA(model, cfg.ema_decay) if cfg.ema_decay is not None else None
        self.step = 0
        self.total_steps = cfg.steps

    # ------------------------------------------------------------------ state
    def _sampler_state(self) -> dict | None:
        fn = getattr(self.sampler, "state_dict", None)
        return fn() if callable(fn) else None

    def _resume(self) -> int:
        ckpt = latest_checkpoint(self.run_dir)
        if ckpt is None:
            torch.manual_seed(self.cfg.seed)
            np.random.seed(self.cfg.seed)  # noqa: NPY002 (seed the global RNG user code may use)
            random.seed(self.cfg.seed)
            return 0
        meta = load_training_state(
            ckpt, model=self.model, optimizer=self.optimizer, scheduler=self.scheduler, ema=self.ema
        )
        if meta.get("sampler") is not None and hasattr(self.sampler, "load_state_dict"):
            self.sampler.load_state_dict(meta["sampler"])
        step = int(meta["step"])
        self._set_total(int(meta.get("extra", {}).get("total_steps", self.cfg.steps)))
        truncate_csv_logs(self.run_dir, step)
        log.info("resumed %s at step %d", ckpt, step)
        return step

    def _set_total(self, total: int) -> None:
        self.total_steps = max(1, min(int(total), self.cfg.steps))
        self.scheduler.lr_lambdas[0].total_steps = self.total_steps

    def save(self) -> Path:
        return save_training_state(
            self.run_dir,
            self.step,
            model=self.model,
            optimizer=self.optimizer,
            scheduler=self.scheduler,
            ema=self.ema,
            sampler_state=self._sampler_state(),
            extra={"train_config": self.cfg.to_dict(), "total_steps": self.total_steps, **self.extra_meta},
            keep=self.cfg.keep_checkpoints,
            export=self.export,
        )

    # ------------------------------------------------------------- validation
    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Mean ``loss_*`` over ``val_batches`` held-out batches, with the EMA weights, fixed seed.

        The batches are drawn once, at the first validation, and reused: redrawn, a few reasoning
        samples more or less in 4 batches moved the total several-fold between evaluations."""
        if self.val_sampler is None:
            return {}
        seed = self.cfg.seed + 1_000_003
        if self._val_batches is None:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                self._val_batches = [
                    self.val_sampler.sample(self.cfg.batch_size).to(self.cfg.device)
                    for _ in range(self.cfg.val_batches)
                ]
        sums: dict[str, float] = {}
        ctx = self.ema.swapped_in(self.model) if self.ema is not None else _null()
        was_training = self.model.training
        self.model.eval()
        with ctx, torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)  # the same flow noise and times every validation
            for batch in self._val_batches:
                losses = self.loss_module(batch)
                sums["loss"] = sums.get("loss", 0.0) + float(total_loss(losses))
                for k, v in losses.items():
                    if isinstance(k, str) and k.startswith("loss_"):
                        sums[k] = sums.get(k, 0.0) + float(v.sum())
        self.model.train(was_training)
        return {k: v / self.cfg.val_batches for k, v in sums.items()}

    # ------------------------------------------------------------------- loop
    def fit(self) -> TrainResult:
        cfg = self.cfg
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "train_config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
        start = self.step = self._resume()
        logger = make_logger(cfg.logger, self.run_dir)
        bar = None
        if self.progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=self.total_steps, initial=start, desc="train", dynamic_ncols=True)
        t0 = time.perf_counter()
        acc: dict[str, float] = {}
        n_acc = 0
        last_losses: dict[str, float] = {}
        last_val: dict[str, float] = {}
        self.model.train()
        stopped_early = False
        t_cal, s_cal = None, 1
        while self.step < self.total_steps:
            batch = self.sampler.sample(cfg.batch_size).to(cfg.device)
            losses = self.loss_module(batch)
            loss = total_loss(losses)
            if not torch.isfinite(loss):
                raise FloatingPointError(
                    f"non-finite loss at step {self.step}: "
                    + ", ".join(
                        f"{k}={float(v.sum()):.4g}" for k, v in losses.items() if k.startswith("loss_")
                    )
                )
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = (
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
                if cfg.grad_clip > 0
                else torch.tensor(0.0)
            )
            self.optimizer.step()
            self.scheduler.step()
            if self.ema is not None:
                self.ema.update(self.model)
            self.step += 1
            if cfg.time_budget_s is not None and start == 0:
                if self.step == 1:
                    # leave the first (warm-up) step out of the measurement
                    t_cal, s_cal = time.perf_counter(), 1
                elif self.step - s_cal == (cfg.calibration_steps if s_cal == 1 else cfg.recalibrate_every):
                    # size the run from the speed over the last window: a first estimate taken while
                    # the machine was busy would otherwise fix a run far shorter (or longer) than its
                    # budget; the schedule's tail (last quarter of the budget) is left alone
                    now = time.perf_counter()
                    rate = (now - t_cal) / (self.step - s_cal)
                    elapsed = now - t0
                    if s_cal == 1 or elapsed < 0.75 * cfg.time_budget_s:
                        # keep ~3% for validation and checkpoints
                        self._set_total(self.step + int(0.97 * (cfg.time_budget_s - elapsed) / rate))
                        log.info(
                            "measured %.3f s/step: training %d steps to fit %.0f s",
                            rate,
                            self.total_steps,
                            cfg.time_budget_s,
                        )
                        if bar is not None:
                            bar.total = self.total_steps
                            bar.refresh()
                    t_cal, s_cal = now, self.step

            acc["loss"] = acc.get("loss", 0.0) + float(loss.detach())
            acc["grad_norm"] = acc.get("grad_norm", 0.0) + float(gnorm)
            for k, v in losses.items():
                if isinstance(k, str) and v.numel() == 1 and v.dtype.is_floating_point:
                    acc[k] = acc.get(k, 0.0) + float(v.detach())
            n_acc += 1

            if self.step % cfg.log_every == 0:
                last_losses = {k: v / n_acc for k, v in acc.items()}
                last_losses["lr"] = self.scheduler.get_last_lr()[0]
                if logger is not None:
                    for k, v in last_losses.items():
                        logger.log_scalar(f"train/{k}", v, step=self.step)
                if bar is not None:
                    bar.set_postfix(loss=f"{last_losses['loss']:.4f}")
                acc, n_acc = {}, 0
            if cfg.val_every and self.val_sampler is not None and self.step % cfg.val_every == 0:
                last_val = self.validate()
                if logger is not None:
                    for k, v in last_val.items():
                        logger.log_scalar(f"val/{k}", v, step=self.step)
            if bar is not None:
                bar.update(1)
            out_of_time = cfg.time_limit_s is not None and time.perf_counter() - t0 > cfg.time_limit_s
            if self.step % cfg.checkpoint_every == 0 and self.step < self.total_steps and not out_of_time:
                self.save()
            if out_of_time:
                stopped_early = True
                log.warning(
                    "time limit %.0f s reached at step %d of %d",
                    cfg.time_limit_s,
                    self.step,
                    self.total_steps,
                )
                break
        if bar is not None:
            bar.close()
        if self.val_sampler is not None and cfg.val_every and not last_val:
            last_val = self.validate()
        ckpt = self.save()
        (self.run_dir / "train_summary.json").write_text(
            json.dumps(
                {
                    "step": self.step,
                    "target_steps": self.total_steps,
                    "stopped_early": stopped_early,
                    "resumed_from": start,
                    "wall_s": time.perf_counter() - t0,
                    "checkpoint": str(ckpt),
                    "last_losses": last_losses,
                    "last_val": last_val,
                },
                indent=2,
            )
        )
        return TrainResult(self.step, ckpt, time.perf_counter() - t0, last_losses, last_val, start)


class _null:
    def __enter__(self):
        return None

    def __exit__(self, *a):
        return False
