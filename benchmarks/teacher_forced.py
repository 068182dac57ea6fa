"""Action precision of trained policies with the scripted expert driving the robot (teacher forcing).

The env runs a held-out seed with the expert's own actions; the policy is called every step as in
deployment (it reasons and acts on its own schedule, its state evolves), and each action chunk it
proposes is compared with the expert's next ``H`` actions: the error is the distance between the
end points of the two chunks' summed position deltas, and the gripper disagreement is the share of
the chunk's steps whose width target is on the other side of half open from the expert's (closing
where the expert keeps open, or the reverse). The robot's states never leave the expert's
distribution, so differences between policies here are differences in what they predict, not in
what their own mistakes lead to.

    MUJOCO_GL=egl python benchmarks/teacher_forced.py RUN [RUN ...] [--task Hotpot] [--episodes 4]
        [--seed-base 1000000] [--env key=value ...] [--position-shift 0] [--seed 0] [--threads 1]
        [--out-dir benchmarks/results]

``RUN`` is ``method=path``: a run or checkpoint folder and its method (``onetwovla``, ``flat``), e.g.
``onetwovla=runs/long/hotpot/onetwovla``; ``dual_system=RUN`` scores System One (with ``--reasoner``,
System Two's run, answering on its own schedule). ``--position-shift N`` moves the action tokens' rotary
positions by N (a probe of how much a model leans on positions). Writes ``teacher_forced.md``
under ``--out-dir``.

``--env`` passes env constructor arguments (``--env misalign_prob=1.0``: every first strainer
grasp on Hotpot misses). Where the expert misses a grasp (the simulator's ``failure_active``), a
second table splits the chunks by phase: ``retry`` (proposed after the miss and before the next
grasp that holds) and ``other``, each with the median ratio of the proposed chunk's horizontal
move to the expert's over the chunks whose expert end point moves at least 1 cm across (1: the
policy re-aligns as far as the expert; below 1, it falls short).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import (  # noqa: E402
    Report,
    add_episode_args,
    header_lines,
    key_values,
    labelled_runs,
    load_policy,
    policy_episodes,
)

MIN_MOVE_M = 0.01
"""Expert chunks that move less than this horizontally get no horizontal-move ratio."""


def horizontal_reach(end: np.ndarray, expert_end: np.ndarray) -> float:
    """The proposed chunk's horizontal move over the expert's (end points of the summed position
    deltas); NaN where the expert moves less than ``MIN_MOVE_M``."""
    moved = float(np.hypot(*expert_end[:2]))
    return float(np.hypot(*end[:2])) / moved if moved >= MIN_MOVE_M else float("nan")


def chunk_errors(
    run: str,
    method: str,
    task: str,
    seeds: list[int],
    shift: int = 0,
    reasoner: str | None = None,
    env: dict | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """End-point errors (m) of every chunk the policy proposes along expert-driven episodes (envs
    built with ``env``), each chunk's share of steps whose gripper target disagrees with the
    expert's about open/closed, whether it was proposed in a retry (after a missed grasp, before
    the next one that holds), and the ratio of its horizontal move to the expert's (NaN where the
    expert's moves less than 1 cm; ``reasoner``: System Two's run folder for
    ``method="dual_system"``)."""
    from onetwovla.envs.base import MAX_WIDTH
    from onetwovla.eval.expert import ExpertDriven

    policy, layout = load_policy(run, method, task, reasoner)
    backend = policy.backend
    act, horizon = backend.act, backend.action_horizon
    expert: list[ExpertDriven] = []
    proposed: list[tuple[int, np.ndarray, np.ndarray, bool]] = []  # (step, end point, gripper, retry)

    def recording_act(cache, state):
        if shift:
            cache = dataclasses.replace(cache, next_pos=cache.next_pos + shift)
        chunk = act(cache, state)
        c = chunk[0].numpy()
        retry = bool(getattr(expert[0].unwrapped, "failure_active", False))
        proposed.append((len(expert[0].actions), c[:, :3].sum(0), c[:, -1].copy(), retry))
        return chunk

    def wrap(env):
        expert[:] = [ExpertDriven(env)]
        proposed.clear()
        return expert[0]

    backend.act = recording_act
    errors: list[float] = []
    gripper: list[float] = []
    retries: list[bool] = []
    reach: list[float] = []
    half = MAX_WIDTH / 2
    try:
        for driven in policy_episodes(policy, layout, task, seeds, wrap, env_kwargs=env):
            done = np.asarray(driven.actions)
            for t, end, width, retry in proposed:
                if t + horizon <= len(done):
                    ref = done[t : t + horizon]
                    ref_end = ref[:, :3].sum(0)
                    errors.append(float(np.linalg.norm(end - ref_end)))
                    gripper.append(float(np.mean((width < half) != (ref[:, -1] < half))))
                    retries.append(retry)
                    reach.append(horizontal_reach(end, ref_end))
    finally:
        backend.act = act
    return np.asarray(errors), np.asarray(gripper), np.asarray(retries, bool), np.asarray(reach)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="method=path (run or checkpoint folder)")
    p.add_argument("--task", default="Hotpot")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--position-shift", type=int, default=0)
    p.add_argument("--reasoner", default=None, help="System Two's run folder for dual_system=RUN")
    add_episode_args(p)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    seeds = [args.seed_base + i for i in range(args.episodes)]
    env = key_values(args.env)
    rep = Report("teacher_forced", args.out_dir)
    rep.add(
        *header_lines("Teacher-forced action precision"),
        "",
        f"- task {args.task}, held-out seeds {seeds[0]}..{seeds[-1]}, the scripted expert drives the robot;"
        f" action-token position shift {args.position_shift}; env {env or 'the default'}",
        "",
        "| method | run | chunks | median error (cm) | mean (cm) | 90th percentile (cm)"
        " | gripper disagreement |",
        "|---|---|---|---|---|---|---|",
    )
    phases = []
    for method, run in labelled_runs(p, args.runs, "method=path"):
        torch.manual_seed(args.seed)  # the flow noise: every run draws the same
        e, g, retry, reach = chunk_errors(
            run, method, args.task, seeds, args.position_shift, args.reasoner, env
        )
        e = e * 100
        stats = f"{np.median(e):.2f} | {e.mean():.2f} | {np.percentile(e, 90):.2f} | {100 * g.mean():.1f}%"
        rep.add(f"| {method} | {run} | {len(e)} | {stats} |")
        if retry.any():
            for name, m in (("retry", retry), ("other", ~retry)):
                r = reach[m & ~np.isnan(reach)]
                ratio = f"{np.median(r):.2f} ({len(r)})" if len(r) else "-"
                phases.append(
                    f"| {method} | {run} | {name} | {int(m.sum())} | {np.median(e[m]):.2f}"
                    f" | {100 * g[m].mean():.1f}% | {ratio} |"
                )
    if phases:
        rep.add(
            "",
            "By phase (retry: after a missed grasp, before the next grasp that holds); horizontal move:"
            " the median ratio of the proposed chunk's horizontal move to the expert's, over the chunks"
            " whose expert move is at least 1 cm (how many):",
            "",
            "| method | run | phase | chunks | median error (cm) | gripper disagreement | horizontal move |",
            "|---|---|---|---|---|---|---|",
            *phases,
        )
    rep.write()


if __name__ == "__main__":
    main()
