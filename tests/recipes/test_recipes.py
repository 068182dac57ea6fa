"""Every recipe composes, and every method trains and evaluates end to end with tiny overrides."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from recipe_helpers import METHODS, TASKS, TINY, compose

from onetwovla.data.samples import TrainingSampler
from onetwovla.eval.recipe import evaluate_from_recipe
from onetwovla.modules import OneTwoVLAConfig
from onetwovla.train.config import TrainConfig
from onetwovla.train.recipe import RECIPE_FILE, train_from_recipe, training_settings


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("method", METHODS)
def test_every_task_pairs_with_every_method(task, method):
    cfg = compose([f"task={task}", f"method={method}", "root=/r"])
    assert cfg["run_dir"] == f"/r/{task}/{method}"
    assert cfg["task"]["dataset"].startswith(f"/r/data/{task}")
    assert cfg["method"]["prefix_mode"] in ("reasoning", "instruction", "next_step")
    TrainConfig.from_dict(cfg["train"])  # the train block is a valid TrainConfig
    import onetwovla.envs

    assert cfg["task"]["name"] in onetwovla.envs.TASKS
    if method == "dual_system":
        assert cfg["method"]["reasoner_run"] == f"/r/{task}/onetwovla"


def test_main_recipe_composes():
    cfg = compose(["root=/m"], name="main")
    assert cfg["methods"] == ["onetwovla", "flat"] and cfg["task"]["id"] == "hotpot"
    assert cfg["task"]["dataset"] == "/m/data/hotpot"


def test_two_fresh_runs_with_one_seed_train_the_same(hotpot_dataset, tmp_path):
    """Initial weights, batches and flow noise all follow ``train.seed``: equal seeds give equal
    loss curves and weights, another seed does not."""
    from safetensors.torch import load_file

    torch.set_num_threads(1)
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        torch.manual_seed(1000 + ord(name))  # whatever the caller's RNG holds
        over = [f"root={tmp_path / name}", f"task.dataset={hotpot_dataset}", f"+train.seed={seed}", *TINY]
        res = train_from_recipe(compose(["method=onetwovla", *over]))
        log = (tmp_path / name / "hotpot" / "onetwovla" / "logs").rglob("train/loss.csv")
        curve = next(log).read_text()
        weights = load_file(next((res.checkpoint / "model").glob("*.safetensors")))
        runs[name] = (curve, weights)
    assert runs["a"][0] == runs["b"][0]
    assert runs["a"][1].keys() == runs["b"][1].keys()
    assert all(torch.equal(runs["a"][1][k], runs["b"][1][k]) for k in runs["a"][1])
    assert runs["a"][0] != runs["c"][0]


def test_object_names_tie_object_tokens_to_the_tokenizers_names(hotpot_dataset, tmp_path):
    """``object_names=true``: the tokenizer keeps every catalogue name whole, the checkpoint's config
    holds each category's name ids, and the policy it saves evaluates."""
    from onetwovla.data.tokenizer import OneTwoTokenizer
    from onetwovla.envs.catalogue import NUM_CATEGORIES, by_name
    from onetwovla.train.recipe import category_names

    torch.set_num_threads(1)
    cfg = compose(["object_names=true", f"root={tmp_path}", f"task.dataset={hotpot_dataset}", *TINY])
    res = train_from_recipe(cfg)
    model_dir = res.checkpoint / "model"
    saved = json.loads((model_dir / "config.json").read_text())["config"]["category_tokens"]
    tok = OneTwoTokenizer.load(model_dir / "tokenizer")
    names = category_names()
    assert len(saved) == NUM_CATEGORIES and saved[len(names) :] == [[]] * (NUM_CATEGORIES - len(names))
    for name in ("beef", "hotpot strainer", "orange-flavored vodka"):
        ids = saved[by_name(name).category_id - 1]
        assert ids == tok.name_ids(name) == tok.encode(name)
    sentence = tok.encode("Put the green bok choy into the hotpot strainer.")
    strainer = saved[by_name("hotpot strainer").category_id - 1]
    assert any(sentence[i : i + len(strainer)] == strainer for i in range(len(sentence)))
    summary, results, _ = evaluate_from_recipe(cfg)
    assert summary["episodes"] == 1 and results[0].num_reasoning >= 1


def test_object_mentions_follow_the_task_file_unless_the_command_says():
    from onetwovla.train.recipe import uses_object_mentions

    assert uses_object_mentions(compose(["task=grounding_open_world"]))
    assert not uses_object_mentions(compose(["task=grounding_open_world", "object_mentions=false"]))
    assert not uses_object_mentions(compose(["task=hotpot"]))
    assert uses_object_mentions(compose(["task=hotpot", "object_mentions=true"]))


def test_object_mentions_read_the_reasoning_s_first_name(hotpot_dataset, tmp_path):
    """``object_mentions=true``: the checkpoint holds each category's name ids and the tokenizer's
    line-break ids, and the trained model marks the object the reasoning names first."""
    from onetwovla.data.prompt import prefix_text
    from onetwovla.data.tokenizer import OneTwoTokenizer
    from onetwovla.envs.catalogue import by_name
    from onetwovla.modules import OneTwoVLA

    torch.set_num_threads(1)
    cfg = compose(["object_mentions=true", f"root={tmp_path}", f"task.dataset={hotpot_dataset}", *TINY])
    res = train_from_recipe(cfg)
    model = OneTwoVLA.from_pretrained(res.checkpoint / "model").eval()
    tok = OneTwoTokenizer.load(res.checkpoint / "model" / "tokenizer")
    assert model.config.category_tokens == ()  # the names' embeddings stay off
    assert model.config.line_break_tokens == tuple(tok.line_break_ids()) != ()
    text = prefix_text("Dip the beef for me.", (), "Now I need to: Put the cabbage into the hotpot strainer.")
    ids, mask = tok.encode_prefix(text, model.config.max_prefix_len)
    codes = model.objects.mention_codes(torch.as_tensor(ids)[None], torch.as_tensor(mask)[None])[0]
    beef, cabbage, strainer = (by_name(n).category_id for n in ("beef", "cabbage", "hotpot strainer"))
    assert (codes[beef].item(), codes[cabbage].item(), codes[strainer].item()) == (3, 1, 2)
    assert int((codes > 0).sum()) == 3
    summary, _, _ = evaluate_from_recipe(cfg)
    assert summary["episodes"] == 1


@pytest.mark.slow
def test_baselines_keep_pi0s_layout_without_state_token_or_reference_frame():
    from onetwovla.train.recipe import model_overrides

    # OneTwoVLA: tiny's prefix (no state token, reference frame) and s_t for the decision alone
    on = {"decision_state": True, "decision_history": True}
    assert model_overrides(compose(["method=onetwovla"])) == on
    assert model_overrides(compose(["method=onetwovla_vl"])) == on
    off = compose(["method=onetwovla", "+model.overrides.decision_state=false"])
    assert model_overrides(off) == {"decision_state": False, "decision_history": True}
    assert not OneTwoVLAConfig.tiny(**model_overrides(off)).decision_state
    for method in ("flat", "dual_system"):
        pi0 = {"state_token": False, "use_reference": False}
        assert model_overrides(compose([f"method={method}"])) == pi0
        on = compose([f"method={method}", "+model.overrides.state_token=true"])
        assert model_overrides(on) == {"state_token": True, "use_reference": False}  # the command line wins


def test_every_method_trains_and_evaluates(hotpot_dataset, tmp_path):
    torch.set_num_threads(1)
    for method in ("onetwovla", "flat", "dual_system"):  # dual_system reads the onetwovla run
        cfg = compose([f"method={method}", f"root={tmp_path}", f"task.dataset={hotpot_dataset}", *TINY])
        res = train_from_recipe(cfg)
        assert res.step == 2 and (res.checkpoint / "model" / "policy.json").is_file()
        summary, results, paths = evaluate_from_recipe(cfg)
        assert summary["episodes"] == 1 and results[0].steps == 12
        rep = json.loads(paths["json"].read_text())
        assert rep["summaries"][method]["Hotpot"]["episodes"] == 1
        said = rep["episodes"][method]["Hotpot"][0]["reasoning"]  # each reasoning step's R, in the report
        assert len(said) == results[0].num_reasoning
        if method == "onetwovla":
            assert results[0].num_reasoning >= 1  # reasoning is forced at the start
            assert said[0]["step"] == 0 and isinstance(said[0]["text"], str)
        if method == "flat":
            assert results[0].num_reasoning == 0 and said == []
        saved = json.loads((res.checkpoint / "model" / "config.json").read_text())["config"]
        assert saved["state_token"] is False  # pi0's layout in every method unless overridden
        assert saved["use_reference"] is (method == "onetwovla")  # the baselines have no reference frame
        if method == "onetwovla":  # whole reference rows unless a column is named
            assert saved["reference_blank_columns"] == []
        meta = json.loads((res.checkpoint / "model" / "policy.json").read_text())
        rules = meta["sample"]["supervision"]  # the checkpoint records the rules that trained it
        assert rules["prefix_mode"] == meta["prefix_mode"]
        assert rules["use_outdated"] is (method != "onetwovla")  # OneTwoVLA's method file sets it off
        recipe = json.loads((Path(cfg["run_dir"]) / RECIPE_FILE).read_text())  # what the study compares
        assert training_settings(recipe) == json.loads(json.dumps(training_settings(cfg)))


def test_a_run_resumes_only_with_its_own_training_settings(hotpot_dataset, tmp_path):
    torch.set_num_threads(1)
    base = ["method=flat", f"root={tmp_path}", f"task.dataset={hotpot_dataset}", *TINY]
    cfg = compose(base)
    assert train_from_recipe(cfg).step == 2
    recipe = Path(cfg["run_dir"]) / RECIPE_FILE
    # the same command (another logging cadence or time limit alike) resumes the run
    res = train_from_recipe(compose([*base, "train.log_every=2"]))
    assert (res.step, res.resumed_from) == (2, 2)
    before = recipe.read_text()
    with pytest.raises(ValueError, match=r"recipe\.json.*train\.lr: 0\.001 -> 0\.0005"):
        train_from_recipe(compose([*base, "train.lr=5e-4"]))
    with pytest.raises(ValueError, match=r"model\.overrides\.state_token: None -> True"):
        train_from_recipe(compose([*base, "+model.overrides.state_token=true"]))
    assert recipe.read_text() == before  # the run's own recipe file is left as it was


def test_replay_memmaps_live_in_the_run_folder_and_a_stale_set_is_removed(hotpot_dataset, tmp_path):
    torch.set_num_threads(1)
    cfg = compose(["method=flat", f"root={tmp_path}", f"task.dataset={hotpot_dataset}", *TINY])
    stale = Path(cfg["run_dir"]) / "scratch" / "train"  # as a killed run leaves it
    stale.mkdir(parents=True)
    (stale / "junk.memmap").write_bytes(b"0" * 1024)
    seen = {}
    real = TrainingSampler.__init__

    def spy(self, *a, **kw):
        seen.setdefault("dirs", []).append(kw.get("scratch_dir"))
        seen["stale_left"] = (stale / "junk.memmap").exists()
        real(self, *a, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(TrainingSampler, "__init__", spy)
        res = train_from_recipe(cfg)
    assert res.step == 2
    run = Path(cfg["run_dir"])
    assert seen["dirs"] == [run / "scratch" / "train", run / "scratch" / "val"]
    assert seen["stale_left"] is False  # removed before the new buffers are built
    assert not (run / "scratch").exists()  # and the new ones are removed at the end


@pytest.mark.slow
def test_cli_entry_points(hotpot_dataset, tmp_path):
    args = [f"root={tmp_path}", f"task.dataset={hotpot_dataset}", "method=flat", *TINY]
    out = subprocess.run(
        [sys.executable, "-m", "onetwovla.cli.train", *args], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout[out.stdout.index("{") :])["step"] == 2
    elsewhere = tmp_path / "second_eval"
    out = subprocess.run(
        [sys.executable, "-m", "onetwovla.cli.evaluate", *args, f"eval.out_dir={elsewhere}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "| Hotpot | flat |" in out.stdout and "report.json" in out.stdout
    assert (elsewhere / "report.json").is_file()
    assert not (tmp_path / "hotpot" / "flat" / "eval").exists()  # the run's default folder untouched


@pytest.mark.parametrize("task", TASKS)
def test_every_task_recipe_builds_its_eval_envs(task, tmp_path):
    """The task's evaluation env switches are valid: a short expert-driven evaluation runs."""
    import gymnasium as gym

    from onetwovla.eval import EvalConfig, evaluate
    from onetwovla.eval.expert import ExpertDriven, NullPolicy
    from onetwovla.policy import StateLayout

    t = compose([f"task={task}", f"root={tmp_path}"])["task"]
    cfg = EvalConfig(
        task=t["name"], episodes=1, num_envs=1, env_kwargs=t["eval_env_kwargs"], max_steps=5, videos=0
    )
    env = gym.make(cfg.env_id, **cfg.env_kwargs)
    layout = StateLayout(
        max_objects=env.observation_space["objects"].shape[0],
        object_dim=env.observation_space["objects"].shape[1],
    )
    summary, results = evaluate(NullPolicy(), layout, cfg, wrappers=[ExpertDriven])
    assert results[0].steps == 5 and summary["episodes"] == 1


def test_reproduce_recipe_and_capability_rows():
    from onetwovla.cli.reproduce import capability_rows, capability_table

    cfg = compose(["root=/c"], name="reproduce")
    assert set(cfg["methods"]) == {"onetwovla", "flat", "dual_system"} and "grounding_single" in cfg["tasks"]
    # a fixed step count by default (the same models on any machine), not a wall-time budget
    assert cfg["train_minutes"] is None and cfg["train_steps"] == 12000

    def s(rate, err=0, rec=0, inter=0, handled=0, followed=0, streaks=0, s_rec=0):
        return {
            "success_rate": rate,
            "errors_injected": err,
            "errors_recovered": rec,
            "error_streaks": streaks,
            "streaks_recovered": s_rec,
            "interactions": inter,
            "interactions_handled": handled,
            "interactions_followed": followed,
        }

    rows = capability_rows(
        {
            "onetwovla": {
                "hotpot": s(1.0),
                "cocktail": s(0.5, inter=4, handled=3, followed=4),
                "hotpot_recovery": s(0.5, err=4, rec=2, streaks=2, s_rec=2),
                "hotpot_regrasp": s(0.5, err=2, rec=0, streaks=2, s_rec=0),
                "grounding_single": s(0.9),
            }
        }
    )
    assert rows["onetwovla"] == {
        "long_horizon_avg": 0.75,
        "recovery": 2 / 6,
        "recovery_streaks": 0.5,  # per streak 2 of 4, where per close it is 2 of 6
        "interaction": 0.75,
        "interaction_followed": 1.0,
        "grounding_single": 0.9,
    }
    assert "| onetwovla | 75% | 33% | 50% | 75% | 100% | 90% |" in capability_table(rows)


def test_task_model_overrides_sit_between_the_method_file_and_the_command_line():
    from onetwovla.train.recipe import model_overrides

    plain = compose(["task=hotpot", "method=flat"])
    assert "task_model_overrides" not in training_settings(plain)  # runs saved before the key compare equal
    t = compose(["task=hotpot", "method=flat", "+task.model_overrides.object_category_norm=true"])
    assert model_overrides(t) == {"state_token": False, "use_reference": False, "object_category_norm": True}
    assert training_settings(t)["task_model_overrides"] == {"object_category_norm": True}
    assert training_settings(t) != training_settings(plain)  # a run of one does not resume as the other
    # the task file beats the method file, the command line beats both
    t = compose(["task=hotpot", "method=flat", "+task.model_overrides.state_token=true"])
    assert model_overrides(t)["state_token"] is True
    t = compose(
        [
            "task=hotpot",
            "+task.model_overrides.object_category_norm=true",
            "+model.overrides.object_category_norm=false",
        ]
    )
    assert model_overrides(t)["object_category_norm"] is False


def test_a_task_files_model_override_reaches_the_saved_model(hotpot_dataset, tmp_path):
    from onetwovla.envs.base import OBJECT_COLUMNS

    torch.set_num_threads(1)
    near = "[grasp_dx,grasp_dy,grasp_dz]"
    over = [
        "+task.model_overrides.object_category_norm=true",
        f"+task.model_overrides.object_near_columns={near}",
        "+task.model_overrides.object_near_scales=[0.01,0.1]",
        f"root={tmp_path}",
    ]
    cfg = compose(["method=flat", *over, f"task.dataset={hotpot_dataset}", *TINY])
    res = train_from_recipe(cfg)
    saved = json.loads((res.checkpoint / "model" / "config.json").read_text())["config"]
    assert saved["object_category_norm"] is True and saved["state_token"] is False
    assert [OBJECT_COLUMNS[i] for i in saved["object_near_columns"]] == ["grasp_dx", "grasp_dy", "grasp_dz"]
    assert saved["object_near_scales"] == [0.01, 0.1]
    summary, _, _ = evaluate_from_recipe(cfg)
    assert summary["episodes"] == 1


def test_task_supervision_overrides_reach_the_sampler():
    from onetwovla.train.recipe import _sample_config

    g = _sample_config(compose(["task=grounding_single"]), "reasoning", 0)
    h = _sample_config(compose(["task=hotpot", "method=flat"]), "instruction", 0)
    assert g.supervision.grounding_pred_reasoning == 0.5 and g.supervision.prefix_mode == "reasoning"
    assert h.supervision.grounding_pred_reasoning == 0.0 and h.supervision.prefix_mode == "instruction"
    # OneTwoVLA's method file leaves the outdated-R rule out (the library keeps the authors' default)
    assert g.supervision.use_outdated is False and h.supervision.use_outdated is True
    on = compose(["task=cocktail_two", "+sample.supervision.use_outdated=true"])
    assert _sample_config(on, "reasoning", 0).supervision.use_outdated is True
    # the command line beats the task file, the task file beats the method file
    c = compose(["task=grounding_single", "+sample.supervision.grounding_pred_reasoning=0.2"])
    c = _sample_config(c, "reasoning", 0)
    assert c.supervision.grounding_pred_reasoning == 0.2
    m = compose(
        [
            "task=grounding_single",
            "+method.supervision.grounding_pred_reasoning=0.9",
            "+method.supervision.reasoning_dropout=0.3",
        ]
    )
    m = _sample_config(m, "reasoning", 0)
    assert m.supervision.grounding_pred_reasoning == 0.5 and m.supervision.reasoning_dropout == 0.3


@pytest.mark.slow
def test_onetwovla_vl_reads_the_synthetic_shards_directly(hotpot_dataset, tmp_path, monkeypatch):
    """OneTwoVLA-VL co-trains on the robot dataset plus the synthetic shard set as a second sampler
    source (no merged LeRobot folder); a missing shard set is an error naming the option."""
    import onetwovla.train.recipe as recipe
    from onetwovla.vl.generator import VLConfig, write_vl_dataset

    torch.set_num_threads(1)
    vl = tmp_path / "vl"
    write_vl_dataset(vl, VLConfig(num_samples=6, seed=0, shard_size=3))  # 64 px, 12 rows: as the robot data
    seen = []

    class Recording(recipe.TrainingSampler):
        def __init__(self, sources, *a, **kw):
            seen.append([(s.name, len(s), int(s.vision_language.sum())) for s in sources])
            super().__init__(sources, *a, **kw)

    monkeypatch.setattr(recipe, "TrainingSampler", Recording)
    args = ["method=onetwovla_vl", f"root={tmp_path}", f"task.dataset={hotpot_dataset}", *TINY]
    cfg = compose([*args, f"method.vl.data={vl}", "method.vl.limit=5"])
    assert cfg["sample"]["vl_ratio"] == 0.25
    res = train_from_recipe(cfg)
    assert res.step == 2
    train_sources = seen[0]
    assert len(train_sources) == 2 and train_sources[1] == ("vision_language", 5, 5)
    assert train_sources[0][2] == 0  # the robot dataset holds no vision-language episodes
    with pytest.raises(FileNotFoundError, match="method.vl.data .*missing"):
        train_from_recipe(compose([*args, f"method.vl.data={tmp_path / 'missing'}", f"root={tmp_path}/b"]))


def test_context_scene_goes_from_the_sampler_into_the_model_config():
    from types import SimpleNamespace

    import numpy as np

    from onetwovla.data.tokenizer import OneTwoTokenizer
    from onetwovla.train.recipe import _sample_config, model_config

    # the recipes leave the scene description out; sample.context_scene=true restores the paper's prefix
    assert _sample_config(compose([]), "reasoning", 0).context_scene is False
    scfg = _sample_config(compose(["sample.context_scene=false"]), "reasoning", 0)
    paper = _sample_config(compose(["sample.context_scene=true"]), "reasoning", 0)
    assert scfg.context_scene is False and paper.context_scene is True
    tok = OneTwoTokenizer.build(["Instruction: Dip the beef."], vocab_size=300)
    sampler = SimpleNamespace(
        sources=[SimpleNamespace(images=np.zeros((1, 2, 8, 8, 3), np.uint8))],
        has_images=True,
        max_objects=4,
        object_dim=16,
        proprio_dim=7,
        action_dim=7,
    )
    assert model_config("tiny", tok, sampler, scfg).context_scene is False
    assert model_config("tiny", tok, sampler, paper).context_scene
    with pytest.raises(ValueError, match="sample.context_scene"):
        model_config("tiny", tok, sampler, scfg, {"context_scene": True})
    # the plan likewise (kept by default)
    assert model_config("tiny", tok, sampler, scfg).context_plan is True
    no_plan = _sample_config(compose(["sample.context_plan=false"]), "reasoning", 0)
    assert no_plan.context_plan is False and model_config("tiny", tok, sampler, no_plan).context_plan is False
    with pytest.raises(ValueError, match="sample.context_plan"):
        model_config("tiny", tok, sampler, no_plan, {"context_plan": True})


def test_reproduction_reuses_only_runs_of_its_own_step_count(tmp_path):
    import json

    from onetwovla.cli.reproduce import _trained

    run = tmp_path / "hotpot" / "flat"
    assert not _trained(run, 12000)  # nothing trained yet (a killed run resumes from its checkpoint)
    run.mkdir(parents=True)
    (run / "train_summary.json").write_text(json.dumps({"step": 3000}))
    assert _trained(run, None)  # wall-time sizing: any length
    with pytest.raises(
        SystemExit, match=r"train_summary.json: a run of 3000 steps, but this study trains 12000"
    ):
        _trained(run, 12000)
    assert _trained(run, 3000)


def test_reproduction_reuses_only_runs_of_its_own_training_settings(tmp_path):
    import json

    from onetwovla.cli._jobs import compose_recipe, train_cmd
    from onetwovla.cli.reproduce import _trained
    from onetwovla.train.recipe import RECIPE_FILE, training_settings

    def settings(*overrides, budget=None):
        return training_settings(
            compose_recipe(train_cmd("hotpot", "onetwovla", tmp_path, "tiny", budget, overrides)[3:])
        )

    run = tmp_path / "hotpot" / "onetwovla"
    run.mkdir(parents=True)
    (run / "train_summary.json").write_text(json.dumps({"step": 12000}))
    assert _trained(run, 12000, settings())  # no recipe file (an older run): its steps decide
    saved = compose_recipe(
        train_cmd("hotpot", "onetwovla", tmp_path, "tiny", None, ["train.steps=12000"])[3:]
    )
    (run / RECIPE_FILE).write_text(json.dumps(saved))
    assert _trained(run, 12000, settings("train.steps=12000"))
    # how long and how it logs do not change the model; a time budget sizes the same run
    assert _trained(run, None, settings("train.val_every=50", "train.logger=csv", budget=600.0))
    assert _trained(run, 12000, settings("method.policy.replan_every=2"))  # inference only
    # a run saved before a sampling option existed is that option at its default
    del saved["sample"]["failure_frame_weight"]
    (run / RECIPE_FILE).write_text(json.dumps(saved))
    assert _trained(run, 12000, settings("train.steps=12000"))
    for other in (
        "+model.overrides.state_token=true",
        "train.batch_size=8",
        "sample.context_scene=true",
        "sample.failure_frame_weight=3",
    ):
        with pytest.raises(SystemExit, match="a run trained with other settings"):
            _trained(run, 12000, settings(other))
    with pytest.raises(SystemExit, match=r"model.overrides.state_token: None -> True"):
        _trained(run, 12000, settings("+model.overrides.state_token=true"))


def test_reproduction_reuses_only_evaluations_of_its_own_settings(tmp_path):
    import json

    from onetwovla.cli._jobs import compose_recipe, eval_overrides
    from onetwovla.cli.reproduce import _eval_settings, _evaluated

    def expected(overrides, videos=1):
        recipe = compose_recipe(eval_overrides("hotpot", "flat", tmp_path, 20, videos, overrides))
        return _eval_settings(recipe)

    run = tmp_path / "hotpot" / "flat"
    (run / "eval").mkdir(parents=True)
    (run / "train_summary.json").write_text(json.dumps({"step": 12000}))
    saved = compose_recipe(eval_overrides("hotpot", "flat", tmp_path, 20, 1))
    summaries = {"flat": {"Hotpot": {"episodes": 20}}}
    (run / "eval" / "report.json").write_text(json.dumps({"summaries": summaries, "config": saved}))
    assert _evaluated(run, 20, expected([]))
    assert _evaluated(run, 20, expected([], videos=0))  # videos do not change the outcome
    assert not _evaluated(run, 40, expected([]))
    assert not _evaluated(run, 20, expected(["+eval.torch_seed=1"]))  # another draw of the flow noise
    assert not _evaluated(run, 20, expected(["method.policy.replan_every=2"]))
    # a report without its config (older format) counts as other settings
    (run / "eval" / "report.json").write_text(json.dumps({"summaries": summaries}))
    assert not _evaluated(run, 20, expected([]))


def test_reference_blank_columns_are_named_after_the_object_rows():
    from types import SimpleNamespace

    import numpy as np

    from onetwovla.data.tokenizer import OneTwoTokenizer
    from onetwovla.envs.base import OBJECT_COLUMNS
    from onetwovla.train.recipe import _sample_config, model_config

    scfg = _sample_config(compose([]), "reasoning", 0)
    tok = OneTwoTokenizer.build(["Instruction: Dip the beef."], vocab_size=300)

    def sampler(object_dim):
        return SimpleNamespace(
            sources=[SimpleNamespace(images=np.zeros((1, 2, 8, 8, 3), np.uint8))],
            has_images=True,
            max_objects=4,
            object_dim=object_dim,
            proprio_dim=7,
            action_dim=7,
        )

    sim = sampler(len(OBJECT_COLUMNS))
    names = ["held", "grasp_dx", "grasp_dy", "grasp_dz"]
    cfg = model_config("tiny", tok, sim, scfg, {"reference_blank_columns": names})
    assert [OBJECT_COLUMNS[i] for i in cfg.reference_blank_columns] == names
    assert model_config(
        "tiny", tok, sim, scfg, {"reference_blank_columns": [3, 4]}
    ).reference_blank_columns == (3, 4)
    with pytest.raises(ValueError, match="no object-row column 'grip'"):
        model_config("tiny", tok, sim, scfg, {"reference_blank_columns": ["grip"]})
    with pytest.raises(ValueError, match="give indices instead"):
        model_config("tiny", tok, sampler(16), scfg, {"reference_blank_columns": names})
    # pixels only: nothing to blank
    assert (
        model_config(
            "tiny", tok, sampler(0), scfg, {"reference_blank_columns": names}
        ).reference_blank_columns
        == ()
    )
    # the near-field columns are named the same way (and go with the object rows)
    near = {"object_near_columns": names[1:], "object_near_scales": [0.01, 0.03]}
    cfg = model_config("tiny", tok, sim, scfg, near)
    assert [OBJECT_COLUMNS[i] for i in cfg.object_near_columns] == names[1:]
    assert cfg.object_near_scales == (0.01, 0.03)
    with pytest.raises(ValueError, match="object_near_columns: no object-row column 'grip'"):
        model_config("tiny", tok, sim, scfg, {**near, "object_near_columns": ["grip"]})
    bare = model_config("tiny", tok, sampler(0), scfg, near)
    assert (bare.object_near_columns, bare.object_near_scales) == ((), ())
