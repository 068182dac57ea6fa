"""Scripted experts: >= 95% success over fixed seeds, recovery where failures are injected."""

import math

import gymnasium as gym
import numpy as np
import pytest

import onetwovla.envs  # noqa: F401
from onetwovla.envs.rollout import run_expert
from onetwovla.envs.tasks.hotpot import INGREDIENTS
from onetwovla.envs.tasks.tomato_egg import BOTTLES, RETRY

SEEDS = {"Hotpot": 20, "Cocktail": 8, "TomatoEgg": 8, "GroundingSingle": 20, "GroundingOpenWorld": 20}


def _types(demo):
    return [e["type"] for e in demo.events]


@pytest.mark.parametrize("task", sorted(SEEDS))
def test_expert_success_without_injected_failures(task):
    env = gym.make(f"onetwovla/{task}-v0", render_cameras=False)
    n = SEEDS[task]
    demos = [run_expert(env, seed=1000 + s) for s in range(n)]
    ok = sum(d.success for d in demos)
    assert ok >= math.ceil(0.95 * n), f"{task}: {ok}/{n}"
    assert all("failure" not in _types(d) for d in demos)


def test_hotpot_misaligned_strainer_is_recovered():
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, misalign_prob=1.0)
    for s in range(4):
        d = run_expert(env, seed=s)
        types = _types(d)
        assert d.success, s
        # one drift, though the regrasp comes within 5 cm of the handle again
        assert types.count("failure") == 1 and types.count("strainer_drifted") == 1
        grasps = [e for e in d.events if e["type"] == "grasped" and e["object"] == "strainer"]
        fail = next(e for e in d.events if e["type"] == "failure")
        assert len(grasps) == 1 and grasps[0]["frame"] > fail["frame"]  # regrasped after the miss


def test_hotpot_repeated_misalignment_is_a_second_failure_and_is_recovered():
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, misalign_prob=1.0, misalign_repeat_prob=1.0)
    for s in range(3):
        d = run_expert(env, seed=s)
        types = _types(d)
        assert d.success, s
        assert types.count("strainer_drifted") == 2 and types.count("failure") == 2
        fails = [e["frame"] for e in d.events if e["type"] == "failure"]
        drifts = [e["frame"] for e in d.events if e["type"] == "strainer_drifted"]
        assert drifts[0] < fails[0] < drifts[1] < fails[1]  # the second drift waits for the next approach
        # each miss opens its own reasoning interval, with the failure's reasoning
        points = [p for p in d.points if p["kind"] == "failure"]
        assert [p["frame"] for p in points] == fails
        assert all("fail to grasp" in p["content"].scene for p in points)
        grasps = [e for e in d.events if e["type"] == "grasped" and e["object"] == "strainer"]
        assert len(grasps) == 1 and grasps[0]["frame"] > fails[1]


def test_hotpot_a_second_empty_close_at_the_handle_is_a_second_failure():
    """Closing on nothing beside the handle twice in a row, with no grasp between, is two failures
    with a reasoning point each (before, a failure counted only once until the next grasp)."""
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False)
    env.reset(seed=0)
    u = env.unwrapped
    u.ee_pos = u.objects["strainer"].grasp_point() + np.array([0.0, 0.03, 0.0])
    u._sync()
    for _ in range(2):
        for width in (0.08,) * 4 + (0.0,) * 4:  # open, then close on nothing
            env.step(np.array([0, 0, 0, 0, 0, 0, width], np.float32))
    fails = [e for e in u.event_log if e["type"] == "failure"]
    assert [e["what"] for e in fails] == ["strainer_grasp_missed"] * 2 and u.held is None
    assert [p["frame"] for p in u.reasoning_points if p["kind"] == "failure"] == [e["frame"] for e in fails]


def test_hotpot_missed_food_grasps_are_regrasped_where_the_food_now_lies():
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, food_miss_prob=1.0)
    for s in range(3):
        d = run_expert(env, seed=s)
        assert d.success, s
        slid = [e for e in d.events if e["type"] == "food_slid"]
        fails = [e for e in d.events if e["type"] == "failure"]
        assert sorted(e["what"] for e in slid) == sorted(env.unwrapped.required)  # each first grasp misses
        assert [e["what"] for e in fails] == ["food_grasp_missed"] * len(slid)
        assert [e["food"] for e in fails] == [e["what"] for e in slid]
        for f in fails:  # the next grasp after each miss takes that ingredient
            nxt = next(e for e in d.events if e["type"] == "grasped" and e["frame"] > f["frame"])
            assert nxt["object"] == f["food"]


def test_hotpot_food_misses_without_injection_change_nothing():
    a = run_expert(gym.make("onetwovla/Hotpot-v0", render_cameras=False), seed=3)
    b = run_expert(gym.make("onetwovla/Hotpot-v0", render_cameras=False, food_miss_prob=0.0), seed=3)
    assert (a.arrays["action"] == b.arrays["action"]).all()


def test_hotpot_retry_step_plan_names_the_retried_plan_step_and_changes_nothing_else():
    kw = dict(render_cameras=False, food_miss_prob=1.0, misalign_prob=1.0)
    a = run_expert(gym.make("onetwovla/Hotpot-v0", **kw), seed=1)
    b = run_expert(gym.make("onetwovla/Hotpot-v0", retry_step="plan", **kw), seed=1)
    assert (a.arrays["action"] == b.arrays["action"]).all() and a.events == b.events
    fails = [(p, q) for p, q in zip(a.points, b.points, strict=True) if p["kind"] == "failure"]
    assert len(fails) == 3  # beef, the vegetable, the strainer
    for p, q in fails:
        assert p["content"].next_step.startswith("Retract, reposition to align with the")
        assert q["content"].scene == p["content"].scene and "fail to grasp" in q["content"].scene
        assert q["content"].plan == p["content"].plan and q["content"].history == p["content"].history
        assert q["content"].next_step in q["content"].plan
        assert q["content"].next_step not in q["content"].history  # the step still to do
    assert [q["content"].next_step for _, q in fails] == list(b.points[0]["content"].plan)
    others = [(p, q) for p, q in zip(a.points, b.points, strict=True) if p["kind"] != "failure"]
    assert all(p["content"] == q["content"] for p, q in others)


def _offsets(env, seeds):
    """Per-axis offsets of each ingredient from its plate, and of the strainer from the pot, at reset."""
    food, strainer = [], []
    for s in seeds:
        env.reset(seed=s)
        objs = env.unwrapped.objects
        food += [objs[k].pos[:2] - objs[f"plate_{k}"].pos[:2] for k in INGREDIENTS]
        strainer.append(objs["strainer"].pos[:2] - objs["pot"].pos[:2])
    return np.abs(food), np.abs(strainer)


def test_hotpot_layout_offsets_default_and_spread():
    food, strainer = _offsets(gym.make("onetwovla/Hotpot-v0", render_cameras=False), range(10))
    assert food.max() <= 0.01 and (strainer == 0).all()
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, food_offset=0.035, strainer_offset=0.03)
    food, strainer = _offsets(env, range(10))
    assert 0.025 < food.max() <= 0.035 and 0.02 < strainer.max() <= 0.03


def test_hotpot_spread_layouts_are_recovered_and_the_strainer_drifts_towards_the_centre():
    kw = dict(food_offset=0.035, strainer_offset=0.03, misalign_prob=1.0, food_miss_prob=1.0)
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, **kw)
    for s in range(3):
        env.reset(seed=s)
        u = env.unwrapped
        off = u.objects["strainer"].pos[1] - u.objects["pot"].pos[1]
        d = run_expert(env, seed=s)
        assert d.success, s
        drift = next(e for e in d.events if e["type"] == "strainer_drifted")
        assert drift["shift"][1] * off <= 0, (s, off, drift)  # towards the pot's centre, never away
        assert sum(e["type"] == "failure" for e in d.events) == 1 + len(u.required)


def test_tomato_egg_slip_is_recovered_with_a_firm_grasp():
    env = gym.make("onetwovla/TomatoEgg-v0", render_cameras=False, slip_prob=1.0)
    for s in range(3):
        d = run_expert(env, seed=s)
        assert d.success, s
        oil = [e for e in d.events if e["type"] == "grasped" and e["object"] == "oil"]
        assert [g["firm"] for g in oil] == [False, True]
        assert any(e["type"] == "failure" and e["what"] == "oil_slipped" for e in d.events)


def test_tomato_egg_missed_bottle_grasps_are_retried_where_the_bottle_now_lies():
    env = gym.make("onetwovla/TomatoEgg-v0", render_cameras=False, miss_prob=1.0, slip_prob=1.0)
    for s in range(2):
        d = run_expert(env, seed=s)
        assert d.success, s
        slid = [e for e in d.events if e["type"] == "bottle_slid"]
        fails = [e for e in d.events if e["type"] == "failure"]
        assert [e["what"] for e in slid] == ["oil", "liquid"]  # each first grasp misses
        assert [e["what"] for e in fails] == ["oil_grasp_missed", "oil_slipped", "liquid_grasp_missed"]
        for f in fails:  # the next grasp after each failure takes that bottle
            nxt = next(e for e in d.events if e["type"] == "grasped" and e["frame"] > f["frame"])
            assert nxt["object"] == f["what"].split("_")[0]
        oil = [e for e in d.events if e["type"] == "grasped" and e["object"] == "oil"]
        assert [g["firm"] for g in oil] == [False, True]  # a miss retried loosely, a slip firmly
        points = [p for p in d.points if p["kind"] == "failure"]
        assert [p["frame"] for p in points] == [e["frame"] for e in fails]
        said = [(p["content"].scene.split(". ")[-1], p["content"].next_step) for p in points]
        assert said == [
            ("But the gripper closed beside the oil bottle.", "Retry to grasp the oil bottle."),
            ("But I discover that the oil bottle slips from the gripper.", RETRY),
            (
                "But the gripper closed beside the tomato and egg liquid.",
                "Retry to grasp the tomato and egg liquid.",
            ),
        ]
        assert env.unwrapped.task_info()["missed"] == 2 and env.unwrapped.task_info()["slipped"] == 1


def test_tomato_egg_misses_without_injection_change_nothing():
    kw = dict(render_cameras=False, slip_prob=1.0)
    a = run_expert(gym.make("onetwovla/TomatoEgg-v0", **kw), seed=3)
    b = run_expert(gym.make("onetwovla/TomatoEgg-v0", miss_prob=0.0, **kw), seed=3)
    assert (a.arrays["action"] == b.arrays["action"]).all() and a.events == b.events


def test_tomato_egg_bottle_spread_widens_the_placements_and_the_expert_follows():
    def bottles(env, seeds):
        out = []
        for s in seeds:
            env.reset(seed=s)
            u = env.unwrapped
            out.append([u.objects[k].pos[:2].copy() for k in BOTTLES])
        return np.asarray(out)  # (seeds, bottle, xy)

    default = gym.make("onetwovla/TomatoEgg-v0", render_cameras=False)
    wide = gym.make("onetwovla/TomatoEgg-v0", render_cameras=False, bottle_spread=0.04)
    a, b = bottles(default, range(12)), bottles(wide, range(12))
    # the same draws scaled about the mean places: the default episodes are those of 0.02
    centre = np.array([[-0.06, 0.02], [-0.04, -0.12]])
    np.testing.assert_allclose(b - centre, 2 * (a - centre), atol=1e-9)
    assert np.abs(a - centre).max() <= 0.02 and 0.03 < np.abs(b - centre).max() <= 0.04
    d = run_expert(wide, seed=5)
    grasps = [e["object"] for e in d.events if e["type"] == "grasped"]
    assert d.success and grasps[:2] == ["oil", "liquid"]
    # oil_place moves the oil bottle's mean place only, with the same draws
    far = gym.make("onetwovla/TomatoEgg-v0", render_cameras=False, oil_place=(-0.15, 0.08))
    c = bottles(far, range(12))
    np.testing.assert_allclose(c[:, 0] - [-0.15, 0.08], a[:, 0] - centre[0], atol=1e-9)
    np.testing.assert_allclose(c[:, 1], a[:, 1], atol=1e-9)
    assert run_expert(far, seed=5).success


def _close_at(env, offset, key="oil", closed=0.0):
    """Put the gripper at object ``key``'s grasp point plus ``offset``, then open and close it to
    ``closed``."""
    u = env.unwrapped
    u.ee_pos = u.objects[key].grasp_point() + np.asarray(offset)
    u._sync()
    for width in (0.08,) * 3 + (closed,) * 4:
        env.step(np.array([0, 0, 0, 0, 0, 0, width], np.float32))
    return [e for e in u.event_log if e["type"] == "failure"]


def test_tomato_egg_a_close_beside_a_bottle_is_a_failure_and_one_above_it_is_not():
    env = gym.make("onetwovla/TomatoEgg-v0", render_cameras=False)
    env.reset(seed=0)
    fails = _close_at(env, (0.0, 0.035, 0.0))  # a policy's lateral miss
    assert [e["what"] for e in fails] == ["oil_grasp_missed"] and env.unwrapped.held is None
    points = [p["frame"] for p in env.unwrapped.reasoning_points if p["kind"] == "failure"]
    assert points == [fails[0]["frame"]]
    assert len(_close_at(env, (0.0, 0.035, 0.0))) == 2  # a second close beside it is a second failure
    env.reset(seed=0)
    assert _close_at(env, (0.0, 0.0, 0.06)) == []  # well above it (where a slipped bottle leaves the gripper)
    env.reset(seed=0)
    assert _close_at(env, (0.0, 0.0, 0.0)) == [] and env.unwrapped.held is env.unwrapped.objects["oil"]


def test_cocktail_missed_bottle_grasps_are_retried_and_the_bottle_goes_back_to_its_slot():
    from onetwovla.envs.tasks.cocktail import key_of, missed_text, retry_step

    env = gym.make("onetwovla/Cocktail-v0", render_cameras=False, miss_prob=1.0)
    for s in range(2):
        d = run_expert(env, seed=s)
        u = env.unwrapped
        assert d.success, s
        slid = [e["what"] for e in d.events if e["type"] == "bottle_slid"]
        fails = [e for e in d.events if e["type"] == "failure"]
        assert slid == u.ingredients  # each first grasp misses, in the recipe's order
        assert [e["what"] for e in fails] == ["bottle_grasp_missed"] * len(slid)
        assert [e["ingredient"] for e in fails] == slid
        for f in fails:  # the next grasp after each miss takes that bottle
            nxt = next(e for e in d.events if e["type"] == "grasped" and e["frame"] > f["frame"])
            assert nxt["object"] == key_of(f["ingredient"])
        points = [p for p in d.points if p["kind"] == "failure"]
        assert [p["frame"] for p in points] == [f["frame"] for f in fails]
        for p, name in zip(points, slid, strict=True):
            assert p["content"].scene.endswith(missed_text(name))
            assert p["content"].next_step == retry_step(name)
        for name in slid:  # returned to its slot, not to where it slid
            o = u.objects[key_of(name)]
            assert np.hypot(*(o.pos[:2] - u.home[name][:2])) < 0.01, name
        assert u.task_info()["missed"] == len(slid)


def test_cocktail_misses_without_injection_change_nothing():
    a = run_expert(gym.make("onetwovla/Cocktail-v0", render_cameras=False), seed=3)
    b = run_expert(gym.make("onetwovla/Cocktail-v0", render_cameras=False, miss_prob=0.0), seed=3)
    assert (a.arrays["action"] == b.arrays["action"]).all() and a.events == b.events
    with pytest.raises(ValueError, match="miss_prob=1.5"):
        gym.make("onetwovla/Cocktail-v0", render_cameras=False, miss_prob=1.5)


def test_cocktail_a_close_beside_a_bottle_is_a_failure_naming_it():
    from onetwovla.envs.tasks.cocktail import key_of, retry_step

    env = gym.make("onetwovla/Cocktail-v0", render_cameras=False)
    env.reset(seed=0)
    u = env.unwrapped
    name = u.ingredients[0]
    fails = _close_at(env, (0.035, 0.0, 0.0), key=key_of(name), closed=0.03)  # a policy's miss
    assert [(e["what"], e["ingredient"]) for e in fails] == [("bottle_grasp_missed", name)] and u.held is None
    (point,) = [p for p in u.reasoning_points if p["kind"] == "failure"]
    assert point["frame"] == fails[0]["frame"] and point["content"].next_step == retry_step(name)
    # the retry on the grasp point takes the bottle, and the miss is no longer in the reasoning
    assert len(_close_at(env, (0.0, 0.0, 0.0), key=key_of(name), closed=0.03)) == 1
    assert u.held is u.objects[key_of(name)]
    assert u.reasoning().next_step == f"Pour the {name} into the glass."
    assert "closed beside" not in u.reasoning().scene
    env.reset(seed=0)
    assert _close_at(env, (0.0, 0.0, 0.06), key=key_of(name), closed=0.03) == []  # well above it


def test_hotpot_interaction_the_human_names_the_vegetable_after_the_question():
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, interaction=True)
    d = run_expert(env, seed=2)
    assert d.success and d.instruction == "Dip the beef for me."
    said = [e for e in d.events if e["type"] == "human_said"]
    asked = [e for e in d.events if e["type"] == "robot_said"]
    assert [e["kind"] for e in said] == ["request", "answer"]
    assert said[0]["text"] == "Could you also dip another vegetable for me?"
    assert said[0]["frame"] < asked[0]["frame"] < said[1]["frame"]
    assert said[1]["text"].startswith("I want some ")
    # the request counts as followed once the named vegetable is in the strainer, after the answer
    done = [e for e in d.events if e["type"] == "request_done"]
    assert [e["what"] for e in done] == [env.unwrapped.vegetable]
    assert done[0]["frame"] > said[1]["frame"]
    plain = run_expert(gym.make("onetwovla/Hotpot-v0", render_cameras=False), seed=2)
    assert not [e for e in plain.events if e["type"] == "request_done"]


@pytest.mark.parametrize("kw", [{"ask": True}, {"interruption": True}])
def test_cocktail_interaction_variants(kw):
    env = gym.make("onetwovla/Cocktail-v0", render_cameras=False, **kw)
    d = run_expert(env, seed=4)
    assert d.success
    u = env.unwrapped
    if "ask" in kw:
        assert d.instruction == "Make me a cocktail."
        assert [e["kind"] for e in d.events if e["type"] == "human_said"] == ["answer"]
        assert not [e for e in d.events if e["type"] == "request_done"]
    else:
        assert "lemon-flavored vodka" in u.poured and "orange-flavored vodka" not in u.poured
        done = [e["what"] for e in d.events if e["type"] == "request_done"]
        assert done == ["lemon-flavored vodka"]


def test_simulated_human_waits_for_a_question():
    """Without the robot asking, the answer never comes; a statement is not a question."""
    import numpy as np

    env = gym.make("onetwovla/Cocktail-v0", render_cameras=False, ask=True)
    obs, _ = env.reset(seed=0)
    env.unwrapped.say("I will start now.")
    for _ in range(10):
        obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, 0.08], np.float32))
    assert obs["human_utterance"] == "" and int(obs["utterance_count"]) == 0
    env.unwrapped.say("Which cocktail would you like?")
    for _ in range(5):
        obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, 0.08], np.float32))
    assert int(obs["utterance_count"]) == 1
    assert obs["human_utterance"] in (
        "I'd like a Mojito.",
        "Mountain Fuji, please.",
        "A Vodka Sunrise, please.",
    )


def _grasp(env, wrong: bool = False):
    """GroundingSingle reset at seed 0 with the gripper closed on the target (or another object)."""
    from onetwovla.envs.tasks.grounding import key_of

    env.reset(seed=0)
    u = env.unwrapped
    name = next(n for n in u.scene_names if n != u.target) if wrong else u.target
    o = u.objects[key_of(name)]
    u.ee_pos = o.grasp_point().copy()
    u.ee_rot = o.rot.copy()
    u._sync()
    for _ in range(3):
        env.step(np.zeros(7, np.float32))
    assert u.held is o
    return u, o


def test_grounding_wrong_object_ends_the_episode_unsuccessfully():
    env = gym.make("onetwovla/GroundingSingle-v0", render_cameras=False)
    u, o = _grasp(env, wrong=True)
    for _ in range(6):
        _, _, terminated, _, info = env.step(np.array([0, 0, 0.03, 0, 0, 0, 0.0], np.float32))
        if terminated:
            break
    assert terminated and not info["success"]
    assert any(e["type"] == "failure" and e["what"] == "wrong_object" for e in u.event_log)


def test_cocktail_rest_between_pours_hides_the_stage():
    """With ``pours=2, rest_between_pours``, the robot rests where it began after the first pour: the
    bottles stand in their slots again and the proprio is the start's, so only memory tells the stage."""
    import numpy as np

    from onetwovla.envs.base import HOME_POS, OBJECT_COLUMNS
    from onetwovla.envs.experts import REST_HOLD

    xyz = [OBJECT_COLUMNS.index(c) for c in ("x", "y", "z")]
    env = gym.make("onetwovla/Cocktail-v0", render_cameras=False, pours=2, rest_between_pours=True)
    for s in range(3):
        d = run_expert(env, seed=1000 + s)
        assert d.success, s
        assert len(env.unwrapped.poured) == 2
        back = [e["frame"] for e in d.events if e["type"] == "released"]
        assert len(back) == 2 and [p["frame"] for p in d.points[1:]] == back  # reasoning at each return
        objects, proprio = d.arrays["objects"], d.arrays["proprio"]
        still = np.r_[False, np.abs(np.diff(proprio[:, :3], axis=0)).max(axis=1) < 1e-3]
        home = np.linalg.norm(proprio[:, :3] - HOME_POS, axis=1) < 0.03
        rest = [t for t in range(back[0] + 2, back[1]) if still[t] and home[t]]
        assert len(rest) >= REST_HOLD - 1, (s, rest)
        t = rest[-1]  # the last still frame before the robot sets off for the second bottle
        seen = (objects[0][:, 1] > 0) & (objects[t][:, 1] > 0)  # rows visible in both (the arm occludes some)
        assert seen.sum() >= len(env.unwrapped.bottles)
        np.testing.assert_allclose(objects[t][seen][:, xyz], objects[0][seen][:, xyz], atol=0.012)  # in place
        # where the episode began (rest jitter 1 cm, tolerance 5 mm)
        np.testing.assert_allclose(proprio[t, :3], HOME_POS, atol=0.016)
        np.testing.assert_allclose(proprio[0, :3], HOME_POS, atol=0.03)  # within the start's spread
    plain = run_expert(gym.make("onetwovla/Cocktail-v0", render_cameras=False, pours=2), seed=1002)
    assert plain.success and plain.num_frames < d.num_frames


def test_a_lift_counts_once_the_object_stays_above_the_lift_height_for_lift_hold_frames():
    from onetwovla.envs.base import LIFT_HOLD
    from onetwovla.envs.tasks.grounding import LIFT

    env = gym.make("onetwovla/GroundingSingle-v0", render_cameras=False)
    up, still = np.array([0, 0, 0.03, 0, 0, 0, 0.0], np.float32), np.zeros(7, np.float32)
    down = np.array([0, 0, -0.03, 0, 0, 0, 0.0], np.float32)

    u, o = _grasp(env)
    while o.pos[2] - o.half[2] <= LIFT:
        env.step(up)
    crossed = u.frame
    while not u.success:
        assert u.frame - crossed < LIFT_HOLD
        env.step(still)
    assert u.frame - crossed == LIFT_HOLD and u.held is o

    # above the height for one frame and back below it: no lift; it counts from the next crossing
    u, o = _grasp(env)
    while o.pos[2] - o.half[2] <= LIFT:
        env.step(up)
    env.step(down)
    assert o.pos[2] - o.half[2] <= LIFT
    for _ in range(LIFT_HOLD + 1):
        env.step(still)
    assert not u.success
    env.step(up)
    crossed = u.frame
    for _ in range(LIFT_HOLD):
        assert not u.success
        env.step(still)
    assert u.success and u.frame - crossed == LIFT_HOLD


@pytest.mark.parametrize("misalign", [0.0, 1.0])
def test_hotpot_demonstrations_end_with_the_strainer_held_well_above_the_lift_height(misalign):
    """The expert stops once the lift counts, so the height it holds the strainer at is what a
    policy learns to stop at: it must clear the lift height by more than a policy's error."""
    from onetwovla.envs.experts import make_expert
    from onetwovla.envs.tasks.hotpot import STRAINER_LIFT, STRAINER_Z

    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, misalign_prob=misalign)
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        expert, u = make_expert(env, seed=seed), env.unwrapped
        terminated = truncated = False
        while not (terminated or truncated):
            obs, _, terminated, truncated, _ = env.step(expert.act(obs))
        assert u.success, seed
        assert u.objects["strainer"].pos[2] > STRAINER_Z + STRAINER_LIFT + 0.02, seed


def test_dart_perturbation_moves_the_robot_off_the_recorded_actions_only_while_moving():
    """``run_expert(perturb=...)``: the env executes the expert's translation plus noise on free
    moves, the dataset records the expert's own action; the expert corrects and still succeeds;
    the same seed gives the same episode, and perturb=0 is the plain expert."""
    env = gym.make("onetwovla/TomatoEgg-v0", render_cameras=False)

    def residual(d):  # how far each step's motion is from the recorded translation
        p, a = d.arrays["proprio"][:, :3], d.arrays["action"][:-1, :3]
        return np.linalg.norm(p[1:] - p[:-1] - a, axis=1)

    plain, zero = run_expert(env, seed=0), run_expert(env, seed=0, perturb=0.0)
    assert all(np.array_equal(plain.arrays[k], zero.arrays[k]) for k in plain.arrays)
    assert residual(plain).max() < 1e-6  # kinematic: the recorded action is what moved the robot
    demos = [run_expert(env, seed=s, perturb=0.005) for s in range(3)]
    assert all(d.success for d in demos)
    for d in demos:
        r = residual(d)
        assert 0.2 < (r > 1e-3).mean() < 0.95  # perturbed on the free moves, not on the holds
        assert 0.003 < float(np.median(r[r > 1e-3])) < 0.015  # about sqrt(3) x 5 mm
        still = np.linalg.norm(d.arrays["action"][:-1, :3], axis=1) == 0
        assert r[still].max() < 1e-6  # a hold (the expert's zero move) is never perturbed
    again = run_expert(env, seed=0, perturb=0.005)
    assert all(np.array_equal(demos[0].arrays[k], again.arrays[k]) for k in again.arrays)
    assert not np.array_equal(demos[0].arrays["proprio"], plain.arrays["proprio"])
    with pytest.raises(ValueError, match="perturb"):
        run_expert(env, seed=0, perturb=-0.001)
