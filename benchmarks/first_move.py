"""The first move of trained policies: how far the gripper travels across towards the first
object it must grasp, against how far that object's grasp point lies from the start pose.

Closed loop, the evaluator's path: each held-out episode runs with the policy acting until
control step ``--frame`` (then it is cut short). Per run: the median horizontal offset from the
start pose to the object's grasp point, the median horizontal distance travelled, the gain (the
least-squares factor ``g`` of ``moved ~ g * offset``: 1 when the policy goes where the object is,
0 when it stays), the tracking (the same factor for both taken about their means over the
episodes: 1 when the move follows the object from episode to episode, 0 when it is one mean move
whatever the placement), and how far across from the grasp point the gripper is at ``--frame``
(median, and how many within the gripper's 2.2 cm capture range).

    MUJOCO_GL=egl python benchmarks/first_move.py RUN [RUN ...] [--task TomatoEgg] [--object oil]
        [--frame 14] [--episodes 20] [--env key=value ...] [--seed-base 1000000] [--seed 0]
        [--out-dir benchmarks/results]

``RUN`` is ``method=path`` (``onetwovla=runs/x/tomato_egg/onetwovla``, ``flat=...``). On TomatoEgg
the oil bottle stands 2-6 cm across from the start pose and is grasped at control step 10-13 of
an expert's episode (after the 4 still frames of the start's reasoning interval), so the first
move is short and mostly downward: a policy that reads the bottle's row poorly comes down beside
it. Writes ``first_move.md`` under ``--out-dir``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gymnasium as gym  # noqa: E402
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

CAPTURE_M = 0.022


class FirstMove(gym.Wrapper):
    """Records the start pose, the object's grasp point and the gripper at ``frame``; ends there."""

    def __init__(self, env, key: str, frame: int):
        super().__init__(env)
        self.key, self.frame = key, int(frame)
        self.record: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self, **kw):
        out = super().reset(**kw)
        u = self.unwrapped
        if self.key not in u.objects:
            raise ValueError(f"{u.task_id}: no object {self.key!r} (objects: {sorted(u.objects)})")
        self.start = u.ee_pos[:2].copy()
        self.target = u.objects[self.key].grasp_point()[:2].copy()
        self.record = None
        return out

    def step(self, action):
        obs, reward, term, trunc, info = super().step(action)
        u = self.unwrapped
        if u.frame >= self.frame and self.record is None:
            self.record = (self.target - self.start, u.ee_pos[:2] - self.start)
            trunc = True
        return obs, reward, term, trunc, info


def first_moves(run: str, method: str, task: str, key: str, frame: int, seeds: list[int], env: dict):
    """``(offset, moved)``: (episodes, 2) arrays in metres (an episode that ended before ``frame``
    is left out)."""
    policy, layout = load_policy(run, method, task)
    wrappers: list[FirstMove] = []

    def wrap(e):
        wrappers.append(FirstMove(e, key, frame))
        return wrappers[-1]

    rows = []
    for w in policy_episodes(policy, layout, task, seeds, wrap, env_kwargs=env):
        if w.record is not None:
            rows.append(w.record)
    if not rows:
        raise RuntimeError(f"{run}: no episode reached control step {frame}")
    offset, moved = (np.asarray(x) for x in zip(*rows))
    return offset, moved


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="method=path (run or checkpoint folder)")
    p.add_argument("--task", default="TomatoEgg")
    p.add_argument("--object", default="oil", help="the env's key of the object grasped first")
    p.add_argument("--frame", type=int, default=14, help="control step the gripper is measured at")
    p.add_argument("--episodes", type=int, default=20)
    add_episode_args(p)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    try:
        env = key_values(args.env)
        runs = labelled_runs(p, args.runs, "method=RUN")
    except ValueError as e:
        p.error(str(e))
    seeds = [args.seed_base + i for i in range(args.episodes)]
    rep = Report("first_move", args.out_dir)
    rep.add(
        *header_lines("The first move towards the first object (closed loop)"),
        "",
        f"- task {args.task}, object {args.object!r}, measured at control step {args.frame}; env "
        f"{env or 'defaults'}; held-out seeds {seeds[0]}..{seeds[-1]}",
    )
    rows = []
    for method, run in runs:
        torch.manual_seed(args.seed)
        offset, moved = first_moves(run, method, args.task, args.object, args.frame, seeds, env)
        gain = float((offset * moved).sum() / max(1e-12, (offset * offset).sum()))
        do, dm = offset - offset.mean(0), moved - moved.mean(0)
        tracking = float((do * dm).sum() / max(1e-12, (do * do).sum()))
        left = np.linalg.norm(offset - moved, axis=1)
        rows.append(
            [
                method,
                run,
                len(offset),
                f"{100 * np.median(np.linalg.norm(offset, axis=1)):.1f}",
                f"{100 * np.median(np.linalg.norm(moved, axis=1)):.1f}",
                f"{gain:.2f}",
                f"{tracking:.2f}",
                f"{100 * np.median(left):.1f}",
                f"{int((left < CAPTURE_M).sum())}/{len(left)}",
            ]
        )
    rep.table(
        [
            "method",
            "run",
            "episodes",
            "offset to the grasp point (cm, median)",
            "moved across (cm, median)",
            "gain",
            "tracking",
            f"left across at step {args.frame} (cm, median)",
            "within 2.2 cm",
        ],
        rows,
    )
    rep.write()


if __name__ == "__main__":
    main()
