"""Stage 1 against the simulator's ground-truth reasoning intervals (``onetwovla.envs.annotate``).

The paper's VLM pipeline placed 81.5% of the Tomato-Egg intervals correctly (judged by people,
Sec. 3.2); the model-free annotator is held to the same bar on scripted-expert episodes, with and
without the injected slip of the oil bottle (recovery intervals through plan augmentation)."""

import gymnasium as gym
import numpy as np
import pytest

import onetwovla.envs  # noqa: F401  (registers the tasks)
from onetwovla.annotate.assemble import assemble
from onetwovla.annotate.captioners import ObjectRowCaptioner
from onetwovla.annotate.evaluate import IntervalScore, score_intervals
from onetwovla.annotate.intervals import EpisodeView, GripperPauseAnnotator
from onetwovla.annotate.plan import InteractionTurn, PlanSpec
from onetwovla.envs.annotate import annotate as simulator_annotation
from onetwovla.envs.rollout import run_expert


def _score(task, seeds, use_action=True, **kw):
    env = gym.make(f"onetwovla/{task}-v0", render_cameras=False, **kw)
    total = IntervalScore(0, 0, 0, ())
    for seed in seeds:
        demo = run_expert(env, seed=seed, noise=0.004)
        truth = simulator_annotation(demo)
        plan = PlanSpec(demo.instruction, tuple(env.unwrapped.plan))
        view = EpisodeView(
            seed,
            demo.arrays["proprio"],
            demo.arrays["action"] if use_action else None,
            objects=demo.arrays["objects"],
        )
        pred = assemble(view, plan, GripperPauseAnnotator().annotate(view, plan), ObjectRowCaptioner())
        total = total + score_intervals(pred, truth)
    env.close()
    return total


@pytest.mark.parametrize("slip", [0.0, 1.0])
def test_tomato_egg_intervals_placed_correctly(slip):
    s = _score("TomatoEgg", range(4), slip_prob=slip)
    assert s.truths == 4 * (5 + int(slip))  # K + 1 = 5 intervals (+1 at the slip)
    assert s.accuracy >= 0.815, s
    assert np.mean(s.start_errors) <= 2.0


def test_hotpot_recovery_from_proprio_alone():
    s = _score("Hotpot", range(3), use_action=False, misalign_prob=0.0)
    assert s.accuracy >= 0.6, s


def test_failure_interval_content_is_a_retry():
    env = gym.make("onetwovla/TomatoEgg-v0", render_cameras=False, slip_prob=1.0)
    demo = run_expert(env, seed=0)
    plan = PlanSpec(demo.instruction, tuple(env.unwrapped.plan))
    view = EpisodeView(0, demo.arrays["proprio"], demo.arrays["action"], objects=demo.arrays["objects"])
    ann = assemble(view, plan, GripperPauseAnnotator().annotate(view, plan), ObjectRowCaptioner())
    r = [iv for iv in ann.reasoning_intervals]
    fail = r[1].updated
    assert fail.next_step == plan.retry(plan.plan[0]) and fail.history == ()
    assert plan.failure_note in fail.scene and fail.plan == plan.plan
    assert r[2].updated.history == plan.plan[:1] and r[2].updated.next_step == plan.plan[1]
    assert r[-1].updated.history == plan.plan
    assert [iv.event for iv in r[:3]] == ["start", "failure", "subtask"]
    assert ann.after_failure() == (ann.intervals[ann.intervals.index(r[1]) + 1],)
    # acting intervals carry the latest reasoning and the outdated one
    acting = [iv for iv in ann.intervals if not iv.is_reasoning]
    assert acting[1].reasoning == r[1].updated and acting[1].outdated == r[0].updated


def test_interaction_turn_from_the_plan():
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, interaction=True)
    demo = run_expert(env, seed=0)
    truth = simulator_annotation(demo)
    q = next(iv.question for iv in truth.reasoning_intervals if iv.question is not None)
    first = truth.intervals[0].updated.plan
    u = env.unwrapped
    plan = PlanSpec(demo.instruction, first, (InteractionTurn(1, q.question, q.answer, tuple(u.plan[1:])),))
    view = EpisodeView(0, demo.arrays["proprio"], demo.arrays["action"], objects=demo.arrays["objects"])
    ann = assemble(view, plan, GripperPauseAnnotator().annotate(view, plan), ObjectRowCaptioner())
    s = score_intervals(ann, truth)
    assert s.correct == s.truths == 5
    asked = next(iv for iv in ann.reasoning_intervals if iv.question is not None)
    assert asked.updated.robot_question == q.question and asked.question.answer == q.answer
    assert asked.question.after_answer.plan == tuple(u.plan)
    later = [iv for iv in ann.intervals if iv.start >= asked.end]
    assert all(iv.interaction[-1] == f"Human: {q.answer}" for iv in later)
