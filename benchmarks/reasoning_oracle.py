"""Closed-loop success of a trained OneTwoVLA with its own reasoning, with the simulator's reasoning
(an oracle), and with the oracle's location words swapped: how much of a policy's shortfall comes
from what it reasons and how much from how its actions read the reasoning.

Modes (each on the same held-out seeds, the flow noise seeded per episode):

* ``generated``: the policy as deployed (Algorithm 1: its own decisions and reasoning);
* ``oracle``: the decision is ``[BOR]`` exactly when the simulator has marked a new reasoning point
  (episode start, a completed subtask, ...; the kinds in ``--kinds``) and the reasoning is that
  point's content, the annotation the demonstrations were labelled with;
* ``swapped``: as ``oracle``, with the location words of the text exchanged (top-left <->
  bottom-right, top-right <-> bottom-left, left <-> right): a policy whose actions follow the
  observation ignores them, one that follows the text goes where the words say;
* ``flat``: a flat run (``flat=RUN``) for reference.

Besides success it counts grasps and empty closes and reports the median horizontal distance
between the gripper and the nearest graspable object's grasp point at the first close of each
episode (the env attaches an object within 2.2 cm).

    MUJOCO_GL=egl python benchmarks/reasoning_oracle.py onetwovla=RUN [flat=RUN] [--task Hotpot]
        [--episodes 20] [--modes generated,oracle,swapped] [--kinds start,subtask] [--seed-base 1000000]
        [--env key=value ...]

The default ``--kinds`` leave out ``failure`` points: a policy trained without failures in its
data has never seen a failure reasoning. Writes ``reasoning_oracle.md`` under ``--out-dir``.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import RESULTS_DIR, Report, header_lines, key_values, load_policy, policy_episodes  # noqa: E402

SWAPS = {
    "top-left": "bottom-right",
    "bottom-right": "top-left",
    "top-right": "bottom-left",
    "bottom-left": "top-right",
    "left": "right",
    "right": "left",
}
_SWAP_RE = re.compile(r"\b(" + "|".join(sorted(map(re.escape, SWAPS), key=len, reverse=True)) + r")\b")


def swap_locations(text: str) -> str:
    """Exchange the location words of ``text`` (longest match first, so "top-left" is one word)."""
    return _SWAP_RE.sub(lambda m: SWAPS[m.group(0)], text)


class GraspProbe(gym.Wrapper):
    """Records, at every gripper close, the offset from the gripper to the nearest free graspable
    object's grasp point and whether the close grasped something."""

    def __init__(self, env):
        super().__init__(env)
        self.closes: list[tuple[bool, np.ndarray]] = []

    def step(self, action):
        out = super().step(action)
        u = self.env.unwrapped
        for ev in out[-1].get("events", []):
            if ev["type"] == "grasped" and u.held is not None:
                self.closes.append((True, u.held.grasp_point() - u.ee_pos))
            elif ev["type"] == "closed_empty":
                free = [
                    o.grasp_point() - u.ee_pos
                    for o in u.objects.values()
                    if o.active and o.spec.graspable and o.container is None
                ]
                if free:
                    self.closes.append((False, min(free, key=np.linalg.norm)))
        return out


class OracleReasoning:
    """Replaces a backend's decision and reasoning with the simulator's reasoning points."""

    def __init__(self, backend, kinds: tuple[str, ...], swap: bool = False):
        self.kinds, self.swap = kinds, swap
        self._decide = backend.decide  # the backend's own, before it is replaced
        self.env: gym.Env | None = None
        self.used = 0

    def points(self) -> list[dict]:
        return [p for p in self.env.unwrapped.reasoning_points if p["kind"] in self.kinds]

    def decide(self, cache) -> torch.Tensor:
        from onetwovla.data import keys

        d = self._decide(cache)  # its shape and dtype; the values are replaced
        d[:] = keys.BOR if len(self.points()) > self.used else keys.BOA
        return d

    def reason(self, cache):
        pts = self.points()
        self.used = len(pts)
        text = pts[-1]["content"].render()
        text = swap_locations(text) if self.swap else text
        return [text], [len(text.split())]


def run_mode(
    run: str,
    method: str,
    mode: str,
    task: str,
    seeds: list[int],
    kinds: tuple[str, ...],
    env: dict | None = None,
) -> dict:
    policy, layout = load_policy(run, method, task)
    backend = policy.backend
    oracle = None
    if mode in ("oracle", "swapped"):
        oracle = OracleReasoning(backend, kinds, swap=mode == "swapped")
        backend.decide, backend.reason = oracle.decide, oracle.reason

    def wrap(env):
        probe = GraspProbe(env)
        if oracle is not None:
            oracle.env, oracle.used = probe, 0
        return probe

    success, grasps, empty, first = 0, 0, 0, []
    for probe in policy_episodes(policy, layout, task, seeds, wrap, seed_torch=True, env_kwargs=env):
        success += int(bool(probe.unwrapped.success))
        grasps += sum(ok for ok, _ in probe.closes)
        empty += sum(not ok for ok, _ in probe.closes)
        if probe.closes:
            first.append(float(np.hypot(*probe.closes[0][1][:2])))
    return {
        "success": success,
        "episodes": len(seeds),
        "grasps": grasps,
        "empty": empty,
        "first_close_cm": 100 * float(np.median(first)) if first else float("nan"),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="onetwovla=RUN and optionally flat=RUN")
    p.add_argument("--task", default="Hotpot")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed-base", type=int, default=1_000_000)
    p.add_argument("--modes", default="generated,oracle,swapped")
    p.add_argument("--kinds", default="start,subtask", help="reasoning points the oracle answers at")
    p.add_argument("--env", action="append", default=[], help="env switch key=value (repeatable)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    args = p.parse_args()
    try:
        env = key_values(args.env)
    except ValueError as e:
        p.error(str(e))
    torch.set_num_threads(args.threads)
    seeds = [args.seed_base + i for i in range(args.episodes)]
    kinds = tuple(k for k in args.kinds.split(",") if k)
    rep = Report("reasoning_oracle", args.out_dir)
    rep.add(
        *header_lines("Closed loop with the policy's own reasoning vs the simulator's"),
        "",
        f"- task {args.task}, held-out seeds {seeds[0]}..{seeds[-1]}; "
        f"oracle reasoning points: {', '.join(kinds)}; env switches {env or 'none'}",
        "",
        "| method | run | reasoning | success | grasps | empty closes | first close, median xy offset (cm) |",
        "|---|---|---|---|---|---|---|",
    )
    for spec in args.runs:
        method, sep, run = spec.partition("=")
        if not sep or method not in ("onetwovla", "flat"):
            p.error(f"run {spec!r}: expected onetwovla=PATH or flat=PATH")
        modes = ["flat"] if method == "flat" else [m for m in args.modes.split(",") if m]
        for mode in modes:
            if mode not in ("generated", "oracle", "swapped", "flat"):
                p.error(f"unknown mode {mode!r}")
            r = run_mode(run, method, mode, args.task, seeds, kinds, env)
            rep.add(
                f"| {method} | {run} | {mode} | {r['success']}/{r['episodes']} | {r['grasps']} "
                f"| {r['empty']} | {r['first_close_cm']:.1f} |"
            )
    rep.write()


if __name__ == "__main__":
    main()
