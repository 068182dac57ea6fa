import gymnasium as gym
import numpy as np
import pytest

from onetwovla.eval import EpisodeEvents, EpisodeResult, markdown_table, summarize, write_report
from onetwovla.eval.report import first_close_text
from onetwovla.eval.video import annotate, write_mp4


class Scripted(gym.Env):
    """Emits a fixed list of events, one list per step."""

    observation_space = gym.spaces.Box(0, 1, (1,))
    action_space = gym.spaces.Box(0, 1, (1,))

    def __init__(self, script):
        self.script = script

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {"events": [], "success": False, "reference_type": "spatial"}

    def step(self, action):
        evs = self.script[self.t]
        self.t += 1
        return (
            np.zeros(1, np.float32),
            0.0,
            False,
            False,
            {"events": evs, "success": self.t == len(self.script)},
        )


def test_episode_events_counts_failures_recoveries_and_interactions():
    script = [
        [{"type": "failure"}],
        [{"type": "failure"}],  # the retry missed too: one more error, the same streak
        [{"type": "human_said", "kind": "request"}],
        [{"type": "robot_said"}],
        [{"type": "human_said", "kind": "answer"}],
        [{"type": "subtask_done"}, {"type": "request_done"}],
        [{"type": "failure"}],
    ]
    env = EpisodeEvents(Scripted(script))
    _, info = env.reset()
    assert info["ev.reference_type"] == 1  # "spatial"
    for _ in script:
        *_, info = env.step(np.zeros(1))
    c = {k: int(v) for k, v in info.items() if k.startswith("ev.")}
    assert c == {
        "ev.success": 1,
        "ev.subtasks": 1,
        "ev.failures": 3,
        "ev.recovered": 2,
        "ev.error_streaks": 2,
        "ev.streaks_recovered": 1,
        "ev.interactions": 1,
        "ev.requests_followed": 1,
        "ev.questions": 1,
        "ev.answers": 1,
        "ev.reference_type": 1,
        "ev.close_target_mm": -1,
        "ev.close_on_target": -1,
        "ev.close_step": -1,
        "ev.close_xy_mm": -1,
        "ev.close_above_mm": 0,
        "ev.close_toward": -1,
        "ev.close_toward_chance_pm": -1,
    }


def _r(success, **kw):
    return EpisodeResult(task="T", seed=0, success=success, steps=100, **kw)


def test_summary_metrics_and_table(tmp_path):
    rs = [
        _r(
            True,
            failures=1,
            recovered=1,
            error_streaks=1,
            streaks_recovered=1,
            interactions=1,
            interactions_handled=1,
            num_reasoning=4,
            reasoning_time_s=2.0,
            completion_time_s=10.0,
            reference_type="name",
            first_close_cm=0.9,
            first_close_on_target=True,
            first_close_step=20,
            first_close_xy_cm=0.5,
            first_close_above_cm=0.7,
        ),
        _r(
            False,
            failures=3,
            recovered=0,
            error_streaks=1,
            interactions=1,
            interactions_followed=1,
            num_reasoning=2,
            reasoning_time_s=1.0,
            completion_time_s=10.0,
            reference_type="spatial",
            first_close_cm=6.5,
            first_close_on_target=False,
            first_close_step=31,
            first_close_xy_cm=6.1,
            first_close_above_cm=-2.3,
            first_close_toward=True,
            first_close_toward_chance=0.42,
        ),
        _r(True, completion_time_s=6.0, reference_type="name"),
    ]
    s = summarize(rs)
    assert s["success_rate"] == pytest.approx(2 / 3)
    assert (s["errors_recovered"], s["errors_injected"], s["recovery_rate"]) == (1, 4, 0.25)
    assert (s["streaks_recovered"], s["error_streaks"], s["streak_recovery_rate"]) == (1, 2, 0.5)
    assert (s["interactions_handled"], s["interactions"], s["interactions_followed"]) == (1, 2, 1)
    assert s["reasoning_calls_per_episode"] == 2.0
    assert s["reasoning_time_share"] == pytest.approx(3.0 / 26.0)
    assert s["completion_time_s_success"] == pytest.approx(8.0)
    assert s["grounding"] == {
        "name": {"episodes": 2, "success_rate": 1.0, "first_close_on_target": 1},
        "spatial": {"episodes": 1, "success_rate": 0.0, "first_close_on_target": 0},
    }
    # the third episode never closed its gripper: it counts in no median
    assert s["first_close"] == {
        "episodes_closed": 2,
        "on_target": 1,
        "median_target_cm": pytest.approx(3.7),
        "median_target_xy_cm": pytest.approx(3.3),
        "median_above_target_cm": pytest.approx(-0.8),
        "median_step": pytest.approx(25.5),
        # the first close, 0.5 cm across, has no direction; the second was nearest another object
        "beside_target": 0,
        "toward_other": 0,
        "toward_other_chance": 0,
    }
    table = markdown_table({"onetwovla": {"T": s}, "flat": {"T": summarize(rs[:1])}})
    assert (
        "| T | onetwovla | 2/3 (67%; 95% CI 21-94%) | 1/4 (1/2 streaks) | 1/2 (1 followed) | 2.0 | 12% | 8.0 "
        "| name 100%, spatial 0%; first close nearest the target 1/3 (median 3.7 cm from it) |" in table
    )
    assert first_close_text(s, detail=True) == (
        "first close nearest the target 1/3 (median 3.7 cm from it: 3.3 across, -0.8 above; step 25.5)"
    )
    # closes nearest the target and more than 1 cm across: counted, with the chance summed over
    # them (what misses in random directions would score)
    more = [
        _r(
            False,
            reference_type="name",
            first_close_cm=3.0,
            first_close_on_target=True,
            first_close_toward=t,
            first_close_toward_chance=c,
        )
        for t, c in ((True, 0.3), (False, 0.2))
    ]
    s2 = summarize(rs + more)
    fc = s2["first_close"]
    assert (fc["beside_target"], fc["toward_other"], fc["toward_other_chance"]) == (2, 1, pytest.approx(0.5))
    assert first_close_text(s2, detail=True).endswith(
        "; 1 of 2 beside the target toward another object (0.5 by chance)"
    )
    paths = write_report(tmp_path, {"onetwovla": {"T": s}}, {"onetwovla": {"T": rs}})
    assert all(p.is_file() for p in paths.values())
    with pytest.raises(ValueError, match="no episodes"):
        summarize([])


def test_first_close_is_reported_for_grounding_tasks_only():
    hotpot = summarize([_r(True), _r(False)])
    assert "first_close" not in hotpot and "first close" not in markdown_table({"m": {"T": hotpot}})
    never = summarize([_r(False, reference_type="name"), _r(False, reference_type="name")])
    assert never["first_close"] == {
        "episodes_closed": 0,
        "on_target": 0,
        "median_target_cm": None,
        "median_target_xy_cm": None,
        "median_above_target_cm": None,
        "median_step": None,
        "beside_target": 0,
        "toward_other": 0,
        "toward_other_chance": 0,
    }
    # an env that reports the distance only (no step, no split): the medians it lacks stay None
    older = summarize([_r(False, reference_type="name", first_close_cm=2.0, first_close_on_target=True)])
    assert older["first_close"]["median_target_cm"] == 2.0 and older["first_close"]["median_step"] is None
    assert "| name 0%; first close nearest the target 0/2 |" in markdown_table({"m": {"T": never}})


def test_episode_events_keep_the_first_close_of_the_episode():
    script = [
        [
            {"type": "closed_empty"},
            {
                "type": "first_close",
                "frame": 1,
                "target_cm": 4.26,
                "target_xy_cm": 4.1,
                "above_target_cm": -1.16,
                "on_target": False,
                "toward": "eggplant",
                "toward_chance": 0.3814,
            },
        ],
        [{"type": "grasped"}],
    ]
    keys = ("ev.close_target_mm", "ev.close_on_target", "ev.close_step", "ev.close_xy_mm")
    keys += ("ev.close_above_mm", "ev.close_toward", "ev.close_toward_chance_pm")
    env = EpisodeEvents(Scripted(script))
    _, info = env.reset()
    assert tuple(info[k] for k in keys) == (-1, -1, -1, -1, 0, -1, -1)
    *_, info = env.step(np.zeros(1))
    assert tuple(info[k] for k in keys) == (43, 0, 1, 41, -12, 1, 381)
    *_, info = env.step(np.zeros(1))
    assert tuple(info[k] for k in keys) == (43, 0, 1, 41, -12, 1, 381)
    env.reset()
    assert tuple(env.c[k] for k in keys) == (-1, -1, -1, -1, 0, -1, -1)
    # a close within MISS_XY_CM across has no direction: those two stay -1; a miss pointing at no
    # other object reads 0
    for toward, want in ((None, (-1, -1)), ("", (0, 250))):
        ev = {**script[0][1], "target_xy_cm": 0.4 if toward is None else 3.0}
        ev.update(toward=toward, toward_chance=None if toward is None else 0.25)
        env = EpisodeEvents(Scripted([[ev]]))
        env.reset()
        *_, info = env.step(np.zeros(1))
        assert (info["ev.close_toward"], info["ev.close_toward_chance_pm"]) == want


def test_false_finishes_are_failed_episodes_that_claimed_done():
    rs = [_r(True, claimed_finished=True), _r(False, claimed_finished=True), _r(False), _r(False)]
    s = summarize(rs)
    assert s["false_finishes"] == 1
    assert "| T | onetwovla | 1/4 (25%; 95% CI 5-70%; 1 stopped on a false finish) |" in markdown_table(
        {"onetwovla": {"T": s}}
    )
    assert "false finish" not in markdown_table({"onetwovla": {"T": summarize(rs[2:])}})


def test_steps_in_place_counts_the_trailing_hold_and_hover():
    from onetwovla.eval.episodes import steps_in_place
    from onetwovla.policy.layout import STAY_M

    rng = np.random.default_rng(0)
    path = np.zeros((30, 7))
    path[:10, 0] = np.linspace(-0.2, -0.05, 10)  # ten rows on the way in, then in place at the origin
    assert steps_in_place(path) == 19
    # a hover that never leaves STAY_M around the last row stays in place
    hover = path.copy()
    hover[10:, :3] += rng.uniform(-0.4, 0.4, (20, 3)) * STAY_M / np.sqrt(3)
    assert steps_in_place(hover) == 19
    # the fingers closing 3 mm two rows before the end break the run there
    grip = path.copy()
    grip[-2:, 6] = -0.003
    assert steps_in_place(grip) == 1
    assert steps_in_place(path[:1]) == 0 and steps_in_place(np.zeros((5, 7))) == 4
    moved_last = path.copy()
    moved_last[-1, 0] = 0.02
    assert steps_in_place(moved_last) == 0


def test_stalls_are_failed_episodes_that_ended_standing_still_without_a_finish():
    from onetwovla.eval.episodes import STALL_STEPS

    rs = [
        _r(False, still_at_end=STALL_STEPS),  # a stall
        _r(False, still_at_end=STALL_STEPS - 1),  # stood still, but not long enough
        _r(True, still_at_end=STALL_STEPS + 5),  # succeeded
        _r(False, still_at_end=STALL_STEPS + 5, claimed_finished=True),  # a false finish instead
    ]
    assert [r.stalled for r in rs] == [True, False, False, False]
    s = summarize(rs)
    assert (s["stalls"], s["false_finishes"]) == (1, 1)
    assert "1/4 (25%; 95% CI 5-70%; 1 stopped on a false finish; 1 stalled) |" in markdown_table(
        {"onetwovla": {"T": s}}
    )
    assert "stalled" not in markdown_table({"onetwovla": {"T": summarize(rs[1:3])}})


def test_annotated_frames_make_an_mp4(tmp_path):
    img = np.zeros((16, 16, 3), np.uint8)
    frame = annotate(
        [img, img], 3, 1, "Scene description: a pot.\nNow I need to: dip the beef.", "Which one?"
    )
    assert frame.shape[1] == 96 and frame.shape[0] % 2 == 0 and frame.dtype == np.uint8
    assert frame[48:].max() > 0  # text was drawn
    import imageio.v3 as iio

    path = write_mp4(tmp_path / "v.mp4", [frame] * 5, fps=20)
    assert iio.imread(path, plugin="pyav").shape[0] == 5


def test_wilson_interval_known_values():
    from onetwovla.eval.report import wilson_interval

    # published Wilson score intervals (95%)
    assert wilson_interval(10, 20) == pytest.approx((0.2993, 0.7007), abs=1e-4)
    assert wilson_interval(2, 3) == pytest.approx((0.2077, 0.9385), abs=1e-4)
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-4)
    lo, hi = wilson_interval(20, 20)
    assert hi == 1.0 and lo == pytest.approx(0.8389, abs=1e-4)
    with pytest.raises(ValueError, match="n > 0"):
        wilson_interval(0, 0)
