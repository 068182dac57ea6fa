"""One trainer for every method (OneTwoVLA, flat, dual-system): AdamW, warmup + cosine, clipping, EMA.

Paper appendix "Policy Training": the authors fine-tune pi0 for 30k steps with pi0's optimiser
settings (AdamW, peak lr 2.5e-5, 1k warmup steps, cosine decay, gradient clipping at 1.0, EMA 0.99).
:class:`TrainConfig.authors` holds those values; the default is sized for a tiny model on CPU.
"""

from onetwovla.train.checkpoint import latest_checkpoint, load_training_state, save_training_state
from onetwovla.train.config import TrainConfig
from onetwovla.train.ema import EMA
from onetwovla.train.schedule import WarmupCosine
from onetwovla.train.trainer import BatchSampler, Trainer, TrainResult

__all__ = [
    "EMA",
    "BatchSampler",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "WarmupCosine",
    "latest_checkpoint",
    "load_training_state",
    "save_training_state",
]
