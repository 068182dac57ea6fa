import json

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
    res = Trainer(model, loss, Slow(), tmp_path, cfg).fit()
    assert 20 <= res.step <= 80  # ~0.6 s / ~0.011 s per step, far below the 10k cap
    summary = json.loads((tmp_path / "train_summary.json").read_text())
    assert summary["target_steps"] == res.step and not summary["stopped_early"]
    lrs = [v for _, v in read_csv_scalar(tmp_path, "train/lr")]
    assert lrs[-1] == pytest.approx(1e-3, rel=0.2)  # the cosine reached its floor (0.1 x peak)
