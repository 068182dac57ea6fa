"""Where a trained OneTwoVLA decides to reason, with the scripted expert driving the robot.

The env runs held-out seeds with the expert's own actions; the policy is called every step as in
deployment (it decides, reasons and acts on its own schedule, its state evolves), and every
decision it takes is filed under the reasoning point of the simulator whose window it falls in
(the ``PAUSE`` frames the expert holds still after a point: episode start, a completed subtask, a
detected failure, an interaction turn), or under "acting" when it falls in none. Per kind of
point: how many points had a decision in their window (the episode's last point usually has
none), at how many the policy decided ``[BOR]`` at least once in the window (at the start the
first reasoning is forced; this counts the decision head's own choice), and the mean over points
of the highest ``[BOR]`` probability in the window; for "acting", the share of decisions that
were ``[BOR]`` (reasoning where the annotation does not) and their mean probability.

    MUJOCO_GL=egl python benchmarks/decision_points.py RUN [RUN ...] [--task Hotpot] [--episodes 6]
        [--env food_miss_prob=1.0] [--seed-base 1000000] [--seed 0] [--out-dir benchmarks/results]

``RUN`` is a OneTwoVLA run or checkpoint folder; ``--env key=value`` (repeatable) passes env
constructor arguments (``food_miss_prob=1.0`` makes every first ingredient grasp of Hotpot miss,
as ``hotpot_regrasp``'s evaluation does). Writes ``decision_points.md`` under ``--out-dir``.
"""

from __future__ import annotations

import argparse
import collections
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
    load_policy,
    policy_episodes,
)


def decisions_by_point(
    run: str, task: str, seeds: list[int], env_kwargs: dict
) -> dict[str, list[tuple[int, float]]]:
    """``{kind: [(decided BOR?, P(BOR)), ...]}`` on expert-driven episodes: one entry per reasoning
    point of that kind (BOR decided at least once in its window, the window's highest P(BOR)), and
    under ``"acting"`` one per decision outside every window."""
    from onetwovla.data import keys
    from onetwovla.envs.experts import PAUSE
    from onetwovla.eval.expert import ExpertDriven

    policy, layout = load_policy(run, "onetwovla", task)
    backend = policy.backend
    decide = backend.decide
    driven: list[ExpertDriven] = []
    taken: list[tuple[int, int, float]] = []  # (frame, decision, P(BOR))

    def recording_decide(cache):
        d = decide(cache)
        with torch.no_grad():
            p = torch.softmax(backend.model.decision_logits(cache).float(), -1)[:, 1]
        taken.append((len(driven[0].actions), int(d[0]), float(p[0])))
        return d

    def wrap(env):
        driven[:] = [ExpertDriven(env)]
        taken.clear()
        return driven[0]

    out: dict[str, list[tuple[int, float]]] = collections.defaultdict(list)
    backend.decide = recording_decide
    try:
        for ep in policy_episodes(policy, layout, task, seeds, wrap, env_kwargs=env_kwargs):
            points = [(int(p["frame"]), p["kind"]) for p in ep.unwrapped.reasoning_points]
            windows: dict[int, list[tuple[int, float]]] = {i: [] for i in range(len(points))}
            for frame, d, p in taken:
                inside = [i for i, (f, _) in enumerate(points) if f <= frame < f + PAUSE]
                if inside:
                    windows[inside[-1]].append((int(d == keys.BOR), p))
                else:
                    out["acting"].append((int(d == keys.BOR), p))
            for i, (_, kind) in enumerate(points):
                if windows[i]:  # a point whose window holds no decision (the episode ended) is left out
                    out[kind].append((max(d for d, _ in windows[i]), max(p for _, p in windows[i])))
    finally:
        backend.decide = decide
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="OneTwoVLA run or checkpoint folders")
    p.add_argument("--task", default="Hotpot")
    p.add_argument("--episodes", type=int, default=6)
    add_episode_args(p)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    try:
        env = key_values(args.env)
    except ValueError as e:
        p.error(str(e))
    seeds = [args.seed_base + i for i in range(args.episodes)]
    rep = Report("decision_points", args.out_dir)
    rep.add(
        *header_lines("Decisions at the simulator's reasoning points (expert-driven)"),
        "",
        f"- task {args.task}, env {env or 'defaults'}, held-out seeds {seeds[0]}..{seeds[-1]}; "
        "the scripted expert drives the robot, the policy decides on its own schedule",
        "",
        "| run | where | points (acting: decisions) | [BOR] decided | mean highest P([BOR]) (acting: mean) |",
        "|---|---|---|---|---|",
    )
    for run in args.runs:
        torch.manual_seed(args.seed)
        by_kind = decisions_by_point(run, args.task, seeds, env)
        for kind in sorted(by_kind, key=lambda k: (k == "acting", k)):
            d = np.asarray(by_kind[kind])
            rep.add(f"| {run} | {kind} | {len(d)} | {int(d[:, 0].sum())} | {d[:, 1].mean():.2f} |")
    rep.write()


if __name__ == "__main__":
    main()
