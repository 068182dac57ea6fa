"""Episode-level cost of reasoning: share of control time spent reasoning, completion time against
a flat VLA and against an always-reasoning dual system (paper Sec. 3.1 and Appendix "Deployment").

The reasoning schedule comes from the full long-horizon tasks themselves: held-out seeds of every
task are rolled out by the scripted expert and annotated exactly as the training data are
(``onetwovla.envs.annotate``). OneTwoVLA reasons once per reasoning interval of that annotation
(the decision the model is trained to make; a second call after a human answer), decoding the
interval's updated reasoning plus ``[EOS]``, tokenised with the tokenizer the trainer builds from
that corpus (``onetwovla.train.recipe.build_tokenizer``). This is the cost of a policy that decides
as its training data say, without the noise of a particular checkpoint's decisions.

Costs use :class:`onetwovla.policy.latency.LatencyModel` (the evaluator's latency model): the
paper's RTX 4090 measurements and the measured CPU latencies of the tiny and mid-sized models
(``latency_model_<size>.json`` written by ``latency_table.py``; measured here when missing).

* OneTwoVLA (sequential, as the evaluator's ``timing="sequential"``): the robot stands still while
  it reasons. completion = frames / fps + reasoning time + act waits.
* flat: completion = frames / fps + act waits. Act waits: each query (every ``replan_every`` = 4
  steps, 0.2 s) that takes longer than 0.2 s makes the robot wait for the excess.
* always-reasoning dual system: System Two every ``call_every`` = 20 steps (1 s, the package's
  ``DualSystemConfig``) decodes the reasoning in force. ``sequential``: the robot waits for every
  call (the paper's Fig. 2 comparison); ``parallel``: it keeps acting on the stale command, and
  the staleness (steps between call and answer) is reported instead.

Targets: reasoning share at most 5% (paper: 8.7% and 10.4%), completion at most 1.05x flat.

    .venv/bin/python benchmarks/episode_level.py [--episodes 8] [--tasks Hotpot Cocktail TomatoEgg]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import RESULTS_DIR, Report, header_lines  # noqa: E402

FPS = 20.0
REPLAN_EVERY = 4
SHARE_TARGET = 0.05
COMPLETION_TARGET = 1.05
PAPER_TRIAL_S = (183.0 + 135.0) / 2
"""Mean duration of the two trials the paper reports (Tomato-Egg 183 s, Mountain Fuji 135 s)."""


@dataclass
class Episode:
    task: str
    seed: int
    frames: int
    success: bool
    reason_tokens: list[int]
    """Tokens decoded by each OneTwoVLA reasoning call (reasoning + [EOS])."""
    dual_tokens: list[int]
    """Tokens decoded by each always-reasoning System Two call (every ``call_every`` steps)."""


def collect(tasks: list[str], episodes: int, seed_base: int, call_every: int):
    """Expert rollouts + annotations of held-out seeds; returns (annotations per task, episodes)."""
    import gymnasium as gym

    from onetwovla.envs import env_id
    from onetwovla.envs.annotate import annotate
    from onetwovla.envs.rollout import run_expert

    anns, demos = [], []
    for task in tasks:
        env = gym.make(env_id(task))
        for i in range(episodes):
            seed = seed_base + i
            demo = run_expert(env, seed)
            anns.append(annotate(demo, episode=i))
            demos.append((task, seed, demo.success))
        env.close()
    return anns, demos


def reasoning_texts(ann) -> list[str]:
    """Texts decoded by OneTwoVLA's reasoning calls in one episode: each reasoning interval's
    updated reasoning, and the reasoning after the human's answer where the robot asked."""
    out = []
    for iv in ann.intervals:
        if not iv.is_reasoning or iv.updated is None:
            continue
        out.append(iv.updated.render())
        if iv.question is not None:
            out.append(iv.question.after_answer.render())
    return out


def in_force_text(ann, frame: int) -> str:
    """Reasoning in force at ``frame`` (what an always-reasoning System Two re-derives)."""
    _, iv = ann.interval_at(frame)
    r = iv.updated if iv.is_reasoning and iv.updated is not None else iv.reasoning
    return r.render() if r is not None else ""


def episodes_from(anns, demos, tok, call_every: int) -> list[Episode]:
    def n_tok(text: str) -> int:
        return len(tok.encode(text)) + 1  # + [EOS]

    out = []
    for ann, (task, seed, success) in zip(anns, demos, strict=True):
        dual = [n_tok(in_force_text(ann, f)) for f in range(0, ann.num_frames, call_every)]
        out.append(
            Episode(task, seed, ann.num_frames, success, [n_tok(t) for t in reasoning_texts(ann)], dual)
        )
    return out


def latency_models(sizes: list[str], results_dir: Path):
    from onetwovla.policy.latency import LatencyModel

    models = {"paper (RTX 4090, pi0 size)": (LatencyModel.paper(), "paper")}
    for size in sizes:
        path = results_dir / f"latency_model_{size}.json"
        if path.is_file():
            models[f"{size} (CPU, measured)"] = (LatencyModel.from_json(path), str(path.name))
            continue
        from bench_common import quartiles
        from latency_table import ROWS, measure

        times, _ = measure(size, 3, uncached=False)
        med = {name: quartiles(times[name, True])[1] for name, _, _ in ROWS}
        lat = LatencyModel.fit(
            [(n, med[name]) for name, _, n in ROWS if n], act_s=med["act-20"], flat_s=med["flat"]
        )
        models[f"{size} (CPU, measured now)"] = (lat, "measured in this run (3 rounds)")
    return models


def costs(ep: Episode, lat, call_every: int) -> dict[str, float]:
    run = ep.frames / FPS
    n_queries = math.ceil(ep.frames / REPLAN_EVERY)
    budget = REPLAN_EVERY / FPS
    act_wait = n_queries * max(0.0, lat.act_s - budget)
    flat_wait = n_queries * max(0.0, lat.flat_s - budget)
    reason = sum(lat.reasoning(n) for n in ep.reason_tokens)
    dual = [lat.reasoning(n) for n in ep.dual_tokens]
    ours = run + reason + act_wait
    return {
        "run_s": run,
        "reason_s": reason,
        "ours_s": ours,
        "flat_s": run + flat_wait,
        "dual_seq_s": run + sum(dual) + flat_wait,
        "dual_stale_steps": statistics.mean(max(1, math.ceil(d * FPS)) for d in dual),
        "share": reason / ours,
    }


def evaluator_rows(paths: list[Path]) -> tuple[list[str], list[list[object]]]:
    """Reasoning share and completion time from ``onetwovla-eval`` reports (``report.json``), with
    completion relative to the ``flat`` report of the same task when one is given."""
    per: dict[str, dict[str, dict]] = {}
    for path in paths:
        payload = json.loads(Path(path).read_text())
        for method, tasks in payload.get("summaries", {}).items():
            for task, summary in tasks.items():
                per.setdefault(task, {})[method] = {**summary, "_file": str(path)}
    rows = []
    for task, methods in sorted(per.items()):
        flat = methods.get("flat", {}).get("completion_time_s_success")
        for method, s in methods.items():
            comp = s.get("completion_time_s_success")
            rows.append(
                [
                    task,
                    method,
                    f"{s['successes']}/{s['episodes']}",
                    f"{100 * s['reasoning_time_share']:.1f}%",
                    "-" if comp is None else f"{comp:.1f}",
                    "-" if comp is None or not flat else f"{comp / flat:.3f}x",
                    s["_file"],
                ]
            )
    headers = ["task", "method", "success", "reasoning share", "completion s (successes)", "/ flat", "report"]
    return headers, rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=["Hotpot", "Cocktail", "TomatoEgg"])
    p.add_argument("--episodes", type=int, default=8, help="held-out seeds per task")
    p.add_argument("--sizes", nargs="+", default=["tiny", "mid"], help="measured latency models to use")
    p.add_argument("--call-every", type=int, default=20, help="dual-system System Two period (steps)")
    p.add_argument("--tokenizer", default="phrase", choices=["phrase", "word"])
    p.add_argument("--vocab-size", type=int, default=1024)
    p.add_argument(
        "--reports",
        nargs="*",
        type=Path,
        default=[],
        help="report.json files of onetwovla-eval runs (e.g. with method.policy.latency=<latency json>)",
    )
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out-dir", type=Path, default=None)
    p.add_argument("--tiny", action="store_true", help="smoke mode: one task, 2 episodes, paper latency")
    args = p.parse_args(argv)
    if args.tiny:
        args.tasks, args.episodes, args.sizes = args.tasks[:1], 2, []
    torch.set_num_threads(args.threads)
    logging.getLogger("onetwovla").setLevel(logging.WARNING)

    from onetwovla.eval.evaluator import EVAL_SEED_BASE
    from onetwovla.train.recipe import build_tokenizer, corpus

    rep = Report("episode_level", args.out_dir)
    rep.add(*header_lines("Episode-level cost of reasoning (share of control time, completion time)"))
    anns, demos = collect(args.tasks, args.episodes, EVAL_SEED_BASE, args.call_every)
    tok = build_tokenizer(args.tokenizer, corpus(anns), args.vocab_size)
    eps = episodes_from(anns, demos, tok, args.call_every)
    rep.add(
        f"- episodes: {args.episodes} held-out seeds per task from {EVAL_SEED_BASE}, scripted expert, "
        f"{sum(e.success for e in eps)}/{len(eps)} successful; control at {FPS:.0f} Hz, queries every "
        f"{REPLAN_EVERY} steps; dual system every {args.call_every} steps",
        f"- tokenizer: `{args.tokenizer}` BPE, vocabulary {tok.vocab_size}, built from these episodes' texts "
        "as the trainer builds it",
    )
    rows = []
    for task in args.tasks:
        te = [e for e in eps if e.task == task]
        n_calls = [len(e.reason_tokens) for e in te]
        toks = [n for e in te for n in e.reason_tokens]
        rows.append(
            [
                task,
                f"{statistics.mean(e.frames for e in te) / FPS:.1f}",
                f"{statistics.mean(n_calls):.1f}",
                f"{statistics.mean(toks):.0f} ({min(toks)}-{max(toks)})",
                f"{statistics.mean(n for e in te for n in e.dual_tokens):.0f}",
            ]
        )
    rep.add("", "## Reasoning schedule (per episode)")
    rep.table(
        [
            "task",
            "motion time s",
            "reasoning calls",
            "tokens per call mean (range)",
            "dual-system tokens per call",
        ],
        rows,
    )

    models = latency_models(args.sizes, args.out_dir or RESULTS_DIR)
    rows, verdicts, summary = [], [], {}
    for label, (lat, source) in models.items():
        for task in args.tasks:
            cs = [costs(e, lat, args.call_every) for e in eps if e.task == task]
            tot = {k: sum(c[k] for c in cs) for k in ("reason_s", "ours_s", "flat_s", "dual_seq_s", "run_s")}
            share = tot["reason_s"] / tot["ours_s"]
            vs_flat = tot["ours_s"] / tot["flat_s"]
            vs_dual = tot["ours_s"] / tot["dual_seq_s"]
            stale = statistics.mean(c["dual_stale_steps"] for c in cs)
            # projection: the same calls and tokens over the motion time of the paper's trials
            paper_share = tot["reason_s"] / (tot["reason_s"] + len(cs) * PAPER_TRIAL_S)
            rows.append(
                [
                    label,
                    task,
                    f"{100 * share:.1f}%",
                    f"{vs_flat:.3f}x",
                    f"{vs_dual:.3f}x",
                    " / ".join(f"{tot[k] / len(cs):.1f}" for k in ("ours_s", "flat_s", "dual_seq_s")),
                    f"{stale:.1f}",
                    f"{100 * paper_share:.1f}%",
                ]
            )
            summary.setdefault(label, {})[task] = {
                "share": share,
                "vs_flat": vs_flat,
                "vs_dual_sequential": vs_dual,
                "stale_steps": stale,
                "share_at_paper_duration": paper_share,
                "latency": source,
            }
            ok = share <= SHARE_TARGET and vs_flat <= COMPLETION_TARGET
            verdicts.append(
                f"- {label}, {task}: share {100 * share:.1f}%, {vs_flat:.3f}x flat: "
                f"{'met' if ok else 'MISSED'}"
            )
        rep.add(
            f"- latency model `{label}` ({source}): act {lat.act_s * 1e3:.0f} ms, "
            f"flat {lat.flat_s * 1e3:.0f} ms, "
            f"reasoning {lat.reason_base_s * 1e3:.0f} ms + {lat.reason_per_token_s * 1e3:.2f} ms/token"
        )
    rep.add("", "## Cost per task (totals over episodes)")
    rep.table(
        [
            "latency model",
            "task",
            "reasoning share",
            "OneTwoVLA / flat",
            "OneTwoVLA / dual (sequential)",
            "completion s: ours / flat / dual",
            "dual staleness (steps)",
            f"share at the paper's {PAPER_TRIAL_S:.0f} s trials (projection)",
        ],
        rows,
    )
    rep.add("## Targets (share <= 5%, completion <= 1.05x flat)", "", *verdicts)
    if args.reports:
        rep.add("", "## Evaluator reports of trained policies", "")
        rep.table(*evaluator_rows(args.reports))
    out_dir = rep.out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "episode_level.json").write_text(json.dumps(summary, indent=2))
    _plot(rep, summary)
    rep.write()


def _plot(rep: Report, summary: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    labels = list(summary)
    tasks = sorted({t for v in summary.values() for t in v})
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    w = 0.8 / max(1, len(labels))
    for i, lab in enumerate(labels):
        xs = [j + i * w for j in range(len(tasks))]
        axes[0].bar(xs, [100 * summary[lab][t]["share"] for t in tasks], w, label=lab)
        axes[1].bar(xs, [summary[lab][t]["vs_flat"] for t in tasks], w, label=lab)
    for ax, ylabel, target in (
        (axes[0], "reasoning share of control time (%)", 100 * SHARE_TARGET),
        (axes[1], "completion time / flat", COMPLETION_TARGET),
    ):
        ax.axhline(target, color="k", ls="--", lw=1)
        ax.set_xticks([j + w * (len(labels) - 1) / 2 for j in range(len(tasks))], tasks)
        ax.set_ylabel(ylabel)
    axes[0].set_yscale("log")
    axes[0].yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    axes[1].set_ylim(bottom=0.95)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path = rep.figure_path("share")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    rep.add(f"![episode level]({path.name})")


if __name__ == "__main__":
    main()
