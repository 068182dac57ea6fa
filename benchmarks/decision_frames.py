"""The decision head on a dataset's own frames: P([BOR]) around each reasoning interval.

For every reasoning interval of the held-out episodes (the run's validation split; ``--split
train`` for the training episodes) the frames just before it (acting: the reasoning in force is
still the old one and the target is ``[BOA]``) and the frames inside it are built as training
samples, with the supervision cases drawn as in training, and the trained model's P([BOR]) is
averaged per kind of interval and per case: inside the interval with the old reasoning in the
prefix (``REASON`` and ``ACT_STALE``: the decision should be ``[BOR]``) and with the updated one
(``ACT_FRESH``: ``[BOA]``). A decision head that tells the moment apart shows a low value before
and a high one inside; one that cannot see what changed shows the same middling value on both
sides. Seconds per run, no simulator.

    python benchmarks/decision_frames.py label=RUN [label=RUN ...] --dataset DIR [--task hotpot_regrasp]
        [--override key=value ...] [--split val] [--before 4] [--repeats 4] [--out-dir benchmarks/results]

``--task``/``--override`` rebuild the run's sampler from the recipes (the task file's supervision
rules and any ``sample.*`` the run was trained with); the held-out episodes follow the seed in the
run's ``train_config.json``. Kinds: ``question`` and ``intervention``
from the interval's interaction fields, ``failure`` where the updated scene description states a
failure (the tasks phrase it "But I ..."), ``subtask`` otherwise. The first interval of an
episode (the forced first reasoning) is left out.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import (  # noqa: E402
    RESULTS_DIR,
    Report,
    add_run_dataset_args,
    header_lines,
    labelled_runs,
    run_on_dataset,
)

FAILURE_MARK = "But I "  # how the tasks' scene descriptions state a failure (envs/tasks/*.py)
GROUPS = {"REASON": "stale", "ACT_STALE": "stale", "ACT_FRESH": "fresh", "ACT": "before"}


def interval_kind(iv) -> str:
    """``question``, ``intervention``, ``failure`` or ``subtask`` for a reasoning interval."""
    if iv.question is not None:
        return "question"
    if iv.intervention is not None:
        return "intervention"
    scene = iv.updated.scene if iv.updated is not None else ""
    return "failure" if FAILURE_MARK in (scene or "") else "subtask"


def frames_around(annotations, bounds, before: int) -> dict[tuple[str, str], list[int]]:
    """``{(kind, "before" | "inside"): [storage rows]}`` over every reasoning interval but each
    episode's first; rows index the frames of a source laid out as ``bounds``."""
    rows: dict[tuple[str, str], list[int]] = collections.defaultdict(list)
    for ann, (s, _) in zip(annotations, bounds):
        for k, iv in enumerate(ann.intervals):
            if k == 0 or not iv.is_reasoning:
                continue
            kind = interval_kind(iv)
            rows[(kind, "inside")] += [s + t for t in range(iv.start, iv.end)]
            rows[(kind, "before")] += [s + t for t in range(max(0, iv.start - before), iv.start)]
    return rows


def p_bor_by_case(
    run: str, dataset: str, task: str, overrides: list[str], split: str, before: int, repeats: int
):
    """``{(kind, group): [P(BOR), ...]}`` with group ``before`` / ``stale`` / ``fresh``, and the
    number of intervals per kind."""
    from onetwovla.data import keys
    from onetwovla.data.supervision import Case

    model, src, sampler = run_on_dataset(run, dataset, task, overrides, split)
    rows = frames_around(src.annotations, src.bounds, before)
    out: dict[tuple[str, str], list[float]] = collections.defaultdict(list)
    for (kind, _), rr in sorted(rows.items()):
        rr = np.repeat(np.asarray(rr, np.int64), repeats)
        for i in range(0, len(rr), 64):
            batch = sampler.build(rr[i : i + 64])
            with torch.no_grad():
                p = torch.softmax(model(batch)["decision_logits"].float(), -1)[:, keys.BOR]
            for case, pb in zip(batch[keys.CASE].tolist(), p.tolist()):
                group = GROUPS.get(Case(case).name)
                if group is not None:
                    out[(kind, group)].append(pb)
    counts = collections.Counter()
    for ann in src.annotations:
        counts.update(interval_kind(iv) for k, iv in enumerate(ann.intervals) if k and iv.is_reasoning)
    return out, counts, len(src.bounds)


def _cell(values: list[float]) -> str:
    return f"{np.mean(values):.2f} (n={len(values)})" if values else "-"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_dataset_args(p)
    p.add_argument("--before", type=int, default=4, help="acting frames before each interval")
    p.add_argument("--repeats", type=int, default=4, help="draws of the supervision case per frame")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rep = Report("decision_frames", args.out_dir)
    rep.add(
        *header_lines("The decision head on the dataset's frames around its reasoning intervals"),
        "",
        f"- dataset {args.dataset} ({args.split} episodes), recipe task {args.task}, overrides "
        f"{args.override or 'none'}; {args.before} acting frames before each interval; mean P([BOR])",
        "",
        "| run | kind | intervals (episodes) | before, old R in force (target [BOA]) "
        "| inside, old R (target [BOR]) | inside, updated R (target [BOA]) |",
        "|---|---|---|---|---|---|",
    )
    for label, run in labelled_runs(p, args.runs):
        res, counts, n_eps = p_bor_by_case(
            run, args.dataset, args.task, args.override, args.split, args.before, args.repeats
        )

        for kind in sorted(counts):
            cells = [_cell(res.get((kind, g), [])) for g in ("before", "stale", "fresh")]
            rep.add(f"| {label} | {kind} | {counts[kind]} ({n_eps}) | " + " | ".join(cells) + " |")
    rep.write()


if __name__ == "__main__":
    main()
