"""Kill a training subprocess mid-run, resume it, and compare with an uninterrupted run."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from onetwovla.train.loggers import read_csv_scalar

JOB = str(Path(__file__).with_name("toy_job.py"))


def _run(run_dir, steps, delay):
    return subprocess.run(
        [sys.executable, JOB, str(run_dir), str(steps), str(delay)],
        check=True,
        capture_output=True,
        timeout=120,
    )


def test_kill_and_resume_continues_step_count_and_loss_curve(tmp_path):
    steps = 100
    _run(tmp_path / "ref", steps, 0.0)
    ref = read_csv_scalar(tmp_path / "ref", "train/loss")

    run = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, JOB, str(run), str(steps), "0.02"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    latest = run / "checkpoints" / "latest.json"
    deadline = time.time() + 60
    while time.time() < deadline:
        if latest.is_file() and json.loads(latest.read_text())["step"] >= 40:
            break
        time.sleep(0.02)
    else:
        proc.kill()
        pytest.fail("no checkpoint at step >= 40 within 60 s")
    time.sleep(0.15)  # let it log a few steps past the checkpoint
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = json.loads(latest.read_text())["step"]
    assert killed_at < steps

    _run(run, steps, 0.0)
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["step"] == steps and summary["resumed_from"] == killed_at
    curve = read_csv_scalar(run, "train/loss")
    assert [s for s, _ in curve] == [s for s, _ in ref]  # no gap, no duplicate row
    for (s, a), (_, b) in zip(curve, ref):
        assert a == pytest.approx(b, rel=1e-5, abs=1e-7), f"loss differs at step {s}"
