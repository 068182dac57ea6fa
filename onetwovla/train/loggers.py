"""TorchRL loggers for training curves: CSV by default, TensorBoard or W&B when installed."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

from torchrl.record.loggers import CSVLogger, Logger


def make_logger(kind: str, run_dir: str | Path, exp_name: str = "train") -> Logger | None:
    """A TorchRL logger writing under ``<run_dir>/logs``; ``None`` for ``kind="none"``."""
    log_dir = str(Path(run_dir) / "logs")
    if kind == "none":
        return None
    if kind == "csv":
        return CSVLogger(exp_name=exp_name, log_dir=log_dir)
    if kind == "tensorboard":
        if importlib.util.find_spec("tensorboard") is None:
            raise ImportError("logger=tensorboard needs the `tensorboard` package (pip install tensorboard)")
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=log_dir)
    if kind == "wandb":
        if importlib.util.find_spec("wandb") is None:
            raise ImportError("logger=wandb needs the `wandb` package (pip install wandb)")
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(exp_name=exp_name, save_dir=log_dir, project="onetwovla", offline=True)
    raise ValueError(f"unknown logger {kind!r} (csv, tensorboard, wandb, none)")


def csv_scalar_dir(run_dir: str | Path, exp_name: str = "train") -> Path:
    return Path(run_dir) / "logs" / exp_name / "scalars"


def truncate_csv_logs(run_dir: str | Path, step: int, exp_name: str = "train") -> None:
    """Drop CSV rows logged after ``step`` (written by a process killed after its last checkpoint)."""
    d = csv_scalar_dir(run_dir, exp_name)
    if not d.is_dir():
        return
    for f in d.rglob("*.csv"):
        rows = [r for r in csv.reader(f.read_text().splitlines()) if r]
        kept = [r for r in rows if int(float(r[0])) <= step]
        f.write_text("".join(",".join(r) + "\n" for r in kept))


def read_csv_scalar(run_dir: str | Path, name: str, exp_name: str = "train") -> list[tuple[int, float]]:
    """``[(step, value), ...]`` of one logged scalar (e.g. ``"train/loss"``)."""
    f = csv_scalar_dir(run_dir, exp_name) / f"{name}.csv"
    if not f.is_file():
        raise FileNotFoundError(f"no logged scalar {name!r}: {f} does not exist")
    return [(int(float(a)), float(b)) for a, b in csv.reader(f.read_text().splitlines()) if a]
