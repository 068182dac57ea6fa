"""Interval annotation from simulator events: the stand-in for the paper's VLM pipeline (Sec. 3.2,
appendix "More Reasoning Examples").

The paper asks a VLM to place a reasoning interval right after each subtask of the plan (and, with
an augmented plan, at failures and interaction turns) and to write the reasoning content of each.
In simulation both come from the task itself: every reasoning point the env records (episode start,
each completed subtask, each detected failure, each human request, answer or interruption) carries
the content R_hat the simulator state supports (scene in words, plan, history, next step, question
and answer). The reasoning interval starts at the point's frame and lasts while the robot holds
still (the experts pause ``PAUSE`` frames there), capped at ``max_frames``; a question's interval
runs until the human's answer and its following pause. Frames between reasoning intervals form
acting intervals carrying the latest R (and the R before it as the outdated content, paper
appendix "Robot Data Intervals" (e)).
"""

from __future__ import annotations

import numpy as np

from onetwovla.data.annotation import (
    REASONING,
    EpisodeAnnotation,
    GroundingAlternative,
    Interval,
    Intervention,
    Question,
    acting_interval,
)
from onetwovla.data.prompt import human_line, robot_line
from onetwovla.data.reasoning import ReasoningContent
from onetwovla.envs.experts import PAUSE

_PRIORITY = {"start": 0, "subtask": 1, "failure": 2, "answer": 3, "intervention": 3, "question": 4}


def _still(actions: np.ndarray) -> np.ndarray:
    return np.all(np.abs(actions[:, :6]) < 1e-9, axis=1)


def _merge(points: list[dict], num_frames: int) -> list[dict]:
    """One point per frame (the most specific kind wins, its content is the latest)."""
    by_frame: dict[int, dict] = {}
    for p in points:
        f = int(p["frame"])
        if f >= num_frames:
            continue
        q = by_frame.get(f)
        if q is None or _PRIORITY[p["kind"]] >= _PRIORITY[q["kind"]]:
            by_frame[f] = {**(q or {}), **p}
    return [by_frame[f] for f in sorted(by_frame)]


def annotate(demo, episode: int = 0, max_frames: int = PAUSE) -> EpisodeAnnotation:
    """Build the validated ``EpisodeAnnotation`` of a ``onetwovla.envs.rollout.Demo``."""
    return annotate_points(
        demo.points, demo.speech, demo.arrays["action"], demo.instruction, episode, max_frames
    )


def annotate_points(
    points: list[dict],
    speech: list[tuple[int, str]],
    actions: np.ndarray,
    instruction: str,
    episode: int = 0,
    max_frames: int = PAUSE,
) -> EpisodeAnnotation:
    """Intervals from the env's reasoning points, the robot's speech and the actions (T, 7)."""
    actions = np.asarray(actions)
    n = len(actions)
    still = _still(actions)
    pts = _merge(points, n)
    if not pts or pts[0]["frame"] != 0:
        raise ValueError(f"episode {episode}: the first reasoning point must be at frame 0, got {pts[:1]}")

    def hold_end(start: int, limit: int) -> int:
        end = start + 1
        while end < min(limit, start + max_frames, n) and still[end]:
            end += 1
        return end

    intervals: list[Interval] = []
    current: ReasoningContent | None = None
    ref: tuple[int, int] | None = None
    turns: list[str] = []
    alternatives: list = []
    cursor = 0
    i = 0
    while i < len(pts):
        p = pts[i]
        start = int(p["frame"])
        if start < cursor:  # inside the previous reasoning interval
            i += 1
            continue
        if start > cursor:
            intervals.append(_acting(cursor, start, current, ref, turns, intervals, alternatives))
            alternatives = []
        nxt = pts[i + 1]["frame"] if i + 1 < len(pts) else n
        content: ReasoningContent = p["content"]
        if p["kind"] == "question" and i + 1 < len(pts) and pts[i + 1]["kind"] == "answer":
            ans = pts[i + 1]
            after_frame = int(ans["frame"])
            limit = pts[i + 2]["frame"] if i + 2 < len(pts) else n
            end = hold_end(after_frame, limit)
            asked = [t for f, t in speech if start <= f <= after_frame]
            question = asked[0] if asked else "?"
            interaction = [*turns, human_line(p["utterance"])] if p.get("utterance") else list(turns)
            updated = content.with_(robot_question=question)
            intervals.append(
                Interval(
                    REASONING,
                    start,
                    end,
                    reasoning=current,
                    updated=updated,
                    reference=ref if current is not None else None,
                    interaction=tuple(interaction),
                    question=Question(question, ans["utterance"], ans["content"]),
                    event="question",
                )
            )
            turns = [*interaction, robot_line(question), human_line(ans["utterance"])]
            current, ref = ans["content"], (after_frame, end)
            cursor = end
            i += 2
            continue
        end = hold_end(start, nxt)
        kw = {}
        if p["kind"] == "intervention":
            kw["intervention"] = Intervention(p["utterance"])
        if p.get("alternatives"):
            alternatives = p["alternatives"]
            kw["grounding"] = tuple(GroundingAlternative(instr, None, alt) for instr, alt in alternatives)
        intervals.append(
            Interval(
                REASONING,
                start,
                end,
                reasoning=current,
                updated=content,
                reference=ref if current is not None else None,
                interaction=tuple(turns),
                event=p["kind"],
                **kw,
            )
        )
        if p["kind"] == "intervention":
            turns = [*turns, human_line(p["utterance"])]
        current, ref = content, (start, end)
        cursor = end
        i += 1
    if cursor < n:
        intervals.append(_acting(cursor, n, current, ref, turns, intervals, alternatives))
    return EpisodeAnnotation(
        episode=episode, num_frames=n, instruction=instruction, intervals=tuple(intervals)
    )


def _acting(start, end, current, ref, turns, previous: list[Interval], alternatives) -> Interval:
    grounding = tuple(GroundingAlternative(instr, alt, None) for instr, alt in alternatives)
    return acting_interval(start, end, current, ref, previous, turns, grounding)
