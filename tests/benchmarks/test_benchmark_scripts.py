"""Benchmark utilities: spread statistics, the LeRobot pi0 matched build, text trimming, and (with
``ONETWOVLA_BENCH_SMOKE=1``) every benchmark script's ``--tiny`` mode end to end."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCH))

from bench_common import key_values, paired_ratio, quartiles, time_rounds  # noqa: E402


def test_quartiles_and_paired_ratio():
    assert quartiles([1.0, 2.0, 3.0, 4.0, 5.0]) == (2.0, 3.0, 4.0)
    assert quartiles([3.0, 1.0]) == (1.0, 2.0, 3.0)  # fewer than 4 values: min / median / max
    lo, med, hi = paired_ratio([1.0, 2.0, 3.0, 8.0], [2.0, 2.0, 2.0, 2.0])
    assert med == pytest.approx(1.25) and lo <= med <= hi
    with pytest.raises(ValueError):
        paired_ratio([1.0], [1.0, 2.0])


def test_time_rounds_pairs_rounds():
    calls: list[str] = []
    out = time_rounds({"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}, repeats=3, warmup=1)
    assert [len(v) for v in out.values()] == [3, 3]
    assert calls == ["a", "b", "a", "b", "b", "a", "a", "b"]  # warm-up, then alternating order


@pytest.fixture(scope="module")
def matched():
    pytest.importorskip("lerobot")
    from vs_lerobot_pi0 import build_lerobot_pi0, build_tokenizer, matched_config

    torch.manual_seed(0)
    tok = build_tokenizer()
    cfg = matched_config(tok, vision_depth=1, horizon=8, steps=2)
    return tok, cfg, build_lerobot_pi0(cfg)


def test_lerobot_matched_build_has_our_shapes(matched):
    from vs_lerobot_pi0 import check_lerobot_consistency, make_inputs

    tok, cfg, policy = matched
    pw = policy.model.paligemma_with_expert
    lm = pw.paligemma.model.language_model
    assert lm.config.hidden_size == cfg.backbone.width and lm.config.num_hidden_layers == cfg.backbone.depth
    assert lm.config.num_attention_heads == cfg.backbone.num_heads == 4  # not LeRobot's hardcoded 8
    assert pw.gemma_expert.model.config.hidden_size == cfg.expert.width
    assert lm.embed_tokens.num_embeddings == cfg.vocab_size
    _, batch = make_inputs(cfg, tok, 2, 48, mixed=False, seed=0)
    assert check_lerobot_consistency(policy, batch) < 1e-5
    assert tuple(policy.predict_action_chunk(batch).shape) == (2, cfg.action_horizon, cfg.action_dim)
    policy.train()
    loss, _ = policy.forward(batch)
    loss.backward()
    assert torch.isfinite(loss)


def test_trim_text_keeps_real_tokens(matched):
    from vs_lerobot_pi0 import make_inputs, trim_text

    from onetwovla.data import keys

    tok, cfg, _ = matched
    td, _ = make_inputs(cfg, tok, 4, 48, mixed=True, seed=0)
    t = trim_text(td)
    for tok_key, mask_key in ((keys.PREFIX_TOKENS, keys.PREFIX_MASK), (keys.SUFFIX_TOKENS, keys.SUFFIX_MASK)):
        width = int(td[mask_key].sum(1).max())
        assert t[tok_key].shape[1] == width < td[tok_key].shape[1]
        assert torch.equal(t[tok_key], td[tok_key][:, :width])
    assert t[keys.REASONING_MASK].shape == t[keys.SUFFIX_MASK].shape


SCRIPTS = [
    "vs_lerobot_pi0",
    "latency_table",
    "scaling",
    "episode_level",
    "pipeline_throughput",
]


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("ONETWOVLA_BENCH_SMOKE"), reason="set ONETWOVLA_BENCH_SMOKE=1")
@pytest.mark.parametrize("script", SCRIPTS)
def test_script_tiny_mode_runs(script, tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, str(BENCH / f"{script}.py"), "--tiny", "--out-dir", str(tmp_path)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    md = tmp_path / f"{script}.md"
    assert md.is_file() and "machine:" in md.read_text() and "command:" in md.read_text()


def test_reasoning_oracle_swaps_location_words_as_whole_words():
    from reasoning_oracle import swap_locations

    text = "The beef is on the top-left plate. The cabbage is on the bottom-right plate. The pot is right."
    assert swap_locations(text) == (
        "The beef is on the bottom-right plate. The cabbage is on the top-left plate. The pot is left."
    )
    assert swap_locations(swap_locations(text)) == text
    assert swap_locations("A bright lamp.") == "A bright lamp."  # "right" inside a word stays


def test_decision_frames_files_frames_by_interval_kind():
    from decision_frames import frames_around

    from onetwovla.data.annotation import EpisodeAnnotation, Interval
    from onetwovla.data.reasoning import ReasoningContent as R

    first, grasp = R(next_step="Grasp the beef."), R(scene="Beef. But I fail to grasp the beef.")
    done = R(scene="The beef is in the strainer.", next_step="Lift the strainer.")
    ann = EpisodeAnnotation(
        episode=0,
        num_frames=22,
        instruction="Dip the beef.",
        intervals=(
            Interval("reasoning", 0, 3, updated=first),
            Interval("acting", 3, 10, reasoning=first, reference=(0, 3)),
            Interval("reasoning", 10, 13, reasoning=first, updated=grasp, reference=(0, 3)),
            Interval("acting", 13, 20, reasoning=grasp, reference=(10, 13)),
            Interval("reasoning", 20, 22, reasoning=grasp, updated=done, reference=(10, 13)),
        ),
    )
    rows = frames_around([ann], [(100, 122)], before=4)  # the episode's frames are rows 100..121
    assert rows == {
        ("failure", "inside"): [110, 111, 112],
        ("failure", "before"): [106, 107, 108, 109],
        ("subtask", "inside"): [120, 121],
        ("subtask", "before"): [116, 117, 118, 119],
    }  # the first (forced) reasoning is left out


def test_hotpot_failures_files_each_failed_episode_under_one_stage():
    from hotpot_failures import STAGES, classify, drops

    beef, both = frozenset({"beef"}), frozenset({"beef", "cabbage"})
    # (step, in strainer, held, lifted, failures, failed ingredient)
    start = [(1, frozenset(), None, False, 0, None), (20, frozenset(), "beef", False, 0, None)]
    to_lift = [*start, (40, beef, None, False, 0, None), (90, both, None, False, 0, None)]
    held = [*to_lift, (120, both, "strainer", False, 0, None)]
    assert classify([*held, (126, both, "strainer", True, 0, None)], True, True) == (None, 0, 0)
    assert classify(held, False, True)[0] == STAGES[1]  # declared done holding an unlifted strainer
    assert classify(held, False, False)[0] == STAGES[2]
    assert classify([*held, (122, both, "strainer", True, 0, None)], False, True)[0] == STAGES[3]
    assert classify([*to_lift, (118, both, None, False, 1, None)], False, False)[0] == STAGES[4]
    # a missed ingredient: recovered when it goes in afterwards, else the episode's stage
    missed = [(1, frozenset(), None, False, 0, None), (18, frozenset(), None, False, 1, "beef")]
    assert classify(missed, False, False) == (STAGES[5], 1, 0)
    regrasped = [*missed, (60, frozenset(), "beef", False, 1, None), (80, beef, None, False, 1, None)]
    assert classify(regrasped, False, False) == (STAGES[6], 1, 1)
    assert classify([*regrasped, (200, beef, None, False, 2, "cabbage")], False, False) == (STAGES[5], 2, 1)
    # the cabbage let go of on the way and never put in: that stage first, whatever came after
    dropped = [*start, (40, beef, None, False, 0, None), (70, beef, "cabbage", False, 0, None)]
    dropped += [(77, beef, None, False, 0, None), (120, beef, "strainer", False, 0, None)]
    assert drops(dropped) == [("cabbage", 4)] and drops(held) == []  # into the strainer: no drop
    assert classify(dropped, False, True)[0] == STAGES[0]
    # taken up again and put in: a drop, but the episode fails at a later stage
    again = [*dropped[:5], (90, beef, "cabbage", False, 0, None), (110, both, None, False, 0, None)]
    assert drops(again) == [("cabbage", 4)]
    assert classify([*again, (130, both, "strainer", False, 0, None)], False, False)[0] == STAGES[2]


def test_key_values_casts_numbers_and_names_a_bad_option():
    assert key_values(["food_miss_prob=1.0", "max_episode_steps=300", "mode=hard"]) == {
        "food_miss_prob": 1.0,
        "max_episode_steps": 300,
        "mode": "hard",
    }
    with pytest.raises(ValueError, match="food_miss_prob"):
        key_values(["food_miss_prob"])
    assert key_values(["oil_place=[-0.15,0.08]"]) == {"oil_place": [-0.15, 0.08]}
    assert key_values(["gripper_split=null"], "--policy") == {"gripper_split": None}
    with pytest.raises(ValueError, match="--policy 'gripper_split'"):
        key_values(["gripper_split"], "--policy")
    with pytest.raises(ValueError, match="oil_place.*JSON"):
        key_values(["oil_place=[-0.15,"])


def test_method_blocks_are_read_as_the_recipes_compose_them():
    from bench_common import method_backend, method_policy

    own = method_policy("onetwovla")
    assert own["gripper_split"] == 0.04 and own["replan_every"] == 4
    assert method_policy("onetwovla_vl") == own  # inherited through the method file's defaults
    assert method_backend("onetwovla_vl") == method_backend("onetwovla") != {}
    with pytest.raises(FileNotFoundError, match="no method recipe 'nope'"):
        method_policy("nope")


def test_reference_sensitivity_moves_only_the_chosen_visible_rows():
    from reference_sensitivity import _shifted, next_grasped

    rows = torch.zeros(1, 3, 6)
    rows[0, :2, 1] = 1.0  # rows 0 and 1 visible, row 2 hidden (all zero)
    rows[0, :2, 2] = torch.tensor([0.1, 0.2])
    out = _shifted(rows, 0.5, (2, 4))
    assert out[0, :2, 2].tolist() == pytest.approx([0.6, 0.7]) and out[0, :2, 4].tolist() == [0.5, 0.5]
    assert out[0, 2].abs().sum() == 0  # a hidden row stays empty
    only = _shifted(rows, 0.5, (2,), torch.tensor([[False, True, True]]))
    assert only[0, :, 2].tolist() == pytest.approx([0.1, 0.7, 0.0])
    assert rows[0, 0, 2].item() == pytest.approx(0.1)  # the input is left as it was

    class Src:  # two episodes: rows held at frames 2 (row 1) and 4 (row 0); nothing in the second
        objects = np.zeros((8, 2, 3))
        bounds = np.array([[0, 6], [6, 8]])

    Src.objects[2, 1, 2] = 1.0
    Src.objects[4, 0, 2] = 1.0
    assert next_grasped(Src, 2).tolist() == [1, 1, 1, 0, 0, -1, -1, -1]


def test_labelled_runs_splits_at_the_first_equals_and_names_a_bad_argument():
    import argparse

    from bench_common import labelled_runs

    p = argparse.ArgumentParser()
    assert labelled_runs(p, ["A=runs/a", "B=x=y"]) == [("A", "runs/a"), ("B", "x=y")]
    with pytest.raises(SystemExit):
        labelled_runs(p, ["runs/a"])


def test_teacher_forced_horizontal_reach_is_the_share_of_the_experts_move():
    from teacher_forced import horizontal_reach

    expert = np.array([0.03, 0.04, -0.02])  # 5 cm across
    assert horizontal_reach(np.array([0.03, 0.04, 0.0]), expert) == pytest.approx(1.0)
    assert horizontal_reach(np.array([0.0, 0.01, -0.02]), expert) == pytest.approx(0.2)
    assert horizontal_reach(np.zeros(3), expert) == 0.0
    # the expert stays within 1 cm horizontally (a descent): no ratio
    assert np.isnan(horizontal_reach(np.array([0.02, 0.0, 0.0]), np.array([0.005, 0.005, -0.03])))


def test_first_move_records_the_offset_and_the_move_at_its_frame_and_ends_there():
    import gymnasium as gym
    from first_move import FirstMove

    import onetwovla.envs  # noqa: F401
    from onetwovla.envs.experts import make_expert

    env = FirstMove(gym.make("onetwovla/TomatoEgg-v0", render_cameras=False), "oil", 12)
    obs, _ = env.reset(seed=4)
    u = env.unwrapped
    start, target = u.ee_pos[:2].copy(), u.objects["oil"].grasp_point()[:2].copy()
    expert = make_expert(env, seed=4)
    truncated, steps = False, 0
    while not truncated:
        obs, _, _, truncated, _ = env.step(expert.act(obs))
        steps += 1
    assert steps == 12 and u.frame == 12
    offset, moved = env.record
    np.testing.assert_allclose(offset, target - start)
    np.testing.assert_allclose(moved, u.ee_pos[:2] - start)
    # the expert goes where the bottle is: within its grasp noise of the grasp point by step 12
    assert np.linalg.norm(offset - moved) < 0.015 < np.linalg.norm(offset)
    bad = FirstMove(gym.make("onetwovla/TomatoEgg-v0", render_cameras=False), "teapot", 12)
    with pytest.raises(ValueError, match="TomatoEgg: no object 'teapot'"):
        bad.reset(seed=0)
