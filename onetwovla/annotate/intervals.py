"""Stage 1 of the annotation pipeline: where the reasoning intervals lie (paper Sec. 3.2).

Given a plan of K ordered subtasks, stage 1 finds the reasoning interval right after each subtask
completes, K + 1 intervals with the one at the episode start, plus (with the augmented plan) one at
each failure and at interaction turns. Two annotators share one interface,
``annotator.annotate(episode, plan) -> list[ReasoningPoint]``:

* :class:`GripperPauseAnnotator` (default, no model): subtask completions from gripper open/close
  events and pauses in the proprio (``onetwovla.annotate.signals``), aligned in order with the plan
  by dynamic programming, each step matched to the gripper event its last verb implies ("put" ->
  the gripper opens, "pick up" -> it closes on an object, then the robot stops);
* :class:`VLMIntervalAnnotator`: the paper's way; any vision-language model behind the
  :class:`VisionLanguageModel` protocol receives :data:`INTERVAL_PROMPT` (the augmented plan) and
  N = 32 frames subsampled uniformly, answers in JSON, and the answer is mapped back to frames.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from onetwovla.annotate import signals as sig
from onetwovla.annotate.plan import ANY, GRASP, RELEASE, PlanSpec, ReasoningPoint, completion_event


class AnnotatorError(ValueError):
    """The annotator's output cannot be used; the message names the episode and what is wrong."""


@dataclass
class EpisodeView:
    """What an annotator may look at: ``proprio`` (T, 7), ``action`` (T, D_a) or None, ``images``
    by camera (T, H, W, 3) (possibly empty), ``objects`` (T, K, D_obj) or None."""

    episode: int
    proprio: np.ndarray
    action: np.ndarray | None = None
    images: dict[str, np.ndarray] = field(default_factory=dict)
    objects: np.ndarray | None = None
    task: str = ""

    def __len__(self) -> int:
        return len(self.proprio)


@runtime_checkable
class IntervalAnnotator(Protocol):
    def annotate(self, episode: EpisodeView, plan: PlanSpec) -> list[ReasoningPoint]: ...


# ---------------------------------------------------------------------- model-free annotator
@dataclass
class GripperPauseAnnotator:
    """Subtask completions from gripper events and pauses (see the module docstring).

    ``reasoning_frames``: length of each reasoning interval (the robot reasons "at a small number of
    steps", paper appendix "Robot Data Intervals"); ``settle_window``: a step that ends holding an
    object completes at the first pause within this many frames after the grasp (the robot lifts
    it, then stops), else at the grasp.
    """

    reasoning_frames: int = 4
    settle_window: int = 8
    signals: sig.SignalConfig = field(default_factory=sig.SignalConfig)

    def candidates(self, events: list[sig.Event], n: int) -> list[tuple[int, str, float]]:
        """(frame, type, bonus) of possible completions: releases and grasps outside recoveries,
        and pauses; ``bonus`` rewards a completion the robot stops after."""
        fails = [e.frame for e in events if e.kind in (sig.EMPTY, sig.SLIP)]
        pauses = [e for e in events if e.kind == sig.PAUSE]
        out: list[tuple[int, str, float]] = []
        for e in events:
            if e.kind == sig.RELEASE:
                if any(0 <= e.frame - f <= self.signals.recovery_window for f in fails):
                    continue  # opening to retry
                stop = any(0 <= p.frame - e.frame <= self.settle_window for p in pauses)
                out.append((e.frame, RELEASE, 0.25 if stop else 0.0))
            elif e.kind == sig.GRASP:
                nxt = [p.frame for p in pauses if 0 <= p.frame - e.frame <= self.settle_window]
                out.append((nxt[0] if nxt else e.frame, GRASP, 0.25 if nxt else 0.0))
            elif e.kind == sig.PAUSE and e.frame > 0:
                out.append((e.frame, sig.PAUSE, 0.0))
        out = [c for c in out if 0 < c[0] < n]
        return sorted(set(out))

    @staticmethod
    def _score(step_type: str, cand_type: str) -> float:
        if step_type == ANY:
            return 0.5 if cand_type == sig.PAUSE else 0.4
        if cand_type == step_type:
            return 1.0
        return -1.0 if cand_type == sig.PAUSE else -2.0

    def align(self, step_types: Sequence[str], cands: list[tuple[int, str, float]]) -> list[int]:
        """Indices into ``cands``, strictly increasing in frame, one per step, maximising the match
        score (dynamic programming over steps x candidates)."""
        k, c = len(step_types), len(cands)
        if c < k:
            raise AnnotatorError(f"{c} candidate completion events for {k} subtasks")
        neg = -1e9
        best = np.full((k, c), neg)
        back = np.full((k, c), -1, np.int64)
        for j in range(c):
            best[0, j] = self._score(step_types[0], cands[j][1]) + cands[j][2]
        for i in range(1, k):
            for j in range(c):
                # best predecessor among the candidates strictly earlier in time
                prev = [q for q in range(j) if cands[q][0] < cands[j][0] and best[i - 1, q] > neg / 2]
                if prev:
                    q = max(prev, key=lambda q: best[i - 1, q])
                    best[i, j] = best[i - 1, q] + self._score(step_types[i], cands[j][1]) + cands[j][2]
                    back[i, j] = q
        j = int(np.argmax(best[k - 1]))
        if best[k - 1, j] <= neg / 2:
            raise AnnotatorError(f"no ordered assignment of {k} subtasks to {c} events")
        path = [j]
        for i in range(k - 1, 0, -1):
            j = int(back[i, j])
            path.append(j)
        return path[::-1]

    def annotate(self, episode: EpisodeView, plan: PlanSpec) -> list[ReasoningPoint]:
        n = len(episode)
        events = sig.detect_events(episode.proprio, episode.action, self.signals)
        cands = self.candidates(events, n)
        types = [completion_event(s) for s in plan.executed()]
        try:
            path = self.align(types, cands)
        except AnnotatorError as err:
            raise AnnotatorError(f"episode {episode.episode}: {err}") from None
        done = [cands[j][0] for j in path]
        # the last subtask's reasoning interval must fit before the episode ends
        done[-1] = min(done[-1], n - 1)
        points: list[tuple[int, str, int, dict]] = [(0, "start", 0, {})]
        for i, (f, j) in enumerate(zip(done, path)):
            points.append((f, "subtask", i + 1, {"event": cands[j][1], "expected": types[i]}))
        if plan.recovery:
            for e in events:
                if e.kind in (sig.EMPTY, sig.SLIP):
                    step = 1 + sum(1 for f in done if f <= e.frame)
                    if step <= plan.k:
                        points.append((e.frame, "failure", step, {"event": e.kind}))
        for turn in plan.interactions:
            points.extend(self._interaction(episode, done, turn.after, events))
        return _to_points(points, n, self.reasoning_frames)

    def _interaction(self, episode: EpisodeView, done: list[int], after: int, events) -> list[tuple]:
        """Question and answer inside the longest pause between completion ``after`` and the next."""
        lo = done[after - 1] if after > 0 else 0
        hi = done[after] if after < len(done) else len(episode)
        pauses = [e for e in events if e.kind == sig.PAUSE and lo < e.frame < hi]
        if not pauses:
            mid = (lo + hi) // 2
            return [
                (mid, "question", after, {}),
                (min(hi - 1, mid + self.reasoning_frames), "answer", after, {}),
            ]
        p = max(pauses, key=lambda e: e.length)
        ans = max(p.frame + self.reasoning_frames, p.frame + p.length - self.reasoning_frames)
        return [(p.frame, "question", after, {"pause": p.length}), (min(ans, hi - 1), "answer", after, {})]


def _to_points(points: list[tuple], n: int, length: int) -> list[ReasoningPoint]:
    """Sorted, de-duplicated reasoning points, each ``length`` frames long and cut at the next one."""
    points = sorted(points, key=lambda p: (p[0], p[1] != "start"))
    merged: list[tuple] = []
    for p in points:
        if merged and p[0] <= merged[-1][0]:
            p = (merged[-1][0] + 1, *p[1:])
        if p[0] >= n:
            p = (n - 1, *p[1:])
            if merged and merged[-1][0] >= n - 1:
                continue
        merged.append(p)
    out = []
    for i, (f, kind, step, ev) in enumerate(merged):
        nxt = merged[i + 1][0] if i + 1 < len(merged) else n
        out.append(ReasoningPoint(int(f), int(min(f + length, nxt, n)), kind, int(step), evidence=ev))
    return out


# ---------------------------------------------------------------------- VLM annotator
@runtime_checkable
class VisionLanguageModel(Protocol):
    """Any model that answers a text prompt about a list of images (uint8 (H, W, 3) each)."""

    def generate(self, prompt: str, images: Sequence[np.ndarray]) -> str: ...


INTERVAL_PROMPT = """You are annotating a robot demonstration for training a robot policy that reasons.
Task instruction: {instruction}
The robot follows this plan, listed as labelled substeps (some substeps only happen in some demonstrations):
{steps}
You are given {n} frames subsampled uniformly from the demonstration, numbered 0 to {last} in time order.
For each substep that happens, find the frame at which it is completed: the robot should reason right
after it. Also mark the episode start as "start".
Answer with JSON only: a list of objects {{"label": <substep label or "start">, "frame": <frame number>}}
in time order, one per substep that happens, e.g.
[{{"label": "start", "frame": 0}}, {{"label": "done:1", "frame": 7}}]."""


def subsample(n_frames: int, n: int = 32) -> np.ndarray:
    """N frame indices spread uniformly over ``[0, n_frames)`` (all frames when fewer)."""
    if n_frames <= n:
        return np.arange(n_frames)
    return np.unique(np.rint(np.linspace(0, n_frames - 1, n)).astype(np.int64))


def interval_prompt(plan: PlanSpec, n: int) -> str:
    steps = "\n".join(f"- {label}: {text}" for label, text in plan.augmented())
    return INTERVAL_PROMPT.format(instruction=plan.instruction, steps=steps, n=n, last=n - 1)


def parse_interval_answer(text: str, n: int, where: str = "answer") -> list[tuple[str, int]]:
    """``[(label, subsampled index), ...]`` from the model's JSON answer (the first JSON list in
    the text); raises :class:`AnnotatorError` naming what is malformed."""
    m = re.search(r"\[.*\]", text, re.S)
    if m is None:
        raise AnnotatorError(f"{where}: no JSON list in the model's answer {text[:200]!r}")
    try:
        items = json.loads(m.group(0))
    except json.JSONDecodeError as err:
        raise AnnotatorError(f"{where}: invalid JSON in the model's answer ({err})") from err
    out = []
    for i, it in enumerate(items):
        if not isinstance(it, dict) or "label" not in it or "frame" not in it:
            raise AnnotatorError(f"{where}: item {i} must be an object with 'label' and 'frame', got {it!r}")
        f = it["frame"]
        if not isinstance(f, int) or not 0 <= f < n:
            raise AnnotatorError(f"{where}: item {i} frame {f!r} is not an integer in [0, {n})")
        out.append((str(it["label"]), f))
    return out


_LABEL_RE = re.compile(r"^(start|done|failure|question|answer)(?::(\d+))?$")


@dataclass
class VLMIntervalAnnotator:
    """Stage 1 through a vision-language model (paper Sec. 3.2: N = 32 subsampled frames, the plan in
    the prompt). ``camera`` names the images sent; ``reasoning_frames`` as in
    :class:`GripperPauseAnnotator`."""

    model: VisionLanguageModel
    num_frames: int = 32
    camera: str = "base"
    reasoning_frames: int = 4

    def annotate(self, episode: EpisodeView, plan: PlanSpec) -> list[ReasoningPoint]:
        n = len(episode)
        idx = subsample(n, self.num_frames)
        if self.camera not in episode.images:
            raise AnnotatorError(
                f"episode {episode.episode}: no {self.camera!r} images to show the model "
                f"(have {sorted(episode.images)})"
            )
        frames = [np.asarray(episode.images[self.camera][i]) for i in idx]
        answer = self.model.generate(interval_prompt(plan, len(idx)), frames)
        where = f"episode {episode.episode}"
        items = parse_interval_answer(answer, len(idx), where)
        points: list[tuple] = []
        seen_done: set[int] = set()
        for label, j in items:
            m = _LABEL_RE.match(label)
            if m is None:
                raise AnnotatorError(f"{where}: unknown label {label!r} in the model's answer")
            kind, num = m.group(1), int(m.group(2) or 0)
            frame = int(idx[j])
            if kind == "start":
                continue
            if kind == "done":
                if not 1 <= num <= plan.k:
                    raise AnnotatorError(f"{where}: label {label!r}: the plan has {plan.k} subtasks")
                seen_done.add(num)
                points.append((frame, "subtask", num, {"subsampled": j}))
            elif kind == "failure":
                points.append((frame, "failure", num, {"subsampled": j}))
            else:
                points.append((frame, kind, num, {"subsampled": j}))
        missing = sorted(set(range(1, plan.k + 1)) - seen_done)
        if missing:
            raise AnnotatorError(f"{where}: the model placed no completion for subtask(s) {missing}")
        done = sorted((p for p in points if p[1] == "subtask"), key=lambda p: p[2])
        if any(a[0] > b[0] for a, b in zip(done, done[1:])):
            raise AnnotatorError(
                f"{where}: subtask completions are out of order: {[(p[2], p[0]) for p in done]}"
            )
        return _to_points([(0, "start", 0, {}), *points], n, self.reasoning_frames)
