"""The dual-system's reasoning time is System Two's busy time within the episode."""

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


@pytest.mark.parametrize(
    "latency_s,call_every,calls,busy_s",
    [
        (3.0, 5, 1, 2.0),  # the call made at step 0 would run to 3 s; the episode ends at 2 s
        (0.2, 10, 4, 0.8),  # calls at steps 0, 10, 20, 30, each answered after 4 steps
    ],
)
def test_system_two_time_counts_within_the_episode(latency_s, call_every, calls, busy_s):
    torch.set_num_threads(1)
    env = gym.make("onetwovla/GroundingSingle-v0", render_cameras=False)
    layout = StateLayout(
        max_objects=env.unwrapped.num_objects,
        object_dim=env.observation_space["objects"].shape[1],
        action_horizon=4,
        ensemble_slots=1,
        dual_system=True,
    )
    # one call in flight at a time; the episodes end at 40 steps (2 s)
    latency = LatencyModel(reason_base_s=latency_s, reason_per_token_s=0.0)
    policy = DualSystemPolicy(
        FakeBackend(),
        FakeBackend(chunk_value=0.0),
        PolicyConfig(method="dual_system", latency=latency),
        layout,
        DualSystemConfig(call_every=call_every),
    )
    cfg = EvalConfig(
        task="GroundingSingle", episodes=2, num_envs=1, max_steps=40, videos=0, timing="parallel"
    )
    summary, results = evaluate(policy, layout, cfg)
    for r in results:
        assert r.steps == 40 and r.num_reasoning == calls
        assert r.reasoning_time_s == pytest.approx(busy_s, rel=1e-5)
    assert summary["reasoning_time_share"] == pytest.approx(busy_s / 2.0, rel=1e-5)
