"""The installed console scripts find the packaged recipes (Hydra resolves them as a module)."""

import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.parametrize(
    "module,args,expected",
    [
        ("onetwovla.cli.main_job", [], ("task:", "id:")),
        ("onetwovla.cli.train", ["task=grounding_single", "method=flat"], ("task:", "id: grounding_single")),
        ("onetwovla.cli.evaluate", ["task=cocktail", "method=dual_system"], ("task:", "name: dual_system")),
        ("onetwovla.cli.reproduce", [], ("tasks:", "methods:")),
    ],
)
def test_entry_point_composes_its_recipe(module, args, expected, tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", module, "--cfg", "job", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,  # away from the source tree: imports go through the installed package
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert all(e in res.stdout for e in expected), res.stdout[:2000]


def test_job_commands_compose_in_their_clis(tmp_path):
    """The collect / train / eval command lines that the main job and the reproduction build are
    valid overrides of those CLIs' recipes and carry the task's collection options and the budget."""
    import yaml

    from onetwovla.cli._jobs import collect_cmd, eval_cmd, train_cmd

    task = {
        "name": "Hotpot",
        "dataset": str(tmp_path / "data"),
        "collect": {
            "episodes": 100,
            "seed": 7,
            "failures": 0.5,
            "interaction": 0.0,
            "env": {"food_miss_prob": 0.3},
        },
    }
    cmds = {
        "collect": collect_cmd(task, episodes=3, workers=1),
        "collect_nocam": collect_cmd(task, episodes=3, workers=1, cameras=False),
        "train": train_cmd("hotpot", "flat", tmp_path, "tiny", 60.0, ["train.batch_size=4"]),
        # a job's own overrides (the main job's step cap) first, train_sizing's after: the later wins
        "steps": train_cmd("hotpot", "flat", tmp_path, "tiny", None, ["train.steps=9", "train.steps=7"]),
        "eval": eval_cmd("hotpot", "flat", tmp_path, episodes=2, videos=0, overrides=["eval.num_envs=1"]),
    }
    jobs = {}
    for name, cmd in cmds.items():
        res = subprocess.run(
            [*cmd, "--cfg", "job"], capture_output=True, text=True, timeout=120, cwd=tmp_path
        )
        assert res.returncode == 0, (name, res.stderr[-2000:])
        jobs[name] = yaml.safe_load(res.stdout)
    c, t, e = jobs["collect"], jobs["train"], jobs["eval"]
    assert (c["task"], c["episodes"], c["seed"], c["failures"], c["workers"]) == ("Hotpot", 3, 7, 0.5, 1)
    assert c["root"] == task["dataset"] and c["env"] == {"food_miss_prob": 0.3}
    assert c["cameras"] is True and jobs["collect_nocam"]["cameras"] is False
    assert t["method"]["name"] == "flat" and t["threads"] == 1 and t["train"]["batch_size"] == 4
    assert t["train"]["time_budget_s"] == 60.0 and t["train"]["time_limit_s"] == 66.0
    fixed = jobs["steps"]["train"]  # no budget: the given step count, no wall-time sizing
    assert fixed["steps"] == 7 and fixed["time_budget_s"] is None and fixed["time_limit_s"] is None
    assert e["eval"]["episodes"] == 2 and e["eval"]["num_envs"] == 1 and e["root"] == str(tmp_path)


def test_train_sizing_fixed_steps_or_wall_time():
    """A job's runs train a fixed step count when ``train_steps`` is set (it wins over the recipe's
    ``train.steps`` cap: later overrides win), else a wall-time budget; neither is an error."""
    from onetwovla.cli._jobs import train_sizing

    assert train_sizing(13.5, None) == (810.0, [], "13.5 min")
    assert train_sizing(13.5, 7000) == (None, ["train.steps=7000"], "7000 steps")
    for minutes, steps in ((None, None), (0, None), (None, 0)):
        with pytest.raises(ValueError, match="train_"):
            train_sizing(minutes, steps)


def test_job_bound_sizes_training_from_what_collection_left():
    """The main job's bound: a fast machine trains the full ``train_minutes``; a slow one gets what
    is left after the collection and the evaluation reserve; a hopeless one the floor, flagged."""
    from onetwovla.cli._jobs import job_train_budget

    assert job_train_budget(13.5, None, 500.0, 400.0) == (810.0, False)  # no bound: as given
    # 19 min = 1140 s; 1140 - 100 - 250 - 80 = 710 < 810
    assert job_train_budget(13.5, 19, 100.0, 250.0, overhead_s=80.0) == (710.0, False)
    assert job_train_budget(13.5, 25, 100.0, 250.0) == (810.0, False)  # capped at train_minutes
    budget, floored = job_train_budget(13.5, 19, 137.0, 337.5)  # 1140 - 137 - 337.5 - 45
    assert budget == pytest.approx(620.5) and not floored
    assert job_train_budget(13.5, 19, 900.0, 900.0) == (60.0, True)  # the floor, and it says so
    assert job_train_budget(0.5, 19, 900.0, 900.0) == (30.0, True)  # a floor above the cap is the cap
    assert job_train_budget(13.5, 19, 100.0, 0.0, overhead_s=0.0) == (810.0, False)
    for bad in ({"job_minutes": 0}, {"eval_reserve_s": -1.0}, {"overhead_s": -1.0}):
        kw = {"job_minutes": 19, "eval_reserve_s": 0.0, **bad}
        with pytest.raises(ValueError, match="job_minutes"):
            job_train_budget(13.5, kw.pop("job_minutes"), 0.0, **kw)


def test_eval_reserve_is_every_episode_at_its_limit_at_the_measured_speed():
    """The reserve scales with the measured flat evaluation step, the episodes, their step limit
    and the evaluations run one after another."""
    from onetwovla.cli._jobs import eval_reserve_s

    # 20 Hotpot episodes of up to 400 steps, 2.5x a 10 ms flat evaluation step: 200 s
    assert eval_reserve_s(2.5, 0.01, 20, 400) == pytest.approx(200.0)
    assert eval_reserve_s(2.5, 0.01, 20, 400, rounds=2) == pytest.approx(400.0)
    assert eval_reserve_s(2.5, 0.02, 20, 400) == pytest.approx(2 * eval_reserve_s(2.5, 0.01, 20, 400))
    for bad in ((-1, 0.01), (2.5, -0.01)):
        with pytest.raises(ValueError, match="ratio"):
            eval_reserve_s(*bad, 20, 400)


def _alive(pid: int) -> bool:
    """``pid`` runs (a zombie waiting for its reaper does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.parametrize("how", ["sigterm", "failure", "sigkill"])
def test_run_jobs_leaves_no_child_running(how, tmp_path):
    """A job runner stopped by SIGTERM, by one of its jobs failing, or killed outright (SIGKILL, on
    Linux), leaves none of its jobs running."""
    import os
    import signal
    import time

    pids = tmp_path / "pids"
    pids.mkdir()
    touch = f"pathlib.Path({str(pids)!r}, str(os.getpid())).touch()"
    sleeper = f"import os, time, pathlib; {touch}; time.sleep(99)"
    cmds = [[sys.executable, "-c", sleeper]] * 2
    if how == "failure":
        cmds.append([sys.executable, "-c", "import time; time.sleep(2); raise SystemExit(3)"])
    runner = (
        "import sys; from pathlib import Path; from onetwovla.cli._jobs import run_jobs; "
        f"run_jobs({cmds!r}, [Path({str(tmp_path)!r}, f'job{{i}}.log') for i in range({len(cmds)})], "
        f"{len(cmds)}, 'test jobs')"
    )
    parent = subprocess.Popen([sys.executable, "-c", runner], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    children = [int(p.name) for p in pids.iterdir()]
    assert len(children) == 2 and all(_alive(c) for c in children)
    if how == "sigterm":
        os.kill(parent.pid, signal.SIGTERM)
    elif how == "sigkill":
        os.kill(parent.pid, signal.SIGKILL)
    _, err = parent.communicate(timeout=60)
    assert parent.returncode != 0
    if how == "sigkill":
        assert parent.returncode == -signal.SIGKILL
        deadline = time.monotonic() + 30
        while any(_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.1)
    else:
        assert ("stopped by signal" in err) if how == "sigterm" else ("test jobs failed" in err), err[-2000:]
    assert not any(_alive(c) for c in children)
