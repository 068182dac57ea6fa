"""One test per supervision case (paper appendix "Robot Data Intervals") and a frequency test."""

import collections
import math

import numpy as np
import pytest

from onetwovla.data import keys
from onetwovla.data.reasoning import ReasoningContent
from onetwovla.data.supervision import Case, SupervisionConfig, linear_prob, sample_spec
from onetwovla.data.synthetic import grounding_annotation, long_horizon_annotation, vision_language_annotation

# intervals of long_horizon_annotation(0, 80): R[0,5) A[5,20) R[20,25) A[25,40) R[40,45) A[45,60) R[60,80)
LH = long_horizon_annotation(0, 80)
QA = long_horizon_annotation(1, 80, interaction="question")
IV = long_horizon_annotation(2, 80, interaction="intervention")
GR = grounding_annotation(3, 30)  # R[0,6) A[6,30)
VL = vision_language_annotation(4, 2)


def draw(ann, frame, n=400, seed=0, **cfg):
    rng = np.random.default_rng(seed)
    c = SupervisionConfig(**cfg)
    return [sample_spec(ann, frame, rng, c) for _ in range(n)]


def by_case(specs):
    out = collections.defaultdict(list)
    for s in specs:
        out[s.case].append(s)
    return out


def test_first_reason_and_fresh():
    got = by_case(draw(LH, 2))
    assert set(got) == {Case.FIRST_REASON, Case.ACT_FRESH}
    s = got[Case.FIRST_REASON][0]
    assert s.context is None and s.decision == keys.BOR and s.reasoning_target == LH.intervals[0].updated
    assert not s.supervise_actions and s.reference == (2, 3) and s.reference_frame == 2
    assert s.prefix_text() == "Instruction: " + LH.instruction
    f = got[Case.ACT_FRESH][0]
    assert f.context == LH.intervals[0].updated and f.decision == keys.BOA and f.supervise_actions
    assert f.reference == (0, 3) and 0 <= f.reference_frame <= 2 and not f.action_frozen


def test_prefix_can_leave_the_scene_description_out():
    f = by_case(draw(LH, 2))[Case.ACT_FRESH][0]
    full, short = f.prefix_text(), f.prefix_text(keep_scene=False)
    assert "Scene description:" in full and "Scene description:" not in short
    assert short == "Instruction: " + LH.instruction + "\n" + f.context.with_(scene=None).render()
    first = by_case(draw(LH, 2))[Case.FIRST_REASON][0]  # nothing reasoned yet: unchanged
    assert first.prefix_text(keep_scene=False) == first.prefix_text()


def test_prefix_can_leave_the_plan_out():
    f = by_case(draw(LH, 2))[Case.ACT_FRESH][0]
    assert f.context.plan and f.context.next_step
    short = f.prefix_text(keep_scene=False, keep_plan=False)
    assert short == "Instruction: " + LH.instruction + "\n" + f.context.with_(scene=None, plan=()).render()
    assert "Plan:" not in short and "Scene description:" not in short
    assert f.context.next_step in short
    plan_only_out = f.prefix_text(keep_plan=False)
    assert "Plan:" not in plan_only_out and "Scene description:" in plan_only_out


def test_context_keeps_a_plan_that_is_the_only_command():
    from onetwovla.data.prompt import context_text

    plan_only = ReasoningContent(scene="A cup.", plan=("Pick up the cup.",))
    assert context_text(plan_only, keep_scene=False, keep_plan=False) == plan_only.with_(scene=None)
    full = ReasoningContent(scene="A cup.", plan=("Pick up the cup.",), next_step="Pick up the cup.")
    as_text = context_text(full.render(), keep_scene=True, keep_plan=False)
    assert as_text == full.with_(plan=())
    assert context_text("Pick up the cup.", keep_scene=False, keep_plan=False) == "Pick up the cup."


def test_reason_on_stale_and_act_on_stale():
    got = by_case(draw(LH, 21))
    assert set(got) == {Case.REASON, Case.ACT_STALE, Case.ACT_FRESH}
    r = got[Case.REASON][0]
    iv = LH.intervals[2]
    assert r.context == iv.reasoning and r.reasoning_target == iv.updated and r.decision == keys.BOR
    assert r.reference == (0, 5) and not r.supervise_actions
    a = got[Case.ACT_STALE][0]
    assert (
        a.context == iv.reasoning
        and a.decision == keys.IGNORE
        and a.supervise_actions
        and a.reasoning_target is None
    )
    assert a.reference == (0, 5)
    fresh = got[Case.ACT_FRESH][0]
    assert fresh.context == iv.updated and fresh.reference == (20, 22)


def test_final_interval_freezes_actions():
    got = by_case(draw(LH, 70))
    assert Case.ACT_FINAL in got and Case.ACT_FRESH not in got
    s = got[Case.ACT_FINAL][0]
    assert s.action_frozen and s.decision == keys.BOA and s.supervise_actions
    assert not any(x.action_frozen for x in draw(LH, 70, freeze_final=False))


def test_acting_and_outdated_bor():
    assert {s.case for s in draw(LH, 10)} == {Case.ACT}  # no outdated R after the first interval
    got = by_case(draw(LH, 26))
    assert set(got) == {Case.ACT, Case.OUTDATED_BOR}
    o = got[Case.OUTDATED_BOR][0]
    iv = LH.intervals[3]
    assert o.context == iv.outdated and o.decision == keys.BOR and o.reasoning_target is None
    assert not o.supervise_actions and o.reference == iv.outdated_reference
    a = got[Case.ACT][0]
    assert a.context == iv.reasoning and a.reference == iv.reference and a.decision == keys.BOA
    assert {s.case for s in draw(LH, 26, use_outdated=False)} == {Case.ACT}


def test_confirm_restates_the_reasoning_in_force():
    assert Case.CONFIRM not in {s.case for s in draw(LH, 30, use_outdated=False)}  # off by default
    got = by_case(draw(LH, 30, use_outdated=False, confirm_reasoning=0.25))
    assert set(got) == {Case.ACT, Case.CONFIRM}
    assert 0.18 < len(got[Case.CONFIRM]) / 400 < 0.32
    iv = LH.intervals[3]
    c = got[Case.CONFIRM][0]
    assert c.context == iv.reasoning and c.reasoning_target == iv.reasoning
    assert c.target_text() == iv.reasoning.render()
    assert c.decision == keys.IGNORE and c.decision_token == keys.BOR and not c.supervise_actions
    assert c.reference == iv.reference
    # reasoning intervals keep their own rules
    assert Case.CONFIRM not in {s.case for s in draw(LH, 21, confirm_reasoning=1.0)}
    assert {s.case for s in draw(LH, 30, use_outdated=False, confirm_reasoning=1.0)} == {Case.CONFIRM}


def test_question_cases():
    iv = QA.intervals[2]
    got = by_case(draw(QA, 22))
    assert set(got) == {Case.QUESTION_ASK, Case.QUESTION_WAIT, Case.QUESTION_REASON, Case.QUESTION_ACT}
    ask, wait, rea, act = (
        got[c][0] for c in (Case.QUESTION_ASK, Case.QUESTION_WAIT, Case.QUESTION_REASON, Case.QUESTION_ACT)
    )
    assert ask.context == iv.reasoning and ask.reasoning_target.robot_question == iv.question.question
    assert ask.decision == keys.BOR and ask.reference == (22, 23)
    assert wait.context == iv.updated and wait.action_frozen and wait.decision == keys.BOA
    # before asking, the dialogue holds the human's request only; while waiting, the robot's question
    # too (the policy appends it as it speaks), and not yet the answer
    assert ask.interaction == iv.interaction
    assert wait.interaction == (*iv.interaction, "Robot: " + iv.question.question)
    assert "Human: The green one." not in wait.prefix_text()
    assert rea.reasoning_target == iv.question.after_answer and rea.decision == keys.BOR
    assert rea.interaction[-2:] == ("Robot: " + iv.question.question, "Human: " + iv.question.answer)
    assert "Human: The green one." in rea.prefix_text()
    assert act.context == iv.question.after_answer and act.supervise_actions and act.reference == (20, 23)
    # later intervals carry the dialogue in their prefix
    later = draw(QA, 30, n=5)[0]
    assert "Human: The green one." in later.prefix_text()


def test_intervention_cases():
    iv = IV.intervals[2]
    got = by_case(draw(IV, 22))
    assert set(got) == {Case.INTERVENTION_BEFORE, Case.INTERVENTION_REASON, Case.INTERVENTION_ACT}
    b, r, a = (got[c][0] for c in (Case.INTERVENTION_BEFORE, Case.INTERVENTION_REASON, Case.INTERVENTION_ACT))
    assert (
        b.context == iv.reasoning
        and b.decision == keys.BOA
        and b.supervise_actions
        and b.reference == iv.reference
    )
    assert (
        r.decision == keys.BOR
        and r.reasoning_target == iv.updated
        and r.interaction[-1].startswith("Human: ")
    )
    assert a.context == iv.updated and a.reference == (20, 23) and a.interaction == r.interaction


def test_grounding_cases():
    got = by_case(draw(GR, 3))
    assert set(got) == {Case.GROUNDING_ACT}
    alts = {s.alternative for s in got[Case.GROUNDING_ACT]}
    assert alts == {0, 1, 2}
    s = got[Case.GROUNDING_ACT][0]
    g = GR.intervals[0].grounding[s.alternative]
    assert s.instruction == g.instruction and s.context == g.updated and s.reference == (0, 4)
    got = by_case(draw(GR, 3, grounding_pred_reasoning=1.0))
    s = got[Case.GROUNDING_REASON][0]
    assert s.decision == keys.BOR and s.reasoning_target == GR.intervals[0].grounding[s.alternative].updated
    f = draw(GR, 12, n=5)[0]
    assert f.case == Case.GROUNDING_FOLLOW and f.context == GR.intervals[1].grounding[f.alternative].reasoning
    assert f.reference == (0, 6)


def test_vision_language():
    for s in draw(VL, 1, n=20):
        assert s.case == Case.VISION_LANGUAGE and s.decision == keys.BOR and s.reasoning_target is not None
        assert not s.supervise_actions and not s.has_state and not s.drop_state_history


def test_state_history_drop_and_floor():
    specs = draw(LH, 30, n=200)
    dropped = [s for s in specs if s.drop_state_history]
    kept = [s for s in specs if not s.drop_state_history]
    assert dropped and kept
    assert all(s.state_floor == 30 for s in dropped)
    assert all(s.state_floor == min(s.reference_frame, 30) for s in kept)
    assert any(s.state_floor > 0 for s in kept)
    assert not any(s.drop_state_history for s in draw(LH, 30, drop_state_history=0.0))
    # the authors' rule: the full history unless dropped
    full = [s for s in draw(LH, 30, n=200, history_floor_at_reference=False) if not s.drop_state_history]
    assert full and all(s.state_floor == 0 for s in full)


def test_baseline_modes():
    for s in draw(LH, 21, n=50, prefix_mode="instruction"):
        assert s.case == Case.FLAT and s.decision == keys.IGNORE and s.supervise_actions and s.context is None
        assert not s.action_frozen and not s.drop_state_history and s.state_floor == 0
    assert draw(LH, 70, n=1, prefix_mode="instruction")[0].prefix_text() == "Instruction: " + LH.instruction
    s = draw(LH, 21, n=1, prefix_mode="next_step")[0]
    assert s.case == Case.NEXT_STEP and s.decision == keys.IGNORE and s.supervise_actions
    assert (
        s.prefix_text()
        == f"Instruction: {LH.instruction}\nNow I need to: {LH.intervals[2].updated.next_step}"
    )
    early, late = draw(QA, 20, n=1, prefix_mode="next_step")[0], draw(QA, 24, n=1, prefix_mode="next_step")[0]
    assert "Human:" not in early.prefix_text() and "Human: The green one." in late.prefix_text()
    assert early.text_key != late.text_key
    g = draw(GR, 12, n=30, prefix_mode="instruction")
    assert {x.instruction for x in g} == {a.instruction for a in GR.intervals[1].grounding}


def test_reasoning_dropout_draws_flat_samples_from_robot_data_only():
    n = 400
    for frame in (2, 10, 22, 70):  # first reasoning, acting, later reasoning, final interval
        specs = draw(LH, frame, n=n, reasoning_dropout=0.25)
        flat = [s for s in specs if s.case == Case.FLAT]
        _check_freq(len(flat), n, 0.25, f"frame {frame}")
        for s in flat:  # exactly what the flat baseline is taught at this frame
            assert s.context is None and s.decision == keys.IGNORE and s.supervise_actions
            assert s.prefix_text() == "Instruction: " + LH.instruction and s.reference_frame == frame
    assert all(s.case == Case.FLAT for s in draw(LH, 30, n=50, reasoning_dropout=1.0))
    assert not any(s.case == Case.FLAT for s in draw(LH, 30, n=200))  # off by default
    assert all(s.case == Case.VISION_LANGUAGE for s in draw(VL, 1, n=20, reasoning_dropout=1.0))
    with pytest.raises(ValueError, match="reasoning_dropout"):
        SupervisionConfig(reasoning_dropout=1.5)


def test_text_key_determines_text():
    seen = {}
    for ann in (LH, QA, IV, GR, VL):
        for frame in range(0, ann.num_frames, 3):
            for mode in ("reasoning", "instruction", "next_step"):
                for s in draw(ann, frame, n=20, prefix_mode=mode):
                    texts = (s.prefix_text(), s.target_text(), s.decision)
                    assert seen.setdefault(s.text_key, texts) == texts


def test_config_validation():
    with pytest.raises(ValueError, match="prefix_mode"):
        SupervisionConfig(prefix_mode="flat")
    with pytest.raises(ValueError, match="stale_start"):
        SupervisionConfig(stale_start=1.5)
    with pytest.raises(ValueError, match="question_probs"):
        SupervisionConfig(question_probs=(0.5, 0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="outside"):
        linear_prob(0, 10, 10, 0.8, 0.4)


def _check_freq(count, n, p, name):
    sigma = math.sqrt(n * p * (1 - p)) or 1.0
    assert abs(count - n * p) <= 4.5 * sigma, f"{name}: {count}/{n} vs p={p:.3f}"


def test_case_frequencies_match_configured_probabilities():
    n = 3000
    # reasoning interval [20, 25) at frame 22: p_stale = 0.8 - 0.4 * 2/5 = 0.64
    p = linear_prob(20, 25, 22, 0.8, 0.4)
    c = collections.Counter(s.case for s in draw(LH, 22, n=n, seed=1))
    _check_freq(c[Case.REASON], n, p * 0.7, "REASON")
    _check_freq(c[Case.ACT_STALE], n, p * 0.3, "ACT_STALE")
    _check_freq(c[Case.ACT_FRESH], n, 1 - p, "ACT_FRESH")
    # first interval [0, 5) at frame 1
    p = linear_prob(0, 5, 1, 0.8, 0.4)
    c = collections.Counter(s.case for s in draw(LH, 1, n=n, seed=2))
    _check_freq(c[Case.FIRST_REASON], n, p, "FIRST_REASON")
    # acting interval [25, 40) with outdated content at frame 28: 0.4 -> 0
    p = linear_prob(25, 40, 28, 0.4, 0.0)
    c = collections.Counter(s.case for s in draw(LH, 28, n=n, seed=3))
    _check_freq(c[Case.OUTDATED_BOR], n, p, "OUTDATED_BOR")
    c = collections.Counter(s.case for s in draw(QA, 21, n=n, seed=4))
    for case, q in zip(
        (Case.QUESTION_ASK, Case.QUESTION_WAIT, Case.QUESTION_REASON, Case.QUESTION_ACT), (0.2, 0.2, 0.2, 0.4)
    ):
        _check_freq(c[case], n, q, case.name)
    c = collections.Counter(s.case for s in draw(IV, 21, n=n, seed=5))
    for case, q in zip(
        (Case.INTERVENTION_BEFORE, Case.INTERVENTION_REASON, Case.INTERVENTION_ACT), (0.3, 0.4, 0.3)
    ):
        _check_freq(c[case], n, q, case.name)
    specs = draw(LH, 30, n=n, seed=6)
    _check_freq(sum(s.drop_state_history for s in specs), n, 0.2, "drop_state_history")
    c = collections.Counter(s.alternative for s in draw(GR, 3, n=n, seed=7))
    for alt in range(3):
        _check_freq(c[alt], n, 1 / 3, f"grounding alternative {alt}")
    # a non-default configuration is honoured as well
    c = collections.Counter(
        s.case for s in draw(LH, 22, n=n, seed=8, stale_start=0.5, stale_end=0.5, pred_reasoning=0.2)
    )
    _check_freq(c[Case.REASON], n, 0.1, "REASON (custom)")


def test_deterministic_given_seed():
    a = [(s.case, s.reference_frame, s.drop_state_history) for s in draw(LH, 22, n=50, seed=9)]
    b = [(s.case, s.reference_frame, s.drop_state_history) for s in draw(LH, 22, n=50, seed=9)]
    assert a == b
