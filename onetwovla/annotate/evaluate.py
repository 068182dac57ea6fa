"""How well an annotator places reasoning intervals, against ground truth (the simulator's own
annotation, ``onetwovla.envs.annotate``). The paper reports that 81.5% of the intervals its VLM
pipeline placed on Tomato-Egg were judged correct by people (Sec. 3.2).

A ground-truth reasoning interval counts as placed correctly when a predicted reasoning interval
overlaps it after widening both by ``tolerance`` frames on each side (``tolerance=0``: they share
a frame); each prediction matches at most one truth, in time order.
"""

from __future__ import annotations

from dataclasses import dataclass

from onetwovla.data.annotation import EpisodeAnnotation


@dataclass(frozen=True)
class IntervalScore:
    truths: int
    predictions: int
    correct: int
    start_errors: tuple[int, ...]
    """|predicted start - true start| of each matched pair, in frames."""

    @property
    def accuracy(self) -> float:
        return self.correct / self.truths if self.truths else 1.0

    def __add__(self, other: IntervalScore) -> IntervalScore:
        return IntervalScore(
            self.truths + other.truths,
            self.predictions + other.predictions,
            self.correct + other.correct,
            self.start_errors + other.start_errors,
        )


def score_intervals(pred: EpisodeAnnotation, truth: EpisodeAnnotation, tolerance: int = 0) -> IntervalScore:
    """Match the reasoning intervals of ``pred`` to those of ``truth`` (module docstring)."""
    ps = [(iv.start, iv.end) for iv in pred.reasoning_intervals]
    ts = [(iv.start, iv.end) for iv in truth.reasoning_intervals]
    used = [False] * len(ps)
    correct, errors = 0, []
    for ts_, te in ts:
        best, best_err = None, None
        for j, (s, e) in enumerate(ps):
            if used[j]:
                continue
            if s - tolerance < te + tolerance and ts_ - tolerance < e + tolerance:
                err = abs(s - ts_)
                if best_err is None or err < best_err:
                    best, best_err = j, err
        if best is not None:
            used[best] = True
            correct += 1
            errors.append(int(best_err))
    return IntervalScore(len(ts), len(ps), correct, tuple(errors))
