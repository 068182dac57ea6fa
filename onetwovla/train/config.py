"""Training hyper-parameters (paper appendix "Policy Training")."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class TrainConfig:
    """What the trainer does, step by step.

    The defaults train a ~1-5 M parameter model from scratch on two CPU cores in minutes; the
    authors' fine-tuning values (starting from pi0) are :meth:`authors`.
    """

    steps: int = 2000
    """Optimizer steps in total (a resumed run continues up to this count)."""
    batch_size: int = 32
    """Samples per optimizer step (authors: 20 per GPU on 8 GPUs)."""
    lr: float = 1e-3
    """Peak learning rate; a model trained from scratch needs a far larger one than pi0 fine-tuning."""
    min_lr_ratio: float = 0.1
    """Learning rate at the end of the cosine, as a fraction of ``lr``."""
    warmup_steps: int = 100
    """Linear warm-up from ~0 to ``lr``."""
    weight_decay: float = 1e-4
    """AdamW decoupled weight decay (openpi uses a negligible 1e-10)."""
    betas: tuple[float, float] = (0.9, 0.95)
    """AdamW moment coefficients (openpi: 0.9, 0.95)."""
    eps: float = 1e-8
    grad_clip: float = 1.0
    """Clip the global gradient norm to this value (``0`` disables)."""
    ema_decay: float | None = 0.99
    """Exponential moving average of the weights; ``None`` disables it. The EMA weights are the
    ones saved for deployment and used for validation."""
    log_every: int = 10
    """Log the mean training losses over this many steps."""
    val_every: int = 200
    """Validation loss on held-out episodes every this many steps (``0`` disables)."""
    val_batches: int = 4
    """Batches averaged per validation (drawn with a fixed seed, so curves are comparable)."""
    checkpoint_every: int = 500
    """Save a resumable checkpoint every this many steps (and always at the end)."""
    keep_checkpoints: int = 2
    """Older step checkpoints beyond this many are deleted."""
    seed: int = 0
    """Seeds torch, numpy and random at the start of a fresh run (a resumed run restores them)."""
    device: str = "cpu"
    time_limit_s: float | None = None
    """Stop early (with a final checkpoint) once this much wall time has passed in this process."""
    time_budget_s: float | None = None
    """Size the run to this wall time: after ``calibration_steps`` steps the step count (and the
    cosine schedule) is set from the measured speed on this machine, at most ``steps``."""
    calibration_steps: int = 20
    recalibrate_every: int = 200
    """With a time budget, the step count is re-estimated every this many steps from the speed
    since the previous estimate, until three quarters of the budget have passed."""
    logger: str = "csv"
    """``csv`` (default), ``tensorboard``, ``wandb`` (needs the package) or ``none``."""

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError(f"steps ({self.steps}) and batch_size ({self.batch_size}) must be >= 1")
        if self.log_every < 1:
            raise ValueError(f"log_every must be >= 1, got {self.log_every}")
        if self.calibration_steps < 1 or self.recalibrate_every < 1:
            raise ValueError(
                f"calibration_steps ({self.calibration_steps}) and recalibrate_every "
                f"({self.recalibrate_every}) must be >= 1"
            )
        if self.checkpoint_every < 1 or self.checkpoint_every % self.log_every:
            raise ValueError(
                f"checkpoint_every ({self.checkpoint_every}) must be a positive multiple of log_every "
                f"({self.log_every}) so that a resumed run continues the logged loss curve without gaps"
            )
        if self.ema_decay is not None and not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1) or None, got {self.ema_decay}")
        if self.logger not in ("csv", "tensorboard", "wandb", "none"):
            raise ValueError(f"logger must be csv, tensorboard, wandb or none, got {self.logger!r}")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError(f"min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")

    @classmethod
    def authors(cls, **overrides) -> TrainConfig:
        """The authors' fine-tuning schedule (pi0 hyper-parameters, appendix "Policy Training")."""
        base = dict(
            steps=30_000,
            batch_size=160,
            lr=2.5e-5,
            warmup_steps=1_000,
            grad_clip=1.0,
            ema_decay=0.99,
            weight_decay=1e-10,
            betas=(0.9, 0.95),
            min_lr_ratio=0.1,
            checkpoint_every=1_000,
            log_every=100,
            val_every=1_000,
        )
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown TrainConfig fields: {sorted(unknown)}")
        d = dict(d)
        if "betas" in d:
            d["betas"] = tuple(d["betas"])
        return cls(**d)
