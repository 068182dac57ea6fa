from functools import partial

import pytest
import torch
from fake_backend import GOOD, FakeBackend
from fake_env import D_OBJ, FakeTask, K
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv

from onetwovla.data import keys
from onetwovla.data.reasoning import ReasoningContent
from onetwovla.policy import (
    DualSystemConfig,
    DualSystemPolicy,
    LatencyModel,
    OneTwoPolicy,
    PolicyConfig,
    StateLayout,
)
from onetwovla.policy import layout as L
from onetwovla.policy.env import make_env
from onetwovla.policy.text import decode_text

LAYOUT = StateLayout(max_objects=K, object_dim=D_OBJ, action_horizon=4, ensemble_slots=1, image_size=8)
ASK = ReasoningContent(
    scene="A goal.", plan=("Ask.", "Reach."), history=(), next_step="Ask.", robot_question="Which goal?"
)


def _env(horizon=12, seeds=(7,), layout=LAYOUT):
    return make_env(partial(FakeTask, horizon=horizon), layout, seeds=seeds)


def _reasoning(td) -> str:
    return decode_text(td[L.REASONING], td[L.REASONING_LEN])


def test_algorithm1_forced_reasoning_then_chunks_every_n_steps():
    env, be = _env(), FakeBackend(chunk_value=0.01)
    td = env.rollout(10, OneTwoPolicy(be, PolicyConfig(replan_every=4), LAYOUT), break_when_any_done=False)
    # step 0: forced [BOR] and the robot stands still; step 1: [BOA]; then a new chunk every 4 steps
    assert td[L.DECISION].tolist() == [1, 0, -1, -1, -1, 0, -1, -1, -1, 0]
    assert td["action"][0, :6].abs().sum() == 0 and td["action"][0, 6] == pytest.approx(0.04)
    assert td["action"][1, 0] == pytest.approx(0.01)
    # R and the reference objects were set at the reasoning step and kept
    assert _reasoning(td["next"][-1]) == GOOD.render()
    assert torch.equal(td["next", L.REF_OBJECTS][-1], td["objects"][0])
    assert be.prefixes[0] == "Instruction: Reach " + be.prefixes[0].split("Reach ")[1]
    assert be.prefixes[1].endswith(GOOD.render())
    # proprio history: oldest first, rows 5, 1, 0 steps ago
    x = td["proprio"][:, 0]
    assert be.act_states[1][0, :, 0].tolist() == pytest.approx([x[0].item(), x[4].item(), x[5].item()])


def test_prefix_leaves_the_scene_out_when_the_model_was_trained_without_it():
    from types import SimpleNamespace

    env, be = _env(), FakeBackend(chunk_value=0.01)
    be.cfg = SimpleNamespace(context_scene=False)
    td = env.rollout(6, OneTwoPolicy(be, PolicyConfig(replan_every=4), LAYOUT), break_when_any_done=False)
    # R in the state keeps every field (it is what the model generated) ...
    assert _reasoning(td["next"][-1]) == GOOD.render()
    # ... the prefix after the reasoning step carries plan, history and next step, not the scene
    assert be.prefixes[1].endswith(GOOD.with_(scene=None).render())
    assert "Scene description" not in be.prefixes[1] and "Now I need to: Reach the goal." in be.prefixes[1]


def test_prefix_leaves_the_plan_out_when_the_model_was_trained_without_it():
    from types import SimpleNamespace

    env, be = _env(), FakeBackend(chunk_value=0.01)
    be.cfg = SimpleNamespace(context_scene=False, context_plan=False)
    td = env.rollout(6, OneTwoPolicy(be, PolicyConfig(replan_every=4), LAYOUT), break_when_any_done=False)
    assert _reasoning(td["next"][-1]) == GOOD.render()  # the state keeps what was generated
    assert GOOD.plan and be.prefixes[1].endswith(GOOD.with_(scene=None, plan=()).render())
    assert "Plan:" not in be.prefixes[1] and "Now I need to: Reach the goal." in be.prefixes[1]


def test_human_text_is_appended_and_robot_question_reaches_the_human():
    env = _env(horizon=12)
    be = FakeBackend(
        chunk_value=0.0,
        reason=lambda t: ASK.render(),
        decide=lambda t: keys.BOR if "Human:" in t and "Human: Hurry" not in t.split("\n")[-1] else 0,
    )
    be.decide_fn = lambda t: keys.BOA
    td = env.rollout(8, OneTwoPolicy(be, PolicyConfig(replan_every=4), LAYOUT), break_when_any_done=False)
    speech = env.transform[1]
    assert speech.said == ["Which goal?"]  # said once, at the reasoning step
    assert env.base_env._env.unwrapped.heard == ["Which goal?"]
    lines = [
        decode_text(td["next", L.INTERACTION][-1, j], td["next", L.INTERACTION_LEN][-1, j]) for j in range(2)
    ]
    assert lines == ["Robot: Which goal?", "Human: Hurry up."]
    # the query right after the question, before the human answers, holds the question: the
    # prefix the sampler's QUESTION_WAIT case trains (tests/data/test_supervision.py)
    assert "Robot: Which goal?\nScene description" in be.prefixes[1] and "Human:" not in be.prefixes[1]
    # the query after the human spoke (step 5) has both lines after the instruction
    assert "Robot: Which goal?\nHuman: Hurry up.\nScene description" in be.prefixes[-1]


@pytest.mark.parametrize("stop_at_repeat", [True, False])
def test_reasoning_that_runs_past_its_end(stop_at_repeat):
    """A complete R followed by a second history/next step (a missed end token) replaces R and is
    counted as truncated; with the strict reading it is unparseable and R stays."""
    env = _env()
    later = ReasoningContent(scene="Done.", plan=GOOD.plan, history=GOOD.plan[:1], next_step=GOOD.plan[-1])
    texts = iter([GOOD.render(), later.render() + "\nWhat I have done: Nothing.\nNow I need to: Again."])
    be = FakeBackend(chunk_value=0.0, reason=lambda t: next(texts, GOOD.render()), decide=lambda t: keys.BOR)
    cfg = PolicyConfig(replan_every=4, max_consecutive_reasoning=2, stop_at_repeated_field=stop_at_repeat)
    td = env.rollout(2, OneTwoPolicy(be, cfg, LAYOUT), break_when_any_done=False)
    last = td["next"][-1]
    assert last[L.NUM_REASONING].item() == 2
    if stop_at_repeat:
        assert _reasoning(last) == later.render()
        assert last[L.NUM_TRUNCATED].item() == 1 and last[L.NUM_UNPARSEABLE].item() == 0
    else:
        assert _reasoning(last) == GOOD.render()
        assert last[L.NUM_TRUNCATED].item() == 0 and last[L.NUM_UNPARSEABLE].item() == 1


def test_an_unparseable_reasoning_is_followed_by_an_action():
    env = _env()
    texts = iter([GOOD.render()])
    be = FakeBackend(chunk_value=0.0, reason=lambda t: next(texts, "no fields"), decide=lambda t: keys.BOR)
    td = env.rollout(
        12,
        OneTwoPolicy(be, PolicyConfig(replan_every=4, max_consecutive_reasoning=3), LAYOUT),
        break_when_any_done=False,
    )
    # reason (parses), reason (fails), act; 4 steps on, the same again: fail, act; and fail
    assert td[L.DECISION].tolist() == [1, 1, 0, -1, -1, -1, 1, 0, -1, -1, -1, 1]
    last = td["next"][-1]
    assert _reasoning(last) == GOOD.render()
    assert last[L.NUM_UNPARSEABLE].item() == 3 and last[L.NUM_FORCED_ACT].item() == 2


def test_unparseable_reasoning_keeps_previous_r_and_is_counted_and_loops_are_bounded():
    env = _env()
    calls = {"n": 0}

    def reason(text):
        calls["n"] += 1
        return GOOD.render() if calls["n"] == 1 else "gibberish without fields"

    be = FakeBackend(chunk_value=0.0, reason=reason, decide=lambda t: keys.BOR)  # always wants to reason
    td = env.rollout(
        10,
        OneTwoPolicy(
            be,
            PolicyConfig(replan_every=4, max_consecutive_reasoning=3, act_after_unparseable=False),
            LAYOUT,
        ),
        break_when_any_done=False,
    )
    last = td["next"][-1]
    assert _reasoning(last) == GOOD.render()
    # 3 reasoning calls in a row, then one forced action, repeatedly
    assert td[L.DECISION].tolist()[:5] == [1, 1, 1, 0, -1]
    assert last[L.NUM_FORCED_ACT].item() >= 1
    assert last[L.NUM_UNPARSEABLE].item() == last[L.NUM_REASONING].item() - 1 >= 2
    lat = LatencyModel()
    expected = lat.reasoning_call(GOOD.render(), 0) + int(last[L.NUM_UNPARSEABLE]) * lat.reasoning_call(
        "gibberish without fields", 3
    )
    assert last[L.REASONING_TIME].item() == pytest.approx(expected, rel=1e-5)
    assert lat.reasoning_call("a b c d e f g h i j", 99) == pytest.approx(lat.reasoning(13))  # 1.3 per word


@pytest.mark.parametrize(
    "step,want",
    [
        (0.0, [None, None] + [0.7] * 7),  # never moves: stuck from its third step in place on
        (0.002, [None, None, 0.7, 0.7, 0.7, None, None, None, 0.7]),  # creeps out of 1 cm, restarts
        (0.05, [None] * 9),  # moves 5 cm per step
    ],
)
def test_a_robot_in_place_too_long_gets_its_next_chunks_with_noise(step, want):
    """unstick_after: once the end effector has stayed within unstick_radius (1 cm) of where it
    stopped for that many steps, the act calls carry unstick_noise for that env (step 0 reasons,
    so the first act call is at step 1)."""
    be = FakeBackend(chunk_value=step)
    cfg = PolicyConfig(replan_every=1, unstick_after=3, unstick_noise=0.7)
    td = _env(horizon=12).rollout(10, OneTwoPolicy(be, cfg, LAYOUT), break_when_any_done=False)
    got = [None if n is None else round(float(n.item()), 4) for n in be.act_noise]
    assert got == want
    if step == 0.0:
        assert td["next", L.IN_PLACE].tolist() == list(range(10))
    # off by default: no call carries a scale
    be = FakeBackend(chunk_value=0.0)
    _env(horizon=12).rollout(10, OneTwoPolicy(be, PolicyConfig(replan_every=1), LAYOUT))
    assert be.act_noise == [None] * 9
    with pytest.raises(ValueError, match="unstick"):
        PolicyConfig(unstick_after=-1)


class _GripperSchedule(FakeBackend):
    """Each act call's chunk holds the gripper at the next value of ``widths``."""

    def __init__(self, widths):
        super().__init__(chunk_value=0.0)
        self.widths = list(widths)

    def act(self, cache, state, noise_scale=None):
        out = super().act(cache, state, noise_scale)
        out[..., 6] = self.widths.pop(0)
        return out


@pytest.mark.parametrize("split", [None, 0.03])
def test_a_closed_gripper_opens_only_when_every_covering_chunk_says_open(split):
    """H = 4, a chunk every 2 steps (two overlap), chunk grippers open, closed, closed, open, open.
    The mean half-closes the gripper where an open and a closed chunk overlap (steps 3-4) and
    half-opens it again at steps 7-8. With gripper_split closing is that same mean, but the closed
    gripper stays closed at steps 7-8 and opens at step 9, where both covering chunks say open."""
    layout = StateLayout(max_objects=K, object_dim=D_OBJ, action_horizon=4, ensemble_slots=2, image_size=8)
    be = _GripperSchedule([0.08, 0.0, 0.0, 0.08, 0.08])
    cfg = PolicyConfig(replan_every=2, ensemble_k=0.0, gripper_split=split)
    td = _env(horizon=12, layout=layout).rollout(10, OneTwoPolicy(be, cfg, layout), break_when_any_done=False)
    grip = [round(float(g), 4) for g in td["action"][1:, 6]]
    if split is None:
        assert grip == [0.08, 0.08, 0.04, 0.04, 0.0, 0.0, 0.04, 0.04, 0.08]
    else:
        assert grip == [0.08, 0.08, 0.04, 0.04, 0.0, 0.0, 0.0, 0.0, 0.08]
        assert td["next", L.GRIPPER_COMMAND][1:].tolist() == pytest.approx(grip)


def test_finished_reasoning_stops_the_robot():
    done = ReasoningContent(scene="Done.", plan=("Reach.",), history=("Reach.",), next_step="Task finished.")
    be = FakeBackend(chunk_value=0.5, reason=lambda t: done.render())
    td = _env().rollout(6, OneTwoPolicy(be, PolicyConfig(), LAYOUT), break_when_any_done=False)
    assert td["next", L.FINISHED][-1] and td["action"][:, 0].abs().sum() == 0


def test_flat_never_reasons_and_sees_only_instruction_and_human_lines():
    be = FakeBackend(chunk_value=0.0, decide=lambda t: keys.BOR)
    td = _env().rollout(10, OneTwoPolicy(be, PolicyConfig(method="flat"), LAYOUT), break_when_any_done=False)
    assert set(td[L.DECISION].tolist()) <= {0, -1} and td[L.DECISION][0] == 0
    assert td["next", L.NUM_REASONING].sum() == 0
    assert be.prefixes[0].startswith("Instruction: Reach") and "\n" not in be.prefixes[0]
    assert be.prefixes[-1].endswith("\nHuman: Hurry up.")


def test_policy_state_survives_collector_with_two_envs_and_resets_per_env():
    env = SerialEnv(
        2, [partial(make_env, partial(FakeTask, horizon=h), LAYOUT, seeds=[s]) for h, s in ((6, 1), (30, 2))]
    )
    be = FakeBackend(chunk_value=0.0)
    pol = OneTwoPolicy(be, PolicyConfig(replan_every=4), LAYOUT)
    coll = Collector(env, pol, frames_per_batch=16, total_frames=32, auto_register_policy_transforms=False)
    batches = [b for b in coll]
    coll.shutdown()
    dec = torch.cat([b[L.DECISION] for b in batches], dim=1)  # (2, 16)
    # env 0 is truncated every 6 steps: forced reasoning again after each reset; env 1 reasons once
    assert dec[0].tolist()[:8] == [1, 0, -1, -1, -1, 0, 1, 0]
    assert (dec[1] == 1).sum() == 1
    n_reason = torch.cat([b["next", L.NUM_REASONING] for b in batches], dim=1)
    assert n_reason[1, -1] == 1 and n_reason[0].max() == 1  # the counter restarts per episode
    r = batches[-1]["next"]
    assert _reasoning(r[1, -1]) == GOOD.render()  # text state carried across collector batches
    assert len(be.prefixes) > 8


def test_dual_system_answer_arrives_after_latency_while_acting_on_stale_command():
    lay = StateLayout(
        max_objects=K, object_dim=D_OBJ, action_horizon=4, ensemble_slots=1, image_size=8, dual_system=True
    )
    answers = iter([GOOD, ASK] + [ASK] * 20)
    reasoner = FakeBackend(reason=lambda t: next(answers).render())
    actor = FakeBackend(chunk_value=0.01)
    lat = LatencyModel(reason_base_s=0.1, reason_per_token_s=0.0)  # 2 steps at 20 Hz
    pol = DualSystemPolicy(
        reasoner, actor, PolicyConfig(method="dual_system", latency=lat), lay, DualSystemConfig(call_every=5)
    )
    td = make_env(partial(FakeTask, horizon=40), lay, seeds=[3]).rollout(12, pol, break_when_any_done=False)
    r_len = td["next", L.REASONING_LEN]
    assert r_len[:2].tolist() == [0, 0] and r_len[2] > 0  # the first answer lands 2 steps after the call
    assert td["action"][:2, 0].abs().sum() == 0  # no command yet: stand still
    assert td["action"][2, 0] == pytest.approx(0.01)
    # System One's prefix holds only the next-step command of R
    assert actor.prefixes[0].endswith(".\nNow I need to: Reach the goal.")
    assert "Scene description" not in actor.prefixes[0]
    # second call at step 5, answer at step 7: until then the old command is executed
    assert [p.endswith("Now I need to: Reach the goal.") for p in actor.prefixes[:2]] == [True, True]
    assert td[L.DECISION][5] == 1 and td["next", L.NUM_REASONING][-1] == 3
    assert any(p.endswith("Now I need to: Ask.") for p in actor.prefixes)
    # System One keeps moving while System Two reasons, and is trained on the full proprio history:
    # an arriving answer must not restart the history (rows 5, 1, 0 steps ago stay distinct)
    # (answers land at steps 2 and 7, System One acts at steps 2, 6 and 10)
    x = td["proprio"][:, 0]
    assert actor.act_states[2][0, :, 0].tolist() == pytest.approx([x[5].item(), x[9].item(), x[10].item()])


def test_env_whose_object_rows_differ_from_the_policys_is_refused_by_name():
    """A dataset collected with 12 rows and an env made with 4 (the grounding task recipes' eval
    default) would fail deep inside the policy; make_env names both shapes and the fix."""
    from dataclasses import replace

    with pytest.raises(ValueError, match=rf"FakeTask: the env gives \({K}, {D_OBJ}\).*num_objects={K + 2}"):
        make_env(partial(FakeTask, horizon=4), replace(LAYOUT, max_objects=K + 2), seeds=[1])
    pixels_only = replace(LAYOUT, max_objects=K + 2, use_objects=False)
    assert make_env(partial(FakeTask, horizon=4), pixels_only, seeds=[1]) is not None


def test_policy_config_errors_name_the_field():
    with pytest.raises(ValueError, match="method"):
        PolicyConfig(method="pi0")
    with pytest.raises(ValueError, match="gripper_split"):
        PolicyConfig(gripper_split=float("nan"))
    with pytest.raises(ValueError, match="state_offsets"):
        OneTwoPolicy(FakeBackend(), PolicyConfig(state_offsets=(1, 0)), LAYOUT)
    with pytest.raises(ValueError, match="dual_system"):
        DualSystemPolicy(FakeBackend(), FakeBackend(), PolicyConfig(), LAYOUT)
