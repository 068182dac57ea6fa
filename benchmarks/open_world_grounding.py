"""Open-World visual grounding with and without vision-language co-training (paper Sec. 4.4,
Table "visual grounding": OneTwoVLA 8% vs OneTwoVLA-VL 73%).

Robot demonstrations pick up objects of the catalogue's ``seen_robot`` split only; the synthetic
vision-language data (``onetwovla-synth-vl``) also shows the ``seen_vl_only`` objects; ``unseen``
objects appear in neither. Both methods are the same tiny OneTwoVLA recipe; OneTwoVLA-VL draws
``vl_ratio`` of each batch from the synthetic data. Evaluation puts the target in each split in
turn (distractors from ``seen_robot``), on held-out seeds. The task file
(``recipes/task/grounding_open_world.yaml``) gives the object tokens where the prefix names them
(``object_mentions``) and the near-field features; ``--override object_mentions=false`` runs
without the first.

    MUJOCO_GL=egl .venv/bin/python benchmarks/open_world_grounding.py --root runs/open_world \\
        --episodes 300 --vl-samples 4000 --train-minutes 12 --eval-episodes 20 [--override KEY=VALUE]

Prints two markdown tables, written with their JSON to --root: end-to-end success (the target
lifted; with the episodes whose first close of the gripper was nearest the target, the action's
choice of object whether or not the grasp held) and reasoning grounding (the first reasoning names
the target, ``open_world_reasoning.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import onetwovla.cli
from onetwovla.cli._jobs import run_jobs
from onetwovla.eval.report import first_close_text

SPLITS = ("seen_robot", "seen_vl_only", "unseen")
METHODS = ("onetwovla", "onetwovla_vl")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default="runs/open_world")
    ap.add_argument("--episodes", type=int, default=300, help="robot demonstrations (seen_robot targets)")
    ap.add_argument("--vl-samples", type=int, default=4000, help="synthetic images (the paper: 16,000)")
    ap.add_argument(
        "--grounding-fraction",
        type=float,
        default=1.0,
        help="share of grounding images (paper: 0.375; all of them by default on a CPU)",
    )
    ap.add_argument("--vl-ratio", type=float, default=0.3)
    ap.add_argument("--steps", type=int, default=50_000, help="at most this many optimizer steps per method")
    ap.add_argument(
        "--train-minutes",
        type=float,
        default=12.0,
        help="wall time of each training run (the step count is sized to it)",
    )
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument(
        "--grounding-pred-reasoning",
        type=float,
        default=0.5,
        help="P([BOR] + reasoning) in robot grounding intervals, the same for both methods",
    )
    ap.add_argument(
        "--override",
        action="append",
        default=[],
        help="a recipe override for both methods' training and evaluation (repeatable): object_names=true",
    )
    ap.add_argument("--parallel", type=int, default=2)
    ap.add_argument("--skip-train", action="store_true")
    args = ap.parse_args()
    root = Path(args.root).resolve()
    py = sys.executable
    cli = Path(onetwovla.cli.__file__).parent  # run the CLI files (Hydra finds ../recipes next to them)
    robot, vl = root / "data" / "robot", root / "data" / "vl"
    logs = root / "logs"

    if not (robot / "collect.json").exists() or not (robot / "meta" / "info.json").exists():
        run_jobs(
            [
                [
                    py,
                    str(cli / "collect.py"),
                    "task=GroundingOpenWorld",
                    f"episodes={args.episodes}",
                    f"root={robot}",
                    "seed=0",
                    "workers=2",
                ]
            ],
            [logs / "collect.log"],
            1,
            "collection",
        )
    if not (vl / "meta.json").exists() or len(list(vl.glob("shard-*.jsonl"))) == 0:
        run_jobs(
            [
                [
                    py,
                    str(cli / "synth_vl.py"),
                    f"root={vl}",
                    f"num_samples={args.vl_samples}",
                    f"grounding_fraction={args.grounding_fraction}",
                    "seed=0",
                ]
            ],
            [logs / "synth_vl.log"],
            1,
            "vision-language synthesis",
        )

    common = [
        "task=grounding_open_world",
        f"root={root}",
        "threads=1",
        f"+sample.supervision.grounding_pred_reasoning={args.grounding_pred_reasoning}",
        *args.override,
    ]
    data = {
        "onetwovla": [f"task.dataset={robot}"],  # the trainer reads the VL shards directly
        "onetwovla_vl": [f"task.dataset={robot}", f"method.vl.data={vl}", f"sample.vl_ratio={args.vl_ratio}"],
    }
    budget = args.train_minutes * 60
    if not args.skip_train:
        run_jobs(
            [
                [
                    py,
                    str(cli / "train.py"),
                    *common,
                    f"method={m}",
                    *data[m],
                    f"train.steps={args.steps}",
                    f"train.time_budget_s={budget}",
                    f"train.time_limit_s={budget * 1.1}",
                ]
                for m in METHODS
            ],
            [logs / f"train_{m}.log" for m in METHODS],
            args.parallel,
            "training",
        )

    # one split at a time, both methods side by side, each report in its own folder
    for split in SPLITS:
        run_jobs(
            [
                [
                    py,
                    str(cli / "evaluate.py"),
                    *common,
                    f"method={m}",
                    *data[m],
                    f"eval.episodes={args.eval_episodes}",
                    "eval.videos=0",
                    f"eval.out_dir={root / 'eval' / m / split}",
                    f"+task.eval_env_kwargs.target_splits=[{split}]",
                ]
                for m in METHODS
            ],
            [logs / f"eval_{m}_{split}.log" for m in METHODS],
            args.parallel,
            "evaluation",
        )

    table: dict = {}
    for m in METHODS:
        for split in SPLITS:
            rep = json.loads((root / "eval" / m / split / "report.json").read_text())
            s = rep["summaries"][m]["GroundingOpenWorld"]
            eps = rep["episodes"][m]["GroundingOpenWorld"]
            # a failed episode either lifted another object (the task's wrong_object failure) or
            # lifted nothing before the step limit
            s["wrong_object"] = sum(1 for e in eps if not e["success"] and e["failures"] > 0)
            table.setdefault(m, {})[split] = s
    lines = ["| method | seen in robot data | seen only in VL data | unseen |", "|---|---|---|---|"]
    for m in METHODS:
        cells = []
        for split in SPLITS:
            s = table[m][split]
            cells.append(
                f"{s['successes']}/{s['episodes']} ({100 * s['success_rate']:.0f}%; "
                f"{s['wrong_object']} wrong object; {first_close_text(s, detail=True)})"
            )
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    md = "\n".join(lines)
    (root / "open_world.md").write_text(md + "\n")
    (root / "open_world.json").write_text(json.dumps(table, indent=1, default=str))
    print("end-to-end success (target lifted):\n" + md)
    runs = [f"--run={m}={root / 'grounding_open_world' / m}" for m in METHODS]
    probe = [
        py,
        str(Path(__file__).parent / "open_world_reasoning.py"),
        *runs,
        "--scenes=100",
        f"--out={root / 'open_world_reasoning.json'}",
    ]
    run_jobs([probe], [logs / "reasoning_probe.log"], 1, "reasoning probe")
    from open_world_reasoning import markdown  # the script next to this one

    probe_table = markdown(json.loads((root / "open_world_reasoning.json").read_text()))
    (root / "open_world_reasoning.md").write_text(probe_table + "\n")
    print("first reasoning names the target:\n" + probe_table)


if __name__ == "__main__":
    main()
