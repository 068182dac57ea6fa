"""The main job and the reproduction, end to end with tiny sizes, as child processes."""

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

TINY_TRAIN = '["train.batch_size=2","train.val_every=100","train.checkpoint_every=100"]'
TINY_EVAL = '["eval.max_steps=12","eval.num_envs=1"]'


def _run(module, args, cwd):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    res = subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=600, cwd=cwd, env=env
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return res.stdout


def test_reproduction_runs_every_stage_then_resumes_without_redoing_any(tmp_path):
    args = [
        "tasks=[hotpot]",
        "root=r",
        "collect_episodes=2",
        "collect_workers=1",
        "train_steps=3",
        f"train_overrides={TINY_TRAIN}",
        "eval_episodes=1",
        "eval_videos=0",
        f"eval_overrides={TINY_EVAL}",
    ]
    out = _run("onetwovla.cli.reproduce", args, tmp_path)
    assert "training 3 runs (3 steps each" in out and "evaluating 3 (task, method) pairs" in out
    root = tmp_path / "r"
    for m in ("onetwovla", "flat", "dual_system"):
        assert json.loads((root / "hotpot" / m / "train_summary.json").read_text())["step"] == 3
    rep = json.loads((root / "report" / "report.json").read_text())
    assert set(rep["capabilities"]) == {"onetwovla", "flat", "dual_system"}
    assert all(rep["summaries"][m]["hotpot"]["episodes"] == 1 for m in rep["capabilities"])
    # the dual-system's System Two (the task's OneTwoVLA model) reasoned during its episode
    assert rep["summaries"]["dual_system"]["hotpot"]["reasoning_calls_per_episode"] > 0
    cap = (root / "report" / "capabilities.md").read_text()
    assert "| dual_system | 0% |" in cap and "| paper target |" in cap

    mtimes = {p: p.stat().st_mtime for p in root.glob("hotpot/*/eval/report.json")}
    again = _run("onetwovla.cli.reproduce", args, tmp_path)  # everything done: nothing re-run
    assert "training 0 runs" in again and "evaluating 0 (task, method) pairs" in again
    assert {p: p.stat().st_mtime for p in mtimes} == mtimes


def test_main_job_with_a_fixed_step_count(tmp_path):
    out = _run(
        "onetwovla.cli.main_job",
        [
            "root=m",
            "collect.episodes=2",
            "collect.workers=1",
            "train_steps=4",
            f"train_overrides={TINY_TRAIN}",
            "eval.episodes=1",
            "eval.videos=0",
            "eval.num_envs=1",
            "eval.max_steps=12",
        ],
        tmp_path,
    )
    assert "4 steps of training per method" in out
    assert "onetwovla: 4 steps in" in out and "flat: 4 steps in" in out
    assert "| Hotpot | onetwovla | 0/1" in out and "| Hotpot | flat | 0/1" in out
    assert (tmp_path / "m" / "report" / "report.md").is_file()


def test_main_job_bound_sizes_training_after_collection(tmp_path):
    """With ``job_minutes`` the training budget is set after collection from what is left: here
    the bound is far too short, so each run gets the floor (the 3-s cap) and the job says so."""
    out = _run(
        "onetwovla.cli.main_job",
        [
            "root=m",
            "collect.episodes=1",
            "collect.workers=1",
            "train_minutes=0.05",
            "job_minutes=0.01",
            "probe_steps=16",
            "eval_reserve=2.5",
            f"train_overrides={TINY_TRAIN}",
            "eval.episodes=1",
            "eval.videos=0",
            "eval.num_envs=1",
            "eval.max_steps=8",
        ],
        tmp_path,
    )
    assert "up to 0.05 min of training per method" in out and "the whole job within 0.01 min" in out
    assert "training sized to 0.1 min each" in out and "too slow to keep the bound" in out
    # the reserve came from a flat evaluation step timed here, and the job compares the real one
    assert "a flat evaluation step measured here" in out and "x the measured flat step" in out
    # the reserve is eval_reserve times every episode at the evaluation's step limit (eval.max_steps)
    # at that step, and the job reports the evaluation's time in those terms
    assert "1 episodes of up to 8 steps" in out
    t = json.loads((tmp_path / "m" / "report" / "report.json").read_text())["timings_s"]
    assert t["eval_limit_s"] == pytest.approx(t["eval_step_s"] * 1 * 8)
    assert t["eval_reserve_s"] == pytest.approx(2.5 * t["eval_limit_s"])
    took = t["eval_s"] / t["eval_limit_s"]
    assert f"of its {t['eval_reserve_s']:.0f} s reserve ({took:.2f}x every episode at its limit" in out
    assert not (tmp_path / "m" / "probe").exists()
    for m in ("onetwovla", "flat"):
        s = json.loads((tmp_path / "m" / "hotpot" / m / "train_summary.json").read_text())
        assert s["step"] >= 1


def test_main_job_refuses_a_step_limit_hidden_in_eval_overrides(tmp_path):
    """The evaluation reserve is sized by ``eval.max_steps``; one passed through ``eval_overrides``
    would go unseen by it, so the job stops before collecting anything."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    res = subprocess.run(
        [sys.executable, "-m", "onetwovla.cli.main_job", "root=m", 'eval_overrides=["eval.max_steps=8"]'],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=env,
    )
    assert res.returncode != 0
    assert "eval.max_steps=N, not in eval_overrides" in res.stdout + res.stderr
    assert not (tmp_path / "m").exists()
