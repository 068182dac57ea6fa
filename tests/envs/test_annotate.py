"""Automatic annotation from simulator events validates and follows the events."""

import gymnasium as gym
import pytest

import onetwovla.envs  # noqa: F401
from onetwovla.data.annotation import EpisodeAnnotation
from onetwovla.data.reasoning import ReasoningContent
from onetwovla.envs.annotate import annotate
from onetwovla.envs.experts import PAUSE
from onetwovla.envs.rollout import run_expert
from onetwovla.envs.tasks.hotpot import NAMES

CASES = [
    ("Hotpot", {}),
    ("Hotpot", {"misalign_prob": 1.0}),
    ("Hotpot", {"food_miss_prob": 1.0}),
    ("Hotpot", {"interaction": True}),
    ("Cocktail", {"ask": True}),
    ("Cocktail", {"interruption": True}),
    ("Cocktail", {"miss_prob": 1.0}),
    ("TomatoEgg", {"slip_prob": 1.0}),
    ("TomatoEgg", {"slip_prob": 1.0, "miss_prob": 1.0}),
    ("GroundingSingle", {}),
    ("GroundingOpenWorld", {"splits": ("seen_robot", "seen_vl_only", "unseen")}),
]


def _demo(task, kw, seed=7):
    env = gym.make(f"onetwovla/{task}-v0", render_cameras=False, **kw)
    return run_expert(env, seed=seed)


@pytest.mark.parametrize("task, kw", CASES)
def test_every_episode_annotation_validates_and_round_trips(task, kw):
    d = _demo(task, kw)
    a = annotate(d, episode=3)
    assert a.num_frames == d.num_frames and a.episode == 3 and a.instruction == d.instruction
    assert EpisodeAnnotation.from_json(a.to_json()) == a
    assert a.intervals[0].is_reasoning and a.intervals[0].start == 0
    for iv in a.reasoning_intervals:
        assert 1 <= len(iv) and (iv.question is not None or len(iv) <= PAUSE)
        text = iv.updated.render() if iv.updated is not None else iv.grounding[0].updated.render()
        required = () if task.startswith("Grounding") else ("scene", "plan", "history", "next_step")
        assert ReasoningContent.parse(text, required=required).ok, text


def test_reasoning_after_each_subtask_and_at_the_failure():
    d = _demo("Hotpot", {"misalign_prob": 1.0})
    a = annotate(d)
    starts = {iv.start for iv in a.reasoning_intervals}
    done = [e["frame"] for e in d.events if e["type"] == "subtask_done"]
    fail = [e["frame"] for e in d.events if e["type"] == "failure"]
    assert set(done) | set(fail) | {0} == starts
    failure_iv = next(iv for iv in a.reasoning_intervals if iv.start == fail[0])
    assert "misalignment" in failure_iv.updated.scene
    assert failure_iv.updated.next_step.startswith("Retract, reposition")
    events = {iv.start: iv.event for iv in a.reasoning_intervals}
    assert events == {0: "start", **{f: "subtask" for f in done}, **{f: "failure" for f in fail}}
    # the retry runs from the failure's reasoning to the strainer's next reasoning point
    (retry,) = a.after_failure()
    assert retry.start == failure_iv.end and retry.end == min(f for f in starts if f > fail[0])
    first = a.intervals[0].updated
    assert first.history == () and first.next_step == "Put the beef into the hotpot strainer."
    assert "plate" in first.scene and "pot" in first.scene
    for iv in a.reasoning_intervals[:-1]:  # the robot holds still while it reasons
        assert all(abs(x) < 1e-9 for x in d.arrays["action"][iv.start : iv.end, :6].ravel())


def test_a_missed_food_grasp_gets_a_recovery_reasoning_naming_the_food():
    d = _demo("Hotpot", {"food_miss_prob": 1.0})
    a = annotate(d)
    fails = [e for e in d.events if e["type"] == "failure"]
    assert fails and {e["what"] for e in fails} == {"food_grasp_missed"}
    for f in fails:
        iv = next(iv for iv in a.reasoning_intervals if iv.start == f["frame"])
        name = iv.updated.next_step.removeprefix("Retract, reposition to align with the ").removesuffix(
            ", and try grasping again."
        )
        assert name == NAMES[f["food"]] and f"But I fail to grasp the {name}." in iv.updated.scene


def test_question_interval_carries_question_and_answer():
    d = _demo("Hotpot", {"interaction": True})
    a = annotate(d)
    q = [iv for iv in a.intervals if iv.question is not None]
    assert len(q) == 1
    iv = q[0]
    assert iv.event == "question"
    assert iv.interaction == ("Human: Could you also dip another vegetable for me?",)
    assert iv.question.question.startswith("Sure! Would you like")
    assert iv.question.answer.startswith("I want some ")
    veg = iv.question.answer[len("I want some ") : -1]
    assert any(veg in step for step in iv.question.after_answer.plan)
    later = a.intervals[a.intervals.index(iv) + 1]
    assert later.reasoning == iv.question.after_answer
    assert later.interaction[-2].startswith("Robot: Sure!") and later.interaction[-1].startswith(
        "Human: I want"
    )


def test_intervention_interval_updates_the_plan():
    d = _demo("Cocktail", {"interruption": True})
    a = annotate(d)
    iv = next(iv for iv in a.intervals if iv.intervention is not None)
    assert iv.event == "intervention"
    assert iv.intervention.utterance == "I don't want orange vodka, I want lemon-flavored one."
    assert (
        iv.updated.next_step == "Put down the orange-flavored vodka, and retrieve the lemon-flavored vodka."
    )
    assert "lemon-flavored vodka is" in iv.updated.scene
    assert a.intervals[-1].interaction == ("Human: " + iv.intervention.utterance,)


def test_grounding_alternatives_cover_the_reference_types():
    d = _demo("GroundingSingle", {})
    a = annotate(d)
    first = a.intervals[0]
    assert len(first.grounding) >= 6
    assert any(g.instruction == a.instruction for g in first.grounding)
    assert first.updated.free_text.startswith("I need to pick up the ")
    assert a.intervals[1].grounding and a.intervals[1].grounding[0].updated is None
