"""The dual-system's reasoning share counts System Two's time within the episode only."""

import sys
from pathlib import Path

import gymnasium as gym
import pytest
import torch

import onetwovla.envs  # noqa: F401
from onetwovla.eval import EvalConfig, evaluate
from onetwovla.policy import DualSystemConfig, DualSystemPolicy, LatencyModel, PolicyConfig, StateLayout

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "policy"))
from fake_backend import FakeBackend  # noqa: E402


def test_a_call_running_past_the_end_counts_up_to_the_end():
    torch.set_num_threads(1)
    env = gym.make("onetwovla/GroundingSingle-v0", render_cameras=False)
    layout = StateLayout(
        max_objects=env.unwrapped.num_objects,
        object_dim=env.observation_space["objects"].shape[1],
        action_horizon=4,
        ensemble_slots=1,
        dual_system=True,
    )
    # one call in flight at a time; each answer takes 3 s (60 steps) and the episodes end at 40 steps
    latency = LatencyModel(reason_base_s=3.0, reason_per_token_s=0.0)
    policy = DualSystemPolicy(
        FakeBackend(),
        FakeBackend(chunk_value=0.0),
        PolicyConfig(method="dual_system", latency=latency),
        layout,
        DualSystemConfig(call_every=5),
    )
    cfg = EvalConfig(
        task="GroundingSingle", episodes=2, num_envs=1, max_steps=40, videos=0, timing="parallel"
    )
    summary, results = evaluate(policy, layout, cfg)
    for r in results:
        assert r.steps == 40 and r.num_reasoning == 1  # the first call's answer never arrives
        # the call made at step 0 would run to 3 s; the episode ends at 2 s
        assert r.reasoning_time_s == pytest.approx(2.0)
    assert summary["reasoning_time_share"] == pytest.approx(1.0)
