"""Evaluation on held-out seeds with the paper's metrics (Sec. 4): success per task, recoveries /
injected errors, interactions handled, grounding per reference type, reasoning calls, share of
robot time spent reasoning, completion time; JSON, markdown, plots and annotated mp4 rollouts."""

from onetwovla.eval.episodes import REFERENCE_TYPES, EpisodeEvents, EpisodeResult
from onetwovla.eval.evaluator import EVAL_SEED_BASE, EvalConfig, evaluate
from onetwovla.eval.report import markdown_table, summarize, write_report

__all__ = [
    "EVAL_SEED_BASE",
    "REFERENCE_TYPES",
    "EpisodeEvents",
    "EpisodeResult",
    "EvalConfig",
    "evaluate",
    "markdown_table",
    "summarize",
    "write_report",
]
