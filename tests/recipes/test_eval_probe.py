"""The main job's evaluation probe: the evaluator's cost per env step here, for the flat baseline
with a one-step model, before any real training."""

import pytest
import torch
from recipe_helpers import collect_hotpot, compose


@pytest.fixture(scope="module")
def nocam_hotpot(tmp_path_factory):
    root = tmp_path_factory.mktemp("probe_data") / "hotpot"
    collect_hotpot(root, cameras=False)
    return root


def _recipe(root, data, method="flat"):
    return compose([f"method={method}", f"root={root}", f"task.dataset={data}", "val_fraction=0.5"])


def test_probe_times_the_flat_evaluation_and_cleans_up(nocam_hotpot, tmp_path, monkeypatch):
    import onetwovla.eval.evaluator as evaluator
    from onetwovla.eval.probe import eval_step_seconds

    seen = {}
    real = evaluator.evaluate

    def spy(policy, layout, cfg, **kw):
        seen["cfg"], seen["method"] = cfg, policy.cfg.method
        summary, results = real(policy, layout, cfg, **kw)
        seen["steps"] = sum(r.steps for r in results)
        seen["wall"] = summary["eval_wall_s"]
        return summary, results

    monkeypatch.setattr(evaluator, "evaluate", spy)
    torch.set_num_threads(2)
    work = tmp_path / "probe"
    step_s = eval_step_seconds(_recipe(tmp_path, nocam_hotpot), work, steps=6, num_envs=2)
    # the flat policy on two envs, every episode cut at 6 steps, no videos
    assert seen["method"] == "flat"
    ecfg = seen["cfg"]
    assert (ecfg.num_envs, ecfg.episodes, ecfg.max_steps, ecfg.videos) == (2, 2, 6, 0)
    assert seen["steps"] == 12
    assert step_s == pytest.approx(seen["wall"] / 12) and step_s > 0
    assert not work.exists()  # the one-step run is removed
    assert torch.get_num_threads() == 2  # the caller's threads are restored
    torch.set_num_threads(1)


def test_probe_refuses_a_method_other_than_flat(nocam_hotpot, tmp_path):
    from onetwovla.eval.probe import eval_step_seconds

    with pytest.raises(ValueError, match="method=flat"):
        eval_step_seconds(_recipe(tmp_path, nocam_hotpot, "onetwovla"), tmp_path / "p")
    with pytest.raises(ValueError, match="steps"):
        eval_step_seconds(_recipe(tmp_path, nocam_hotpot), tmp_path / "p", steps=0)


def test_probes_side_by_side_return_the_slower_step(nocam_hotpot, tmp_path):
    """``copies=2``: two spawned probes start their evaluations together (as the main job's two
    evaluations run); a failing probe is reported by name instead of hanging the other."""
    from onetwovla.eval.probe import eval_step_seconds

    work = tmp_path / "probe"
    step_s = eval_step_seconds(_recipe(tmp_path, nocam_hotpot), work, steps=4, num_envs=1, copies=2)
    assert 0 < step_s < 10 and not work.exists()
    missing = _recipe(tmp_path, tmp_path / "no_such_dataset")
    with pytest.raises(RuntimeError, match="probe failed: FileNotFoundError.*no_such_dataset"):
        eval_step_seconds(missing, tmp_path / "p2", steps=4, num_envs=1, copies=2)
    with pytest.raises(ValueError, match="copies"):
        eval_step_seconds(missing, tmp_path / "p3", copies=0)


def test_a_probe_process_that_dies_is_an_error_not_a_wait():
    import queue
    from types import SimpleNamespace

    from onetwovla.eval.probe import _gather

    results = queue.Queue()
    results.put(0.005)
    alive, killed = SimpleNamespace(exitcode=None), SimpleNamespace(exitcode=-9)
    with pytest.raises(RuntimeError, match=r"died \(exit code -9\)"):
        _gather(results, [alive, killed], timeout_s=60.0)
    results.put(0.005)
    with pytest.raises(TimeoutError, match="1 of 2 results in 0.2 s"):
        _gather(results, [alive, alive], timeout_s=0.2)
    results.put(0.004)
    results.put(0.006)
    assert _gather(results, [alive, SimpleNamespace(exitcode=0)], timeout_s=5.0) == [0.004, 0.006]
