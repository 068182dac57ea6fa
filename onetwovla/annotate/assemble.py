"""Stage 2 of the annotation pipeline: the reasoning content of each interval (paper Sec. 3.2 and
appendix "More Reasoning Examples").

For reasoning interval j (after j subtasks of P are done) the content is the tuple
(D_j, P, H_j, X_j): the scene description of the interval's midpoint frame from a captioner, the
plan, the history H_j = (p_1, ..., p_j) and the next step X_j = p_{j+1}. Plan augmentation maps
recovery and interaction back onto P:

* a failure while doing p_k keeps P and H, notes the failure in the scene description and sets the
  next step to retry(p_k);
* an interaction after j subtasks gives (D_j, P_j, H_j, X_j, Q_j, A_j): the question interval's
  content carries the provisional plan P_pre and the robot's question Q_j; once the answer A_j is
  heard the plan becomes P_post (replacing the remaining steps), the history records the answer,
  and the next step follows it. The turns are appended to the instruction from then on.

Acting intervals between reasoning intervals carry the latest reasoning and the one before it as
the outdated content (appendix "Robot Data Intervals" (e)). The result is the data layer's
validated ``EpisodeAnnotation``.
"""

from __future__ import annotations

import re

from onetwovla.annotate.captioners import Captioner
from onetwovla.annotate.intervals import EpisodeView
from onetwovla.annotate.plan import PlanSpec, ReasoningPoint
from onetwovla.data.annotation import REASONING, EpisodeAnnotation, Interval, Question, acting_interval
from onetwovla.data.prompt import human_line, robot_line
from onetwovla.data.reasoning import _INLINE_RE, ReasoningContent

DONE = "The task is complete."


def _clean(text: str | None) -> str | None:
    """One line without the reasoning layout's field labels (a model may write them)."""
    if text is None:
        return None
    t = " ".join(str(text).split())
    t = _INLINE_RE.sub(" ", t)
    t = re.sub(
        r"\b(Scene description|Plan|What I have done|Now I need to|Human interjection|Robot question|"
        r"Human answer):",
        r"\1 -",
        t,
        flags=re.I,
    )
    return t.strip() or None


def _midpoint(p: ReasoningPoint) -> int:
    return (p.start + p.end - 1) // 2


def assemble(
    episode: EpisodeView,
    plan: PlanSpec,
    points: list[ReasoningPoint],
    captioner: Captioner,
    num_frames: int | None = None,
) -> EpisodeAnnotation:
    """The episode's intervals and reasoning from stage-1 ``points`` (module docstring)."""
    n = int(num_frames if num_frames is not None else len(episode))
    pts = sorted(points, key=lambda p: p.start)
    if not pts or pts[0].start != 0 or pts[0].kind != "start":
        raise ValueError(f"episode {episode.episode}: stage 1 must start with a 'start' point at frame 0")
    turns_by_after = {t.after: t for t in plan.interactions}
    current_plan = tuple(plan.plan)
    history: tuple[str, ...] = ()
    turns: list[str] = []
    intervals: list[Interval] = []
    current: ReasoningContent | None = None
    ref: tuple[int, int] | None = None
    cursor = 0
    i = 0

    def content(scene, nxt, **kw) -> ReasoningContent:
        return ReasoningContent(scene=_clean(scene), plan=current_plan, history=history, next_step=nxt, **kw)

    def next_step() -> str:
        todo = [s for s in current_plan if s not in history]
        return todo[0] if todo else DONE

    while i < len(pts):
        p = pts[i]
        if p.start > cursor:
            intervals.append(acting_interval(cursor, p.start, current, ref, intervals, turns))
        scene = captioner.describe(episode, _midpoint(p))
        if p.kind == "question" and i + 1 < len(pts) and pts[i + 1].kind == "answer":
            ans = pts[i + 1]
            turn = turns_by_after.get(p.step)
            if turn is None:
                raise ValueError(
                    f"episode {episode.episode}: interaction after {p.step} subtasks is not in the plan"
                )
            asked = content(scene, next_step(), robot_question=_clean(turn.question))
            if turn.plan_after:
                current_plan = tuple(s for s in current_plan if s in history) + tuple(turn.plan_after)
            history = (*history, f"The human answered: {_clean(turn.answer)}")
            after = content(captioner.describe(episode, _midpoint(ans)), next_step())
            intervals.append(
                Interval(
                    REASONING,
                    p.start,
                    ans.end,
                    reasoning=current,
                    updated=asked,
                    reference=ref if current is not None else None,
                    interaction=tuple(turns),
                    question=Question(_clean(turn.question), _clean(turn.answer), after),
                    event="question",
                )
            )
            turns = [*turns, robot_line(turn.question), human_line(turn.answer)]
            current, ref, cursor = after, (ans.start, ans.end), ans.end
            i += 2
            continue
        if p.kind == "subtask":  # one more step of the plan in force is done
            if next_step() != DONE:
                history = (*history, next_step())
            updated = content(scene, next_step())
        elif p.kind == "failure":
            failed = next_step()
            note = f"{scene} {plan.failure_note}" if scene else plan.failure_note
            updated = content(note, plan.retry(failed) if failed != DONE else DONE)
        else:  # start, or a question without its answer (kept as a plain reasoning point)
            updated = content(scene, next_step())
        intervals.append(
            Interval(
                REASONING,
                p.start,
                p.end,
                reasoning=current,
                updated=updated,
                reference=ref if current is not None else None,
                interaction=tuple(turns),
                event=p.kind,
            )
        )
        current, ref, cursor = updated, (p.start, p.end), p.end
        i += 1
    if cursor < n:
        intervals.append(acting_interval(cursor, n, current, ref, intervals, turns))
    return EpisodeAnnotation(
        episode=episode.episode, num_frames=n, instruction=plan.instruction, intervals=tuple(intervals)
    )
