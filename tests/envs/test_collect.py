"""onetwovla-collect: same seed -> same dataset, resumable, annotations inside."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from onetwovla.cli.collect import CollectConfig, collect, episode_variant, from_recipe
from onetwovla.data.storage import DemoDataset
from onetwovla.envs.base import OBJECT_DIM


def _cfg(root, episodes, **kw):
    return CollectConfig(
        task="GroundingSingle", episodes=episodes, root=str(root), seed=11, commit_every=1, **kw
    )


def _read(root):
    ds = DemoDataset(root, cache=False)
    out = []
    for i in range(ds.num_episodes):
        e = ds.episode(i)
        out.append((e.images, e.proprio, e.action, e.objects, e.annotation.to_json()))
    return out


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        for k in x[0]:
            np.testing.assert_array_equal(x[0][k], y[0][k])
        for i in (1, 2, 3):
            np.testing.assert_array_equal(x[i], y[i])
        assert x[4] == y[4]


def test_same_seed_same_dataset_and_resume(tmp_path):
    full = collect(_cfg(tmp_path / "a", 3))
    assert full["episodes"] == 3 and full["skipped"] == 0
    collect(_cfg(tmp_path / "b", 1))
    resumed = collect(_cfg(tmp_path / "b", 3))  # continues after the committed episode
    assert resumed["new_episodes"] == 2
    a, b = _read(tmp_path / "a"), _read(tmp_path / "b")
    _same(a, b)
    assert a[0][0]["base"].shape[1:] == (64, 64, 3) and a[0][3].shape[1:] == (12, OBJECT_DIM)
    anns = [json.loads(x[4]) for x in a]
    assert [x["episode"] for x in anns] == [0, 1, 2]
    assert all(x["intervals"][0]["kind"] == "reasoning" for x in anns)


def test_resume_with_other_settings_is_refused(tmp_path):
    collect(_cfg(tmp_path / "c", 1))
    with pytest.raises(ValueError, match="other settings"):
        collect(CollectConfig(task="GroundingSingle", episodes=2, root=str(tmp_path / "c"), seed=12))


def test_perturb_is_a_collection_setting_and_a_dataset_from_before_it_resumes(tmp_path):
    root = tmp_path / "p"
    collect(_cfg(root, 1, cameras=False))
    marker = root / "collect.json"
    settings = json.loads(marker.read_text())
    assert settings["perturb"] == 0.0
    del settings["perturb"]  # a dataset collected before the option
    marker.write_text(json.dumps(settings))
    assert collect(_cfg(root, 2, cameras=False))["new_episodes"] == 1
    with pytest.raises(ValueError, match="other settings"):
        collect(_cfg(root, 3, cameras=False, perturb=0.005))
    with pytest.raises(ValueError, match="perturb"):
        collect(_cfg(tmp_path / "q", 1, perturb=-1.0))
    assert not (tmp_path / "q").exists()


def test_variants_are_drawn_per_episode_from_the_seed():
    a = [episode_variant("Hotpot", 0, i, 0.5, 0.5) for i in range(20)]
    b = [episode_variant("Hotpot", 0, i, 0.5, 0.5) for i in range(20)]
    assert a == b
    assert any(kw["misalign_prob"] == 1.0 for kw, _ in a) and any(kw.get("interaction") for kw, _ in a)
    kinds = {
        next(iter(k for k in kw), None)
        for kw, _ in (episode_variant("Cocktail", 0, i, 0, 1) for i in range(20))
    }
    assert kinds == {"ask", "interruption"}
    with pytest.raises(ValueError, match="failures"):
        collect(CollectConfig(task="Hotpot", failures=2.0, root="unused"))


def test_unknown_task_is_refused():
    with pytest.raises(ValueError, match="not one of"):
        collect(CollectConfig(task="Juggling", root="unused"))


def test_a_task_recipe_gives_the_collection_its_defaults():
    cfg = from_recipe(CollectConfig(recipe="grounding_single"))
    assert (cfg.task, cfg.episodes, cfg.num_objects, cfg.root) == (
        "GroundingSingle",
        200,
        4,  # the recipe's evaluation env has 4 object rows; the CLI's own default is 12
        "datasets/grounding_single",
    )
    # what the command line set wins; env switches merge key by key
    cfg = from_recipe(
        CollectConfig(
            recipe="hotpot_regrasp",
            episodes=3,
            root="here",
            env={"interaction": True, "retry_step": "retract"},
        ),
        given={"episodes", "root", "env"},
    )
    assert (cfg.task, cfg.episodes, cfg.root) == ("Hotpot", 3, "here")
    assert cfg.env == {"food_miss_prob": 0.3, "retry_step": "retract", "interaction": True}
    assert from_recipe(CollectConfig(recipe="hotpot_regrasp")).env["retry_step"] == "plan"
    assert from_recipe(CollectConfig(task="Cocktail")) == CollectConfig(task="Cocktail")
    with pytest.raises(ValueError, match=r"recipe='hotpot': fill it in first, collect\(from_recipe"):
        collect(CollectConfig(recipe="hotpot"))  # not silently collected with the CLI's defaults


def test_a_bad_recipe_is_refused_by_name():
    with pytest.raises(ValueError, match=r"no task recipe .*nothere\.yaml; known: \[.*'hotpot'"):
        from_recipe(CollectConfig(recipe="nothere"))
    with pytest.raises(ValueError, match="recipe=hotpot collects task Hotpot.*task=Cocktail"):
        from_recipe(CollectConfig(recipe="hotpot", task="Cocktail"), given={"task"})


def test_the_cli_collects_a_recipes_rows(tmp_path):
    root = tmp_path / "gs"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "onetwovla.cli.collect",
            "recipe=grounding_single",
            "episodes=1",
            f"root={root}",
        ],
        check=True,
        capture_output=True,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    settings = json.loads((root / "collect.json").read_text())
    assert (settings["task"], settings["num_objects"]) == ("GroundingSingle", 4)
    assert DemoDataset(root, cache=False).episode(0).objects.shape[1:] == (4, OBJECT_DIM)
