import json

import numpy as np
import pytest
import torch
from toy import make_toy

from onetwovla.train import TrainConfig, Trainer, latest_checkpoint
from onetwovla.train.loggers import read_csv_scalar


def _cfg(**kw):
    base = dict(
        steps=60,
        batch_size=16,
        lr=1e-2,
        warmup_steps=5,
        log_every=5,
        val_every=20,
        val_batches=2,
        checkpoint_every=20,
    )
    base.update(kw)
    return TrainConfig(**base)


def test_trainer_learns_logs_validates_and_checkpoints(tmp_path):
    torch.set_num_threads(1)
    model, loss, sampler, val = make_toy()
    res = Trainer(model, loss, sampler, tmp_path, _cfg(), val_sampler=val).fit()
    assert res.step == 60
    curve = read_csv_scalar(tmp_path, "train/loss")
    assert [s for s, _ in curve] == list(range(5, 61, 5))
    assert curve[-1][1] < 0.3 * curve[0][1]
    assert [s for s, _ in read_csv_scalar(tmp_path, "val/loss")] == [20, 40, 60]
    assert read_csv_scalar(tmp_path, "train/abs_err")  # diagnostics are logged too
    lrs = [v for _, v in read_csv_scalar(tmp_path, "train/lr")]
    assert lrs[1] == pytest.approx(1e-2, rel=0.05) and lrs[-1] < 0.2e-2
    ckpt = latest_checkpoint(tmp_path)
    assert ckpt.name == "step_0000060"
    assert (ckpt / "model" / "model.safetensors").is_file()
    assert not list(ckpt.rglob("*.pt")) and not list(ckpt.rglob("*.pkl"))
    state = json.loads((ckpt / "train_state" / "state.json").read_text())
    assert state["step"] == 60 and state["sampler"] == {"calls": 60 + 0}
    # keep_checkpoints=2: step 20 is gone, 40 and 60 remain
    assert sorted(p.name for p in (tmp_path / "checkpoints").glob("step_*")) == [
        "step_0000040",
        "step_0000060",
    ]


def test_resume_in_process_matches_uninterrupted(tmp_path):
    torch.set_num_threads(1)
    model, loss, sampler, val = make_toy()
    full = Trainer(model, loss, sampler, tmp_path / "full", _cfg(), val_sampler=val).fit()
    ref = read_csv_scalar(tmp_path / "full", "train/loss")

    model, loss, sampler, val = make_toy()
    Trainer(model, loss, sampler, tmp_path / "split", _cfg(steps=60, time_limit_s=0.0), val_sampler=val).fit()
    # time_limit 0 stops after one step, saving step 1... resume continues to 60
    model, loss, sampler, val = make_toy()
    res = Trainer(model, loss, sampler, tmp_path / "split", _cfg(), val_sampler=val).fit()
    assert res.resumed_from == 1 and res.step == full.step == 60
    split = read_csv_scalar(tmp_path / "split", "train/loss")
    assert [s for s, _ in split] == [s for s, _ in ref]
    # the first window mixes steps from both processes (an early stop is not window-aligned)
    assert [v for _, v in split[1:]] == pytest.approx([v for _, v in ref[1:]], rel=1e-5)


def test_missing_loss_terms_and_bad_sampler_fail_clearly(tmp_path):
    model, _, sampler, _ = make_toy()
    with pytest.raises(TypeError, match="sample"):
        Trainer(model, lambda td: td, object(), tmp_path, _cfg())
    from tensordict import TensorDict

    t = Trainer(model, lambda td: TensorDict({"x": td["x"].sum()}), sampler, tmp_path, _cfg())
    with pytest.raises(KeyError, match="loss_"):
        t.fit()


def test_time_budget_sizes_the_run_and_the_schedule(tmp_path):
    import time as _time

    torch.set_num_threads(1)
    model, loss, sampler, _ = make_toy()

    class Slow:
        def sample(self, b):
            _time.sleep(0.01)
            return sampler.sample(b)

    cfg = _cfg(steps=10_000, time_budget_s=0.6, calibration_steps=5, checkpoint_every=1000, log_every=5)
    trainer = Trainer(model, loss, Slow(), tmp_path, cfg)
    res = trainer.fit()
    assert 20 <= res.step <= 80  # ~0.6 s / ~0.011 s per step, far below the 10k cap
    summary = json.loads((tmp_path / "train_summary.json").read_text())
    assert summary["target_steps"] == res.step and not summary["stopped_early"]
    lrs = [v for _, v in read_csv_scalar(tmp_path, "train/lr")]
    assert lrs[0] > lrs[-1]
    # the cosine, sized to the measured run, reached its floor (0.1 x peak) at the last step
    assert trainer.scheduler.get_last_lr()[0] == pytest.approx(1e-3, rel=0.01)


def test_time_budget_is_re_estimated_when_the_machine_speeds_up(tmp_path):
    """A first speed estimate taken while the machine was busy (slow steps) would size the run far
    below its budget; re-estimating from the recent speed fills the budget."""
    import time as _time

    torch.set_num_threads(1)
    model, loss, sampler, _ = make_toy()
    calls = []

    class BusyThenQuiet:
        def sample(self, b):
            calls.append(None)
            _time.sleep(0.04 if len(calls) <= 12 else 0.004)
            return sampler.sample(b)

    budget = 1.5
    kw = dict(steps=100_000, time_budget_s=budget, calibration_steps=5, checkpoint_every=1000, log_every=5)
    cfg_once = _cfg(**kw, recalibrate_every=100_000)
    once = Trainer(model, loss, BusyThenQuiet(), tmp_path / "once", cfg_once).fit()
    calls.clear()
    model, loss, sampler, _ = make_toy()
    again = Trainer(model, loss, BusyThenQuiet(), tmp_path / "again", _cfg(**kw, recalibrate_every=20)).fit()
    s_once = json.loads((tmp_path / "once" / "train_summary.json").read_text())
    s_again = json.loads((tmp_path / "again" / "train_summary.json").read_text())
    assert s_once["wall_s"] < 0.6 * budget  # sized from the busy start: stops far too early
    assert s_again["wall_s"] > 0.75 * budget and not s_again["stopped_early"]
    assert again.step > 2 * once.step
    assert s_again["target_steps"] == again.step
    with pytest.raises(ValueError, match="recalibrate_every"):
        _cfg(recalibrate_every=0)


class _NumpyValSampler:
    """Held-out batches drawn with the sampler's own numpy RNG (as the dataset samplers do)."""

    def __init__(self, inner):
        self.inner, self.rng, self.calls = inner, np.random.default_rng(0), 0

    def sample(self, b):
        self.calls += 1
        td = self.inner.sample(b)
        return td.apply(lambda t: t * float(self.rng.uniform(0.5, 2.0)))


def test_every_validation_sees_the_same_held_out_batches(tmp_path):
    torch.set_num_threads(1)
    model, loss, sampler, val = make_toy()
    val = _NumpyValSampler(val)
    tr = Trainer(model, loss, sampler, tmp_path, _cfg(), val_sampler=val)
    first, second = tr.validate(), tr.validate()
    assert first["loss"] > 0 and first == second
    assert val.calls == tr.cfg.val_batches  # drawn once; redrawn, the sampler's RNG would move on
