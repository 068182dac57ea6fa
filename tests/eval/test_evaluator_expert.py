"""The evaluator driven by the scripted expert reports the expert's own success on the same seeds."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import onetwovla.envs  # noqa: F401
from onetwovla.envs.rollout import run_expert
from onetwovla.eval import EvalConfig, evaluate
from onetwovla.eval.episodes import STALL_STEPS
from onetwovla.eval.expert import ExpertDriven, NullPolicy
from onetwovla.policy import StateLayout
from onetwovla.policy import layout as L

pytestmark = pytest.mark.slow


@pytest.mark.parametrize(
    "task,kwargs",
    [("GroundingSingle", {}), ("Hotpot", {"misalign_prob": 1.0}), ("Hotpot", {"interaction": True})],
)
def test_evaluator_matches_expert_success(task, kwargs, tmp_path):
    torch.set_num_threads(1)
    cfg = EvalConfig(task=task, episodes=4, num_envs=2, env_kwargs=kwargs, videos=1)
    env = gym.make(cfg.env_id, **kwargs)
    direct = [run_expert(env, seed=s).success for s in cfg.seeds]
    layout = StateLayout(
        max_objects=env.unwrapped.num_objects, object_dim=env.observation_space["objects"].shape[1]
    )
    summary, results = evaluate(
        NullPolicy(), layout, cfg, out_dir=tmp_path, name="expert", wrappers=[ExpertDriven]
    )
    assert [r.seed for r in results] == cfg.seeds
    assert [r.success for r in results] == direct
    assert summary["success_rate"] == pytest.approx(sum(direct) / len(direct))
    assert summary["success_rate"] >= 0.75
    assert not any(r.claimed_finished for r in results) and summary["false_finishes"] == 0
    # the expert never stops for long: at most its pause at the last reasoning point
    assert summary["stalls"] == 0 and all(r.still_at_end < STALL_STEPS for r in results)
    if task == "GroundingSingle":  # the first-close counters travel through the collector
        assert summary["first_close"]["on_target"] == summary["first_close"]["episodes_closed"] == 4
        assert all(r.first_close_cm < 3.2 for r in results)
        assert all(0 < r.first_close_step < r.steps and r.first_close_xy_cm < 2.2 for r in results)
        assert all(abs(r.first_close_above_cm) < 2.2 for r in results)
        # a direction only for a close more than MISS_XY_CM (1 cm) across
        for r in results:
            if r.first_close_toward is None:
                assert r.first_close_xy_cm <= 1.0 and r.first_close_toward_chance is None
            else:
                assert r.first_close_xy_cm >= 1.0 and 0 < r.first_close_toward_chance < 1
    if kwargs.get("interaction"):  # the human asks, the robot asks back, the human answers
        assert all((r.interactions, r.questions, r.answers) == (1, 1, 1) for r in results if r.success)
    elif task == "Hotpot":
        assert summary["errors_injected"] >= 4 and summary["recovery_rate"] >= 0.75
        # the streak counters travel through the collector too: each miss opens one at most
        assert 1 <= summary["error_streaks"] <= summary["errors_injected"]
        assert summary["streaks_recovered"] <= summary["error_streaks"]
        assert all(r.subtasks >= 3 for r in results if r.success)
    assert results[0].video and (tmp_path / "videos").is_dir()
    # the policy reads no camera, so only the recorded episode is rendered: its frames have content
    import imageio.v3 as iio

    first = iio.imread(results[0].video, index=0, plugin="pyav")
    assert first[: 3 * 64].std() > 5  # the upscaled camera views above the text panel


class ClaimsFinished(NullPolicy):
    """Writes the adaptive policy's "R said the task is done" flag, as it would after such reasoning."""

    def forward(self, td):
        td.set(L.FINISHED, torch.ones(td.batch_size, dtype=torch.bool))
        return super().forward(td)


def test_evaluator_reads_the_policy_finished_flag():
    """Each episode records whether the policy had declared the task done when it ended; the
    summary counts the failed ones among them as false finishes."""
    torch.set_num_threads(1)
    cfg = EvalConfig(task="GroundingSingle", episodes=2, num_envs=1)
    env = gym.make(cfg.env_id)
    layout = StateLayout(
        max_objects=env.unwrapped.num_objects, object_dim=env.observation_space["objects"].shape[1]
    )
    summary, results = evaluate(ClaimsFinished(), layout, cfg, wrappers=[ExpertDriven])
    assert [r.claimed_finished for r in results] == [True, True]
    assert summary["false_finishes"] == sum(not r.success for r in results)


class MovesThenHolds(NullPolicy):
    """Moves the end effector for ``moves`` steps of each episode, then holds it and the fingers
    where they are (the adaptive policy's hold action) for the rest."""

    def __init__(self, moves: int) -> None:
        super().__init__()
        self.moves = moves
        self.t = {}

    def forward(self, td):
        proprio = td.get(L.OBS_PROPRIO).float().reshape(-1, 7)
        seeds = td.get("episode_seed").reshape(-1).tolist()
        action = torch.zeros(len(seeds), 7)
        action[:, -1] = proprio[:, L.PROPRIO_GRIPPER]
        for i, seed in enumerate(seeds):
            self.t[seed] = self.t.get(seed, 0) + 1
            if self.t[seed] <= self.moves:
                action[i, 0] = 0.03  # forward, 3 cm per step
        td.set("action", action.reshape(*td.batch_size, 7))
        return td


@pytest.mark.parametrize("moves", [0, 10])
def test_evaluator_counts_the_still_steps_at_an_episodes_end(moves):
    """A policy that stops moving ends each episode with that many steps in place: a stall."""
    torch.set_num_threads(1)
    cfg = EvalConfig(task="GroundingSingle", episodes=2, num_envs=2, max_steps=60, videos=0)
    env = gym.make(cfg.env_id)
    layout = StateLayout(
        max_objects=env.unwrapped.num_objects, object_dim=env.observation_space["objects"].shape[1]
    )
    summary, results = evaluate(MovesThenHolds(moves), layout, cfg)
    assert [(r.success, r.steps) for r in results] == [(False, 60), (False, 60)]
    for r in results:  # the arm may trail its last command by a step
        assert 60 - moves - 2 <= r.still_at_end <= 60 - moves + 1
    assert summary["stalls"] == 2 and all(r.stalled for r in results)


def test_expert_driven_records_the_actions_it_executes():
    env = ExpertDriven(gym.make("onetwovla/Hotpot-v0", render_cameras=False))
    env.reset(seed=3)
    proprio = [env.step(np.zeros(7, np.float32))[0]["proprio"] for _ in range(5)]
    assert len(env.actions) == 5
    # the ee position moved by the recorded actions, not by the zero actions passed in
    assert np.abs(np.asarray(env.actions)[:, :3]).sum() > 0
    assert not np.allclose(proprio[0][:3], proprio[-1][:3])
    env.reset(seed=4)
    assert env.actions == []
