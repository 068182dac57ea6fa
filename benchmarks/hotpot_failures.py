"""Where trained policies fail on Hotpot: each held-out episode filed under the stage it failed at.

The evaluator runs the policy as deployed (TorchRL ``Collector``, Algorithm 1 or the flat
baseline) while a gym wrapper logs the simulator's task state whenever it changes: the
ingredients in the strainer, what the gripper holds, whether the strainer was lifted, the failure
count and the failed ingredient. Each failed episode then gets one stage, the first that applies:

- ``ingredient dropped, not put in``: the gripper let go of an ingredient it carried somewhere
  other than the strainer (a drop on the way, or on its own plate), and it never went in after;
- ``false finish at the lift``: the strainer was held but never lifted, and the policy's
  reasoning had declared the task done (it stood still from then on);
- ``strainer held, not lifted``: the same without that claim;
- ``lifted, not a success``: lifted before the ingredients had cooked, or with the wrong ones;
- ``strainer handle missed``: a grasp closed on nothing at the handle, all ingredients in;
- ``ingredient missed, not recovered``: a grasp closed on nothing at an ingredient that never
  went in afterwards;
- ``other``: anything else (an ingredient never grasped, a drop elsewhere).

Also, over all episodes: missed ingredient grasps and how many of them were recovered (the
ingredient went into the strainer after the miss), ingredients let go of outside the strainer,
false finishes, and where the gripper closed
at each miss relative to the grasp point (the strainer handle's or the ingredient's): the median
horizontal distance and height (the gripper captures within 2.2 cm both ways); and every close on
nothing beside an ingredient, retries included, measured from the ingredient and from its plate's
centre (a retry that returns to the plate rather than to an ingredient that slid off its centre);
and, in the episodes that held the strainer and never lifted it, the highest point the held
strainer reached, from the lift height (a policy that stops just short of it).

    MUJOCO_GL=egl python benchmarks/hotpot_failures.py LABEL=RUN[:METHOD] [...] [--episodes 20]
        [--dataset DIR] [--env key=value] [--policy key=value] [--seed-base 1000000]
        [--torch-seeds 0 1] [--noise-scale S] [--out-dir DIR]

``RUN`` is a run or checkpoint folder, ``METHOD`` ``onetwovla`` (default) or ``flat``;
``--dataset`` excludes that dataset's collection seeds, as ``onetwovla-eval`` does; each of
``--torch-seeds`` (the flow noise, ``onetwovla-eval``'s ``eval.torch_seed``) evaluates the same
held-out env seeds again, and the table sums over them. The policy runs with the method recipe's
``policy`` options; ``--policy key=value`` (repeatable) changes one, e.g. ``gripper_split=null``.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import Report, header_lines, key_values, load_policy, method_backend, method_policy  # noqa: E402

STAGES = (
    "ingredient dropped, not put in",
    "false finish at the lift",
    "strainer held, not lifted",
    "lifted, not a success",
    "strainer handle missed",
    "ingredient missed, not recovered",
    "other",
)


class TaskLog(gym.Wrapper):
    """Logs ``(step, in_strainer, held, lifted, failures, failed_food)`` whenever it changes.

    The evaluator builds one wrapper per env and reuses it over that env's episodes: ``logs``
    (shared by all wrappers) maps each episode's seed to its rows."""

    logs: dict[int, list[tuple]] = {}
    miss_offsets: dict[int, list[tuple[str, float, float]]] = {}
    """Per seed: ``(handle | ingredient, horizontal cm, height cm)`` of the gripper at each miss."""
    empty_closes: dict[int, list[tuple[float, float]]] = {}
    """Per seed, every close on nothing within 7 cm (horizontally) of an ingredient still on its
    plate, retries included: the gripper's horizontal distance (cm) from that ingredient's grasp
    point and from its plate's centre."""
    peak_lift: dict[int, float] = {}
    """Per seed, the highest the strainer rose while held, from the lift height (mm; below < 0)."""

    def reset(self, **kwargs):
        out = super().reset(**kwargs)
        seed = kwargs.get("seed")  # None on the env's first, spec-checking reset
        key = -1 if seed is None else int(seed)
        self._rows = TaskLog.logs.setdefault(key, [])
        self._offsets = TaskLog.miss_offsets.setdefault(key, [])
        self._closes = TaskLog.empty_closes.setdefault(key, [])
        for log in (self._rows, self._offsets, self._closes):
            log.clear()
        TaskLog.peak_lift.pop(key, None)
        self._key = key
        self._t, self._last = 0, None
        return out

    def step(self, action):
        out = super().step(action)
        self._t += 1
        u = self.unwrapped
        row = (
            frozenset(u.in_strainer),
            getattr(u.held, "key", None),
            bool(u.lifted),
            int(u.failures),
            u.failed_food,
        )
        if self._last is not None and row[3] > self._last[3]:  # a miss: where did it close?
            food = u.failed_food
            target = (u.objects["strainer"] if food is None else u.objects[food]).grasp_point()
            d = (u.ee_pos - target) * 100.0
            self._offsets.append(
                ("handle" if food is None else "ingredient", float(np.hypot(*d[:2])), float(d[2]))
            )
        if row[1] == "strainer":
            from onetwovla.envs.tasks.hotpot import STRAINER_LIFT, STRAINER_Z

            z = 1000.0 * float(u.objects["strainer"].pos[2] - STRAINER_Z - STRAINER_LIFT)
            TaskLog.peak_lift[self._key] = max(z, TaskLog.peak_lift.get(self._key, -np.inf))
        if any(ev.get("type") == "closed_empty" for ev in out[-1].get("events", ())):
            self._log_empty_close(u)
        if row != self._last:
            self._rows.append((self._t, *row))
            self._last = row
        return out

    def _log_empty_close(self, u) -> None:
        from onetwovla.envs.tasks.hotpot import INGREDIENTS

        ee = u.ee_pos[:2]
        near = [
            (float(np.hypot(*(ee - u.objects[k].grasp_point()[:2]))), k)
            for k in INGREDIENTS
            if k in u.objects and k not in u.in_strainer
        ]
        if near and min(near)[0] < 0.07:
            d, k = min(near)
            plate = u.objects[f"plate_{k}"].pos[:2]
            self._closes.append((100.0 * d, 100.0 * float(np.hypot(*(ee - plate)))))


def drops(rows: Sequence[tuple]) -> list[tuple[str, int]]:
    """``(ingredient, row index)`` wherever the gripper let go of an ingredient it carried and the
    ingredient did not land in the strainer."""
    out = []
    for i in range(1, len(rows)):
        held = rows[i - 1][2]
        if held not in (None, "strainer") and rows[i][2] != held and held not in rows[i][1]:
            out.append((held, i))
    return out


def classify(rows: Sequence[tuple], success: bool, claimed_finished: bool) -> tuple[str | None, int, int]:
    """``(stage, ingredient misses, of them recovered)`` of one episode's :class:`TaskLog` rows;
    ``stage`` is None for a success."""
    misses, recovered = 0, 0
    handle_miss = False
    prev_failures = 0
    pending: list[tuple[str, int]] = []  # (ingredient, row index of its miss)
    for i, (*_, failures, failed_food) in enumerate(rows):
        if failures > prev_failures:
            if failed_food is None:
                handle_miss = True
            else:
                misses += 1
                pending.append((failed_food, i))
        prev_failures = failures
    for food, i in pending:
        if any(food in r[1] for r in rows[i + 1 :]):
            recovered += 1
    if success:
        return None, misses, recovered
    held_strainer = any(r[2] == "strainer" for r in rows)
    lifted = any(r[3] for r in rows)
    lost = any(not any(food in r[1] for r in rows[i:]) for food, i in drops(rows))
    if lost:
        stage = STAGES[0]
    elif held_strainer and not lifted:
        stage = STAGES[1] if claimed_finished else STAGES[2]
    elif lifted:
        stage = STAGES[3]
    elif handle_miss:
        stage = STAGES[4]
    elif recovered < misses:
        stage = STAGES[5]
    else:
        stage = STAGES[6]
    return stage, misses, recovered


def med(values: Sequence[float]) -> str:
    return f"{np.median(values):.1f}" if len(values) else "-"


def run_one(run: str, method: str, args) -> dict:
    from onetwovla.eval import EvalConfig, evaluate
    from onetwovla.eval.evaluator import collection_seeds

    backend = method_backend(method)
    if args.noise_scale is not None:
        backend["noise_scale"] = args.noise_scale
    policy_cfg = {**method_policy(method), **args.policy}
    policy, layout = load_policy(run, method, "Hotpot", backend=backend, policy=policy_cfg)
    cfg = EvalConfig(
        task="Hotpot",
        episodes=args.episodes,
        seed_base=args.seed_base,
        num_envs=1,
        env_kwargs=args.env,
        videos=0,
        exclude_seeds=collection_seeds(args.dataset) if args.dataset else (),
    )
    out = {s: 0 for s in STAGES}
    out.update(
        episodes=0,
        successes=0,
        misses=0,
        recovered=0,
        false_finishes=0,
        dropped=0,
        per_seed=[],
        offsets=[],
        closes=[],
        short_lifts=[],
    )
    for torch_seed in args.torch_seeds:
        torch.manual_seed(torch_seed)
        TaskLog.logs.clear()
        TaskLog.miss_offsets.clear()
        TaskLog.empty_closes.clear()
        TaskLog.peak_lift.clear()
        _, results = evaluate(policy, layout, cfg, wrappers=[TaskLog])
        out["episodes"] += len(results)
        out["per_seed"].append(sum(r.success for r in results))
        for r in results:
            stage, m, rec = classify(TaskLog.logs[r.seed], r.success, r.claimed_finished)
            out["successes"] += r.success
            out["misses"] += m
            out["recovered"] += rec
            out["false_finishes"] += r.claimed_finished and not r.success
            out["dropped"] += len(drops(TaskLog.logs[r.seed]))
            if stage is not None:
                out[stage] += 1
            if stage in STAGES[1:3]:
                out["short_lifts"].append(TaskLog.peak_lift[r.seed])
            out["offsets"] += TaskLog.miss_offsets.get(r.seed, [])
            out["closes"] += TaskLog.empty_closes.get(r.seed, [])
    return out


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="LABEL=RUN[:METHOD]")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--dataset", default=None, help="exclude this dataset's collection seeds")
    p.add_argument("--env", action="append", default=[], help="env constructor key=value")
    p.add_argument(
        "--policy", action="append", default=[], help="PolicyConfig key=value over the method recipe's"
    )
    p.add_argument("--seed-base", type=int, default=1_000_000)
    p.add_argument("--torch-seeds", type=int, nargs="+", default=[0], help="flow-noise seeds")
    p.add_argument(
        "--noise-scale",
        type=float,
        default=None,
        help="the flow sampler's starting noise (ModelBackend noise_scale; default: the method recipe's)",
    )
    p.add_argument("--out-dir", type=Path, default=None)
    args = p.parse_args(argv)
    try:
        args.env = key_values(args.env)
        args.policy = key_values(args.policy, "--policy")
    except ValueError as e:
        p.error(str(e))
    torch.set_num_threads(1)
    rep = Report("hotpot_failures", args.out_dir)
    rep.add(*header_lines("Hotpot: the stage each failed episode failed at"))
    rows, offset_rows, close_rows, lift_rows = [], [], [], []
    for spec in args.runs:
        label, _, rest = spec.partition("=")
        run, _, method = rest.partition(":")
        if not run:
            raise SystemExit(f"expected LABEL=RUN[:METHOD], got {spec!r}")
        s = run_one(run, method or "onetwovla", args)
        rows.append(
            [
                label,
                f"{s['successes']}/{s['episodes']} ({', '.join(map(str, s['per_seed']))})",
                *(s[k] for k in STAGES),
                f"{s['recovered']}/{s['misses']}",
                s["dropped"],
                s["false_finishes"],
            ]
        )
        rep.add(f"{label}: {run} ({method or 'onetwovla'}) done")
        for kind in ("handle", "ingredient"):
            xy = [o[1] for o in s["offsets"] if o[0] == kind]
            z = [o[2] for o in s["offsets"] if o[0] == kind]
            offset_rows.append([label, kind, len(xy), med(xy), med(z)])
        food = [c[0] for c in s["closes"]]
        plate = [c[1] for c in s["closes"]]
        closer = sum(p < f for f, p in s["closes"])
        close_rows.append([label, len(food), med(food), med(plate), closer])
        short = s["short_lifts"]
        lift_rows.append(
            [label, len(short), med(short), f"{min(short):.1f} to {max(short):.1f}" if short else "-"]
        )
    rep.table(
        [
            "run",
            "success (per torch seed)",
            *STAGES,
            "ingredient misses recovered",
            "ingredients let go outside the strainer",
            "false finishes",
        ],
        rows,
    )
    rep.add("Where the gripper closed at the misses, from the grasp point (median, cm; height + above):")
    rep.table(["run", "missed grasp", "misses", "horizontal", "height"], offset_rows)
    rep.add(
        "Every close on nothing beside an ingredient still on its plate (retries included): the "
        "gripper's horizontal distance from the ingredient's grasp point and from its plate's centre "
        "(median, cm), and how many closes lay nearer the plate's centre than the ingredient:"
    )
    rep.table(
        ["run", "empty closes", "from the ingredient", "from its plate's centre", "nearer the plate"],
        close_rows,
    )
    rep.add(
        "The episodes that held the strainer and never lifted it (the second and third stages): the highest "
        "point the held strainer reached, from the lift height (mm; below is negative):"
    )
    rep.table(["run", "episodes", "median", "range"], lift_rows)
    rep.write()


if __name__ == "__main__":
    main()
