"""Which object rows a trained policy's actions follow: the current ones or the reference snapshot.

OneTwoVLA's prefix holds the observation twice: the current object rows and the rows of the
latest reasoning step (the reference frame, Sec. 3.1). Between two reasoning steps an object the
robot is about to grasp usually stays where the reference shows it, so in the demonstrations the
reference rows predict the grasp as well as the current ones. Where it moves before the grasp (a
food that slides as the gripper comes down, then a regrasp), only the current rows are right.

For the acting frames of a dataset's held-out episodes, built as training samples, this moves
objects by ``--shift`` metres along x (the position column and the gripper-relative
``grasp_dx``): every visible object in the current rows, every one in the reference rows, the
object grasped next alone (current rows), and every other object alone (current rows); and reads
how far the end point of the predicted chunk (its summed position deltas, the flow integrated
from zero noise) moves along x, as a fraction of the shift. A policy that tracks the objects
moves with the current rows and not with the reference (a model without a reference frame, the
flat baseline, gets the other three). Frames are
split by phase: ``approach`` while nothing is held (``far``; ``above``, the gripper within 5 cm
horizontally of the next grasp point and at least 3 cm above it; ``at the object``, lower) and
``carry`` (an object held); frames with nothing held and nothing grasped later in the episode are
``nothing to grasp``. The object grasped next is read off the episode (the row held next);
moving it alone, or every other row alone, tells which rows the approach follows. No simulator.

    python benchmarks/reference_sensitivity.py label=RUN [label=RUN ...] --dataset DIR
        [--task hotpot_regrasp] [--override key=value ...] [--split val] [--shift 0.035]
        [--max-frames 1024] [--out-dir benchmarks/results]
"""

from __future__ import annotations

import argparse
import logging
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

VARIANTS = ("current", "reference", "target", "others")
PHASES = ("approach, far", "approach, above", "approach, at the object", "carry", "nothing to grasp")
NEAR = 0.05  # metres: the gripper within this horizontal distance of the next grasp point ...
ABOVE = 0.03  # ... and at least this high above it ("above"), or lower ("at the object")


def _shifted(
    rows: torch.Tensor, shift: float, columns: tuple[int, ...], which: torch.Tensor | None = None
) -> torch.Tensor:
    """``rows`` (B, K, D) with ``shift`` added to ``columns`` of the visible rows (of those where
    ``which``, (B, K) bool, holds); hidden rows stay all zero."""
    out = rows.clone()
    moved = rows[..., 1] > 0.5
    if which is not None:
        moved = moved & which
    for c in columns:
        out[..., c] = out[..., c] + shift * moved.to(rows.dtype)
    return out


def next_grasped(src, held_column: int) -> np.ndarray:
    """(N,) for every frame of ``src``: the object row the robot holds next (at this frame or
    later in its episode), -1 where it holds nothing again."""
    held = src.objects[..., held_column] > 0.5  # (N, K)
    out = np.full(len(held), -1, np.int64)
    for s, e in src.bounds:
        nxt = -1
        for t in range(e - 1, s - 1, -1):
            if held[t].any():
                nxt = int(held[t].argmax())
            out[t] = nxt
    return out


def responses(
    run: str, dataset: str, task: str, overrides: list[str], split: str, shift: float, max_frames: int
):
    """``{(phase, variant): [end-point x response / shift, ...]}`` and the number of frames per phase."""
    from onetwovla.data import keys
    from onetwovla.data.supervision import Case
    from onetwovla.envs.base import OBJECT_COLUMNS

    model, src, sampler = run_on_dataset(run, dataset, task, overrides, split)
    # a model without a reference frame (the flat baseline) answers the other three
    variants = VARIANTS if model.config.use_reference else tuple(v for v in VARIANTS if v != "reference")
    acting = [
        s + t
        for ann, (s, _) in zip(src.annotations, src.bounds)
        for iv in ann.intervals
        if not iv.is_reasoning
        for t in range(iv.start, iv.end)
    ]
    col = {name: i for i, name in enumerate(OBJECT_COLUMNS)}
    target = next_grasped(src, col["held"])
    rng = np.random.default_rng(0)
    rows = np.sort(rng.choice(np.asarray(acting, np.int64), size=min(max_frames, len(acting)), replace=False))
    columns = (col["x"], col["grasp_dx"])
    acting_cases = {Case.ACT.value, Case.ACT_FRESH.value, Case.ACT_STALE.value, Case.FLAT.value}
    out: dict[tuple[str, str], list[float]] = {}

    def end_x(td) -> np.ndarray:
        with torch.no_grad():
            cache = model.encode_prefix(td)
            state = td[keys.STATE]
            noise = torch.zeros(state.shape[0], model.config.action_horizon, model.config.action_dim)
            chunk = model.sample_actions(cache, state, noise=noise)
        return chunk[:, :, 0].sum(1).numpy()

    for i in range(0, len(rows), 64):
        chunk_rows = rows[i : i + 64]
        batch = sampler.build(chunk_rows)
        keep = (
            torch.as_tensor([c in acting_cases for c in batch[keys.CASE].tolist()]) & batch[keys.ACTION_MASK]
        )
        if not bool(keep.any()):
            continue
        batch = batch[keep]
        tgt = torch.as_tensor(target[chunk_rows[keep.numpy()]])
        obj = batch[keys.OBJECTS]
        visible = obj[..., 1] > 0.5
        carrying = (obj[..., col["held"]] > 0.5).any(-1)
        reach = torch.linalg.vector_norm(obj[..., col["grasp_dx"] : col["grasp_dx"] + 2], dim=-1)
        has_target = (tgt >= 0) & ~carrying
        t_idx = tgt.clamp_min(0)
        ar = torch.arange(len(tgt))
        t_visible = visible[ar, t_idx] & has_target
        near = (reach[ar, t_idx] < NEAR).numpy()
        above = (-obj[ar, t_idx, col["grasp_dz"]] >= ABOVE).numpy()  # grasp_d = grasp point - gripper
        approach = np.where(
            near, np.where(above, "approach, above", "approach, at the object"), "approach, far"
        )
        phase = np.where(
            carrying.numpy(), "carry", np.where(has_target.numpy(), approach, "nothing to grasp")
        )
        one = torch.nn.functional.one_hot(t_idx, obj.shape[1]).bool() & t_visible[:, None]
        base = end_x(batch)
        for variant in variants:
            td = batch.clone()
            if variant == "current":
                td[keys.OBJECTS] = _shifted(obj, shift, columns)
            elif variant == "reference":
                td[keys.REF_OBJECTS] = _shifted(td[keys.REF_OBJECTS], shift, columns)
            elif variant == "target":
                td[keys.OBJECTS] = _shifted(obj, shift, columns, one)
            else:  # "others": every visible row but the target's
                td[keys.OBJECTS] = _shifted(obj, shift, columns, ~one)
            resp = (end_x(td) - base) / shift
            for j, (ph, r) in enumerate(zip(phase, resp)):
                if variant in ("target", "others") and not bool(t_visible[j]):
                    continue  # no visible object grasped next: nothing to tell apart
                out.setdefault((str(ph), variant), []).append(float(r))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_dataset_args(p)
    p.add_argument("--shift", type=float, default=0.035, help="metres along x")
    p.add_argument("--max-frames", type=int, default=1024)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    import torchrl  # noqa: F401  (it sets its logger's level when imported)

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its buffers' INFO lines
    rep = Report("reference_sensitivity", args.out_dir)
    rep.add(
        *header_lines("Which object rows the actions follow: current or reference"),
        "",
        f"- dataset {args.dataset} ({args.split} episodes, acting frames, at most {args.max_frames}), recipe "
        f"task {args.task}, overrides {args.override or 'none'}; every visible object moved "
        f"{100 * args.shift:.1f} cm along x; the chunk end point's x response as a fraction of the "
        "shift, mean (median)",
        "",
        "| run | phase | frames | every current row moved | every reference row moved "
        "| the object grasped next moved (frames) | every other current row moved |",
        "|---|---|---|---|---|---|---|",
    )
    for label, run in labelled_runs(p, args.runs):
        res = responses(run, args.dataset, args.task, args.override, args.split, args.shift, args.max_frames)
        for phase in PHASES:
            vals = [res.get((phase, v), []) for v in VARIANTS]
            if not vals[0]:
                continue
            cells = [f"{np.mean(v):.2f} ({np.median(v):.2f})" if v else "-" for v in vals]
            cells[2] += f" ({len(vals[2])})"
            rep.add(f"| {label} | {phase} | {len(vals[0])} | " + " | ".join(cells) + " |")
    rep.write()


if __name__ == "__main__":
    main()
