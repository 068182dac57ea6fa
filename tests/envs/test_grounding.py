"""The grounding tasks' first-close record: which object the action went for, grasped or not."""

import gymnasium as gym
import numpy as np
import pytest

import onetwovla.envs  # noqa: F401
from onetwovla.envs.rollout import run_expert
from onetwovla.envs.tasks.grounding import TOWARD_DEG, key_of, miss_direction
from onetwovla.eval import EpisodeEvents


def _first_closes(events):
    return [e for e in events if e["type"] == "first_close"]


@pytest.mark.parametrize("task", ["GroundingSingle", "GroundingOpenWorld"])
def test_the_experts_first_close_is_on_the_target(task):
    env = gym.make(f"onetwovla/{task}-v0", render_cameras=False)
    demo = run_expert(env, seed=3)
    assert demo.success
    (fc,) = _first_closes(demo.events)  # one per episode
    assert fc["on_target"] and fc["nearest"] == env.unwrapped.target
    assert fc["target_cm"] == fc["nearest_cm"] < 2.2 * np.sqrt(2)  # inside the capture box
    assert fc["target_xy_cm"] < 2.2 and abs(fc["above_target_cm"]) < 2.2
    assert fc["target_cm"] == pytest.approx(np.hypot(fc["target_xy_cm"], fc["above_target_cm"]), abs=0.02)
    assert 0 < fc["frame"] <= demo.num_frames


def _drive_to(env, point, width=0.08, max_steps=60):
    u = env.unwrapped
    for _ in range(max_steps):
        d = np.clip(point - u.ee_pos, -0.04, 0.04)
        env.step(np.array([*d, 0, 0, 0, width], np.float32))
        if np.linalg.norm(point - u.ee_pos) < 1e-3:
            return
    raise AssertionError(f"the tool point did not reach {point}")


def test_a_close_beside_another_object_is_recorded_as_off_target():
    env = EpisodeEvents(gym.make("onetwovla/GroundingSingle-v0", render_cameras=False))
    _, info = env.reset(seed=0)
    assert (info["ev.close_target_mm"], info["ev.close_on_target"]) == (-1, -1)
    u = env.unwrapped
    other = next(n for n in u.scene_names if n != u.target)
    goal = u.objects[key_of(other)].grasp_point() + np.array([0.03, 0.0, 0.0])  # 3 cm off its grasp
    _drive_to(env, goal)
    *_, info = env.step(np.array([0, 0, 0, 0, 0, 0, 0.0], np.float32))  # close on nothing
    for _ in range(3):
        *_, info = env.step(np.array([0, 0, 0, 0, 0, 0, 0.0], np.float32))
    assert info["ev.close_on_target"] == 0
    target_cm = 100 * np.linalg.norm(u.objects[key_of(u.target)].grasp_point() - u.ee_pos)
    assert info["ev.close_target_mm"] == pytest.approx(10 * target_cm, abs=1.0)
    fc = u.first_close
    assert fc["nearest"] == other and not fc["on_target"]
    assert fc["nearest_cm"] == pytest.approx(3.0, abs=0.3)
    # the split of the distance to the target, and the step: what the wrapper reports
    d = u.objects[key_of(u.target)].grasp_point() - u.ee_pos
    assert fc["target_xy_cm"] == pytest.approx(100 * np.hypot(d[0], d[1]), abs=0.1)
    assert fc["above_target_cm"] == pytest.approx(-100 * d[2], abs=0.1)
    assert info["ev.close_step"] == fc["frame"] and 0 < fc["frame"] <= u.frame
    assert info["ev.close_xy_mm"] == round(10 * fc["target_xy_cm"])
    # a miss across: it points at the object whose direction from the target is nearest in angle,
    # within TOWARD_DEG (here the one it closed beside, unless another lies in the same direction)
    t = u.objects[key_of(u.target)].grasp_point()[:2]
    miss = u.ee_pos[:2] - t
    gaps = {}
    for n in u.scene_names:
        if n != u.target:
            v = u.objects[key_of(n)].grasp_point()[:2] - t
            gaps[n] = np.degrees(np.arccos(miss @ v / np.linalg.norm(miss) / np.linalg.norm(v)))
    assert fc["toward"] == min(gaps, key=gaps.get) and gaps[fc["toward"]] <= TOWARD_DEG
    assert 0 < fc["toward_chance"] < 1
    chance_pm = round(1000 * fc["toward_chance"])
    assert (info["ev.close_toward"], info["ev.close_toward_chance_pm"]) == (1, chance_pm)
    # opening and closing again, now on the target, does not rewrite the episode's first close
    _drive_to(env, u.objects[key_of(u.target)].grasp_point())
    for _ in range(4):
        *_, info = env.step(np.array([0, 0, 0, 0, 0, 0, 0.0], np.float32))
    assert u.held is not None and u.held.entry.name == u.target
    assert info["ev.close_on_target"] == 0 and u.first_close is fc


def test_miss_direction_names_the_object_a_miss_points_at_and_the_chance_of_it():
    names = ["a", "b"]
    right_and_up = [[0.10, 0.0], [0.0, 0.10]]  # at 0 and 90 degrees from the target
    cones = 2 * (2 * TOWARD_DEG) / 360  # two disjoint cones of +-TOWARD_DEG
    name, chance = miss_direction([0.02, 0.001], right_and_up, names)
    assert name == "a" and chance == pytest.approx(cones, abs=2e-3)
    assert miss_direction([-0.003, 0.03], right_and_up, names)[0] == "b"
    assert miss_direction([-0.02, -0.02], right_and_up, names) == ("", pytest.approx(cones, abs=2e-3))
    # overlapping cones count once; the nearer in angle wins
    close_pair = [[0.10, 0.0], [0.10, 0.0176]]  # 0 and 10 degrees
    name, chance = miss_direction([0.05, 0.011], close_pair, names)
    assert name == "b" and chance == pytest.approx((2 * TOWARD_DEG + 10) / 360, abs=2e-3)
    assert miss_direction([0.02, 0.0], [], []) == ("", 0.0)
