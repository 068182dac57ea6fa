"""Annotating LeRobot folders in place: one written by DemoWriter and a plain LeRobot one (proprio as
``observation.state``), through the library and the ``onetwovla-annotate`` CLI; ``cot.json`` export."""

import json

import gymnasium as gym
import pytest

import onetwovla.envs  # noqa: F401
from onetwovla.annotate.dataset import FolderReader, annotate_folder
from onetwovla.annotate.plan import PlanSpec, load_plan
from onetwovla.cli.annotate import AnnotateConfig, run
from onetwovla.data.annotation import load_cot
from onetwovla.data.storage import DemoDataset, DemoWriter, demo_features
from onetwovla.envs.base import OBJECT_DIM
from onetwovla.envs.rollout import run_expert


@pytest.fixture(scope="module")
def demos():
    env = gym.make("onetwovla/TomatoEgg-v0", image_size=16, num_objects=6)
    out = [run_expert(env, seed=s) for s in (0, 1)]
    return out, tuple(env.unwrapped.plan)


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory, demos):
    d, steps = demos
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    path.write_text(json.dumps({"instruction": d[0].instruction, "plan": list(steps)}))
    return path


def test_annotate_demo_writer_folder(tmp_path, demos, plan_file):
    ds, steps = demos
    root = tmp_path / "demo"
    with DemoWriter.create(
        root, demo_features(16, max_objects=6, object_dim=OBJECT_DIM), commit_every=10
    ) as w:
        for d in ds:
            w.add_episode(d.arrays, task=d.instruction)  # no annotation: one acting interval
    assert len(DemoDataset(root).annotation(0).intervals) == 1
    anns = annotate_folder(root, load_plan(plan_file), cot=tmp_path / "cot.json")
    back = DemoDataset(root)
    assert back.annotations == anns
    assert [len(a.reasoning_intervals) for a in anns] == [len(steps) + 1] * 2
    lengths = {a.episode: a.num_frames for a in anns}
    assert load_cot(tmp_path / "cot.json", lengths) == anns
    # reopening for appending keeps the annotation
    w = DemoWriter.open(root)
    assert w.num_episodes == 2
    w.close()


def test_cli_on_plain_lerobot_folder(tmp_path, demos, plan_file):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds, steps = demos
    root = tmp_path / "plain"
    feats = {
        "observation.images.base": {
            "dtype": "image",
            "shape": (16, 16, 3),
            "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": (7,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": None},
    }
    lr = LeRobotDataset.create("local/plain", fps=20, features=feats, root=root, use_videos=False)
    for d in ds:
        for t in range(d.num_frames):
            lr.add_frame(
                {
                    "observation.images.base": d.arrays["images.base"][t],
                    "observation.state": d.arrays["proprio"][t],
                    "action": d.arrays["action"][t],
                    "task": d.instruction,
                }
            )
        lr.save_episode()
    lr.finalize()
    assert FolderReader(root).proprio_key == "observation.state"
    out = run(AnnotateConfig(root=str(root), plan=str(plan_file), captioner="none"))
    assert out["episodes"] == 2 and out["reasoning_intervals"]["total"] == 2 * (len(steps) + 1)
    anns = DemoDataset(root).annotations
    assert all(iv.updated.scene is None for a in anns for iv in a.reasoning_intervals)
    assert anns[0].intervals[0].updated.next_step == steps[0]
    assert json.loads((root / "cot.json").read_text())["0"]["segments"][0]["start_step"] == 0
    assert len(LeRobotDataset("local/plain", root=root)) == sum(d.num_frames for d in ds)


def test_bad_inputs(tmp_path, plan_file):
    with pytest.raises(FileNotFoundError, match="meta/info.json"):
        FolderReader(tmp_path)
    bad = tmp_path / "plan.json"
    bad.write_text(json.dumps({"instruction": "x", "steps": []}))
    with pytest.raises(ValueError, match="unknown field"):
        load_plan(bad)
    bad.write_text("{")
    with pytest.raises(ValueError, match="invalid JSON"):
        load_plan(bad)
    with pytest.raises(ValueError, match="non-empty list"):
        PlanSpec("Do it.", ())
    with pytest.raises(ValueError, match="annotator"):
        run(AnnotateConfig(root=str(tmp_path), plan=str(plan_file), annotator="magic"))
