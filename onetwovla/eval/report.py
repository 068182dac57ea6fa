"""Aggregate episode results into the paper's metrics; JSON, markdown table and plots."""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path

from onetwovla.eval.episodes import REFERENCE_TYPES, EpisodeResult


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a success rate (95% for ``z=1.96``): what ``successes`` of ``n``
    episodes say about the policy's rate; it stays inside [0, 1] and is not empty at 0 or n."""
    if n <= 0:
        raise ValueError(f"wilson_interval needs n > 0, got {n}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize(results: Sequence[EpisodeResult]) -> dict:
    """Success rate, recoveries / errors, interactions handled, grounding per reference type,
    reasoning calls and the share of robot time spent reasoning, completion time."""
    n = len(results)
    if n == 0:
        raise ValueError("no episodes to summarize")
    succ = [r for r in results if r.success]
    failures = sum(r.failures for r in results)
    recovered = sum(min(r.recovered, r.failures) for r in results)
    streaks = sum(r.error_streaks for r in results)
    streaks_recovered = sum(min(r.streaks_recovered, r.error_streaks) for r in results)
    inter = sum(r.interactions for r in results)
    total_time = sum(r.completion_time_s for r in results)
    out = {
        "episodes": n,
        "success_rate": len(succ) / n,
        "success_ci95": list(wilson_interval(len(succ), n)),
        "successes": len(succ),
        "errors_injected": failures,
        "errors_recovered": recovered,
        "recovery_rate": recovered / failures if failures else None,
        "error_streaks": streaks,
        "streaks_recovered": streaks_recovered,
        "streak_recovery_rate": streaks_recovered / streaks if streaks else None,
        "interactions": inter,
        "interactions_handled": sum(r.interactions_handled for r in results),
        "interaction_rate": (sum(r.interactions_handled for r in results) / inter) if inter else None,
        "interactions_followed": sum(r.interactions_followed for r in results),
        "questions_asked": sum(r.questions for r in results),
        "reasoning_calls_per_episode": sum(r.num_reasoning for r in results) / n,
        "unparseable_reasoning": sum(r.num_unparseable for r in results),
        "truncated_reasoning": sum(r.num_truncated for r in results),
        "forced_actions": sum(r.num_forced_act for r in results),
        "false_finishes": sum(r.claimed_finished and not r.success for r in results),
        "stalls": sum(r.stalled for r in results),
        "reasoning_time_share": (sum(r.reasoning_time_s for r in results) / total_time)
        if total_time
        else 0.0,
        "reasoning_wall_s_per_episode": sum(r.reasoning_wall_s for r in results) / n,
        "completion_time_s_success": (sum(r.completion_time_s for r in succ) / len(succ)) if succ else None,
        "steps_per_episode": sum(r.steps for r in results) / n,
    }
    per_type = {}
    for t in REFERENCE_TYPES:
        rs = [r for r in results if r.reference_type == t]
        if rs:
            per_type[t] = {
                "episodes": len(rs),
                "success_rate": sum(r.success for r in rs) / len(rs),
                "first_close_on_target": sum(bool(r.first_close_on_target) for r in rs),
            }
    if per_type:
        out["grounding"] = per_type
        # the action's choice of object, whether or not the grasp held (see EpisodeResult)
        closed = [r for r in results if r.first_close_on_target is not None]
        out["first_close"] = {
            "episodes_closed": len(closed),
            "on_target": sum(bool(r.first_close_on_target) for r in closed),
            "median_target_cm": _median(r.first_close_cm for r in closed),
            # where that distance lies (across, and above the grasp point) and when the close came
            "median_target_xy_cm": _median(r.first_close_xy_cm for r in closed),
            "median_above_target_cm": _median(r.first_close_above_cm for r in closed),
            "median_step": _median(r.first_close_step for r in closed),
        }
        # closes nearest the target but more than MISS_XY_CM across (a close nearest another object
        # points at it by construction): how many point at another object, against the count
        # expected of misses in random directions (each episode's share of directions that count)
        beside = [r for r in closed if r.first_close_on_target and r.first_close_toward is not None]
        out["first_close"].update(
            beside_target=len(beside),
            toward_other=sum(bool(r.first_close_toward) for r in beside),
            toward_other_chance=round(sum(r.first_close_toward_chance for r in beside), 1),
        )
    return out


def _median(values) -> float | None:
    """The median of the values that are not None (None if there are none)."""
    vs = [v for v in values if v is not None]
    return statistics.median(vs) if vs else None


def first_close_text(summary: Mapping, detail: bool = False) -> str:
    """ "first close nearest the target k/N (median x cm from it)" for a grounding task's summary;
    ``detail`` adds where that distance lies and when, and where the closes beside the target
    point: "(median x cm from it: a across, b above; step s); m of M beside the target toward
    another object (c by chance)"."""
    fc = summary["first_close"]
    text = f"first close nearest the target {fc['on_target']}/{summary['episodes']}"
    if fc["median_target_cm"] is None:
        return text
    text += f" (median {fc['median_target_cm']:.1f} cm from it"
    xy, above, step = (fc.get(k) for k in ("median_target_xy_cm", "median_above_target_cm", "median_step"))
    if detail and xy is not None and above is not None:
        text += f": {xy:.1f} across, {above:.1f} above"
    if detail and step is not None:
        text += f"; step {step:g}"
    text += ")"
    if detail and fc.get("beside_target"):
        text += (
            f"; {fc['toward_other']} of {fc['beside_target']} beside the target toward another "
            f"object ({fc['toward_other_chance']:.1f} by chance)"
        )
    return text


def _fmt(v, pct=True) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{100 * v:.0f}%" if pct else f"{v:.1f}"
    return str(v)


def markdown_table(summaries: Mapping[str, Mapping[str, dict]]) -> str:
    """``{method: {task: summary}}`` -> one markdown table, a row per (task, method)."""
    head = (
        "| task | method | success | recovered / errors | interactions handled | reasoning calls / ep "
        "| reasoning time share | completion time (s) | grounding by type |"
    )
    lines = [head, "|" + "---|" * 9]
    tasks = sorted({t for per in summaries.values() for t in per})
    for task in tasks:
        for method, per in summaries.items():
            s = per.get(task)
            if s is None:
                continue
            rec = f"{s['errors_recovered']}/{s['errors_injected']}" if s["errors_injected"] else "-"
            if s.get("error_streaks"):  # summaries written before the streak count have none
                rec += f" ({s['streaks_recovered']}/{s['error_streaks']} streaks)"
            inter = "-"
            if s["interactions"]:
                inter = f"{s['interactions_handled']}/{s['interactions']}"
                if "interactions_followed" in s:
                    inter += f" ({s['interactions_followed']} followed)"
            g = s.get("grounding")
            gtxt = ", ".join(f"{k} {100 * v['success_rate']:.0f}%" for k, v in g.items()) if g else "-"
            if "first_close" in s:
                gtxt += "; " + first_close_text(s)
            lo_hi = s.get("success_ci95")
            ci = f"; 95% CI {100 * lo_hi[0]:.0f}-{100 * lo_hi[1]:.0f}%" if lo_hi else ""
            if s.get("false_finishes"):  # failed episodes whose reasoning said the task was done
                ci += f"; {s['false_finishes']} stopped on a false finish"
            if s.get("stalls"):  # failed episodes that ended standing still without a finish
                ci += f"; {s['stalls']} stalled"
            lines.append(
                f"| {task} | {method} | {s['successes']}/{s['episodes']} ({_fmt(s['success_rate'])}{ci}) "
                f"| {rec} "
                f"| {inter} | {s['reasoning_calls_per_episode']:.1f} | {_fmt(s['reasoning_time_share'])} "
                f"| {_fmt(s['completion_time_s_success'], pct=False)} | {gtxt} |"
            )
    return "\n".join(lines)


def write_report(
    out_dir: str | Path,
    summaries: Mapping[str, Mapping[str, dict]],
    episodes: Mapping[str, Mapping[str, Sequence[EpisodeResult]]] | None = None,
    extra: dict | None = None,
) -> dict[str, Path]:
    """``report.json``, ``report.md`` and ``success.png`` / ``reasoning_share.png`` under ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    payload = {"summaries": summaries, **(extra or {})}
    if episodes is not None:
        payload["episodes"] = {
            m: {t: [r.to_dict() for r in rs] for t, rs in per.items()} for m, per in episodes.items()
        }
    paths = {"json": out / "report.json", "markdown": out / "report.md"}
    paths["json"].write_text(json.dumps(payload, indent=2))
    paths["markdown"].write_text(markdown_table(summaries) + "\n")
    paths.update(plot(out, summaries))
    return paths


def plot(out_dir: Path, summaries: Mapping[str, Mapping[str, dict]]) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(summaries)
    tasks = sorted({t for per in summaries.values() for t in per})
    paths = {}
    for key, fname, label in (
        ("success_rate", "success.png", "success rate"),
        ("reasoning_time_share", "reasoning_share.png", "share of robot time reasoning"),
    ):
        fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(tasks), 3.2))
        width = 0.8 / max(1, len(methods))
        for i, m in enumerate(methods):
            vals = [summaries[m].get(t, {}).get(key) or 0.0 for t in tasks]
            ax.bar([j + i * width for j in range(len(tasks))], vals, width, label=m)
        ax.set_xticks([j + width * (len(methods) - 1) / 2 for j in range(len(tasks))], tasks)
        ax.set_ylim(0, 1)
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths[fname.split(".")[0]] = out_dir / fname
        fig.savefig(paths[fname.split(".")[0]], dpi=100)
        plt.close(fig)
    return paths
