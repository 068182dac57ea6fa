"""Run the toy training in a subprocess (killed and resumed by test_resume.py)."""

import sys
import time

import torch

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from toy import make_toy  # noqa: E402

from onetwovla.train import TrainConfig, Trainer  # noqa: E402


class Slow:
    def __init__(self, inner, delay):
        self.inner, self.delay = inner, delay

    def sample(self, b):
        time.sleep(self.delay)
        return self.inner.sample(b)

    def state_dict(self):
        return self.inner.state_dict()

    def load_state_dict(self, s):
        self.inner.load_state_dict(s)


if __name__ == "__main__":
    torch.set_num_threads(1)
    run_dir, steps, delay = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    model, loss, sampler, val = make_toy()
    cfg = TrainConfig(
        steps=steps,
        batch_size=16,
        lr=1e-2,
        warmup_steps=10,
        log_every=5,
        val_every=20,
        val_batches=2,
        checkpoint_every=20,
        keep_checkpoints=2,
    )
    Trainer(model, loss, Slow(sampler, delay), run_dir, cfg, val_sampler=val).fit()
