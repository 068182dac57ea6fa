"""Interval annotation of one demonstration (paper Sec. 3.2 and appendix "Robot Data Intervals").

A demonstration of ``num_frames`` frames is cut into contiguous intervals ``[start, end)``:

* ``reasoning`` intervals (after a subtask completes, on an error, at an interaction) carry the
  reasoning in force R (stale: what the robot believed before), the ``updated`` reasoning R_hat, and
  optionally an interaction (the robot's question and the human's answer, or a human intervention);
* ``acting`` intervals carry the latest R, optionally an ``outdated`` R with its reference frames
  (used to teach ``[BOR]`` from outdated reasoning).

A reasoning interval may name the ``event`` that opened it (one of ``EVENTS``: the episode's
start, a completed subtask, a failure, the robot's question or the human's answer, a human
interjection). The supervision does not read it; the training sampler uses it to find the acting
frames that follow a failure. ``to_cot`` writes it as a segment's ``event``, a field of its own
(the authors' segments have none).

``reference`` is the frame range ``[a, b)`` whose images were seen when R was produced (the
reference images I_ref are drawn from it). Grounding episodes give ``grounding`` alternatives:
equivalent (instruction, R, R_hat) triples (by name, spatial, attribute, semantic).

The authors' ``cot.json`` is read by ``from_cot`` and written by ``to_cot``.

>>> from onetwovla.data.reasoning import ReasoningContent as R
>>> a = EpisodeAnnotation(episode=0, num_frames=10, instruction="Pick the cube.", intervals=(
...     Interval("reasoning", 0, 3, updated=R(next_step="Pick the cube.")),
...     Interval("acting", 3, 10, reasoning=R(next_step="Pick the cube."), reference=(0, 3))))
>>> a.interval_at(5)[0]
1
"""

from __future__ import annotations

import bisect
import json
import logging
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from onetwovla.data.prompt import human_line, prefix_text, robot_line, split_prefix_text
from onetwovla.data.reasoning import ReasoningContent

log = logging.getLogger(__name__)

REASONING = "reasoning"
ACTING = "acting"
KINDS = (REASONING, ACTING)
FAILURE = "failure"
EVENTS = ("start", "subtask", FAILURE, "question", "answer", "intervention")


class AnnotationError(ValueError):
    """Invalid annotation; the message names the episode, the interval and the field."""

    def __init__(self, episode: Any, interval: Any, field: str, message: str):
        self.episode, self.interval, self.field = episode, interval, field
        where = f"episode {episode}"
        if interval is not None:
            where += f", interval {interval}"
        super().__init__(f"{where}, field {field!r}: {message}")


@dataclass(frozen=True)
class Question:
    """The robot asks, the human answers, the robot reasons again (paper Sec. 4.3, appendix HRI).

    The interval's ``updated`` reasoning is the one that contains the question; ``after_answer`` is
    the reasoning once the answer is heard.
    """

    question: str
    answer: str
    after_answer: ReasoningContent


@dataclass(frozen=True)
class Intervention:
    """An unprompted human utterance; the interval's ``updated`` reasoning follows it."""

    utterance: str


@dataclass(frozen=True)
class GroundingAlternative:
    """One phrasing of a grounding episode (by name, spatial, attribute or semantic; paper Sec. 3.3)."""

    instruction: str
    reasoning: ReasoningContent | None = None
    updated: ReasoningContent | None = None


Range = tuple[int, int]


@dataclass(frozen=True)
class Interval:
    """One interval ``[start, end)`` of an episode (see the module docstring)."""

    kind: str
    start: int
    end: int
    reasoning: ReasoningContent | None = None
    updated: ReasoningContent | None = None
    reference: Range | None = None
    outdated: ReasoningContent | None = None
    outdated_reference: Range | None = None
    interaction: tuple[str, ...] = ()
    question: Question | None = None
    intervention: Intervention | None = None
    grounding: tuple[GroundingAlternative, ...] = ()
    event: str | None = None
    """What opened a reasoning interval (one of ``EVENTS``); None: not recorded."""

    def __post_init__(self) -> None:
        for name in ("reference", "outdated_reference"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))
        for name in ("interaction", "grounding"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))

    @property
    def is_reasoning(self) -> bool:
        return self.kind == REASONING

    def __len__(self) -> int:
        return self.end - self.start


@dataclass(frozen=True)
class EpisodeAnnotation:
    """Validated interval annotation of one episode (paper appendix "Robot Data Intervals").

    ``vision_language`` marks an episode whose frames are vision-language images without actions:
    it holds one reasoning interval whose ``grounding`` alternatives are (instruction, R, R_hat) pairs.
    """

    episode: int
    num_frames: int
    instruction: str
    intervals: tuple[Interval, ...]
    vision_language: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.intervals, list):
            object.__setattr__(self, "intervals", tuple(self.intervals))
        self.validate()
        object.__setattr__(self, "_starts", [iv.start for iv in self.intervals])

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        ep = self.episode
        if not isinstance(self.num_frames, int) or self.num_frames <= 0:
            raise AnnotationError(ep, None, "num_frames", f"must be a positive int, got {self.num_frames!r}")
        if not isinstance(self.instruction, str) or not self.instruction.strip():
            raise AnnotationError(ep, None, "instruction", "must be a non-empty string")
        if not self.intervals:
            raise AnnotationError(ep, None, "intervals", "an episode needs at least one interval")
        expected_start = 0
        for i, iv in enumerate(self.intervals):
            if not isinstance(iv, Interval):
                raise AnnotationError(ep, i, "intervals", f"expected Interval, got {type(iv).__name__}")
            if iv.kind not in KINDS:
                raise AnnotationError(ep, i, "kind", f"must be one of {KINDS}, got {iv.kind!r}")
            for name in ("start", "end"):
                if not isinstance(getattr(iv, name), int):
                    raise AnnotationError(ep, i, name, f"must be an int, got {getattr(iv, name)!r}")
            if iv.start < expected_start:
                raise AnnotationError(
                    ep,
                    i,
                    "start",
                    f"{iv.start} overlaps the previous interval (which ends at {expected_start})",
                )
            if iv.start > expected_start:
                raise AnnotationError(
                    ep, i, "start", f"gap: frames {expected_start}..{iv.start - 1} belong to no interval"
                )
            if iv.end <= iv.start:
                raise AnnotationError(ep, i, "end", f"end {iv.end} must exceed start {iv.start}")
            if iv.end > self.num_frames:
                raise AnnotationError(
                    ep, i, "end", f"frame {iv.end} is past the episode end ({self.num_frames} frames)"
                )
            expected_start = iv.end
            self._validate_interval(i, iv)
        if expected_start != self.num_frames:
            raise AnnotationError(
                ep,
                len(self.intervals) - 1,
                "end",
                f"intervals end at {expected_start} but the episode has {self.num_frames} frames",
            )

    def _validate_interval(self, i: int, iv: Interval) -> None:
        ep = self.episode
        for name in ("reasoning", "updated", "outdated"):
            value = getattr(iv, name)
            if value is not None and not isinstance(value, ReasoningContent):
                raise AnnotationError(ep, i, name, f"expected ReasoningContent, got {type(value).__name__}")
        for name in ("reference", "outdated_reference"):
            rng = getattr(iv, name)
            if rng is None:
                continue
            if (
                not isinstance(rng, tuple)
                or len(rng) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in rng)
            ):
                raise AnnotationError(ep, i, name, f"expected a (start, end) pair of ints, got {rng!r}")
            a, b = rng
            if not 0 <= a < b <= self.num_frames:
                raise AnnotationError(
                    ep, i, name, f"range {rng} is out of the episode's frames [0, {self.num_frames})"
                )
            if a >= iv.end:
                raise AnnotationError(
                    ep, i, name, f"range {rng} lies after the interval [{iv.start}, {iv.end})"
                )
        needs_reference = iv.reasoning is not None or any(g.reasoning is not None for g in iv.grounding)
        if needs_reference and iv.reference is None:
            raise AnnotationError(ep, i, "reference", "reasoning in force needs its reference frame range")
        if not all(isinstance(t, str) and t.strip() for t in iv.interaction):
            raise AnnotationError(ep, i, "interaction", "turns must be non-empty strings")
        if iv.question is not None and iv.intervention is not None:
            raise AnnotationError(
                ep, i, "question", "an interval has a question or an intervention, not both"
            )
        if iv.grounding and (iv.question is not None or iv.intervention is not None):
            raise AnnotationError(ep, i, "grounding", "grounding alternatives exclude interaction")
        for j, alt in enumerate(iv.grounding):
            if not isinstance(alt, GroundingAlternative):
                raise AnnotationError(ep, i, f"grounding[{j}]", "expected GroundingAlternative")
            if not alt.instruction.strip():
                raise AnnotationError(ep, i, f"grounding[{j}].instruction", "must be non-empty")
            if iv.is_reasoning and alt.updated is None:
                raise AnnotationError(
                    ep, i, f"grounding[{j}].updated", "reasoning interval needs updated content"
                )
            if not iv.is_reasoning and alt.updated is not None:
                raise AnnotationError(
                    ep, i, f"grounding[{j}].updated", "acting interval has no updated content"
                )
        if iv.question is not None:
            q = iv.question
            if not isinstance(q, Question) or not q.question.strip() or not q.answer.strip():
                raise AnnotationError(ep, i, "question", "needs a non-empty question and answer")
            if not isinstance(q.after_answer, ReasoningContent):
                raise AnnotationError(ep, i, "question.after_answer", "expected ReasoningContent")
        if iv.intervention is not None and (
            not isinstance(iv.intervention, Intervention) or not iv.intervention.utterance.strip()
        ):
            raise AnnotationError(ep, i, "intervention", "needs a non-empty utterance")
        if iv.event is not None and (not iv.is_reasoning or iv.event not in EVENTS):
            what = f"must be one of {EVENTS}" if iv.is_reasoning else "only reasoning intervals have an event"
            raise AnnotationError(ep, i, "event", f"{what}, got {iv.event!r}")
        if iv.is_reasoning:
            if iv.updated is None and not iv.grounding:
                raise AnnotationError(
                    ep, i, "updated", "a reasoning interval needs updated reasoning content"
                )
            if iv.outdated is not None:
                raise AnnotationError(ep, i, "outdated", "outdated reasoning belongs to acting intervals")
        else:
            for name in ("updated", "question", "intervention"):
                if getattr(iv, name) is not None:
                    raise AnnotationError(ep, i, name, "an acting interval cannot have this field")
        if (iv.outdated is None) != (iv.outdated_reference is None):
            raise AnnotationError(
                ep, i, "outdated_reference", "outdated content and its reference go together"
            )

    # ------------------------------------------------------------------ queries
    def interval_at(self, frame: int) -> tuple[int, Interval]:
        """``(index, interval)`` containing ``frame``."""
        if not 0 <= frame < self.num_frames:
            raise IndexError(f"episode {self.episode}: frame {frame} out of range [0, {self.num_frames})")
        i = bisect.bisect_right(self._starts, frame) - 1  # type: ignore[attr-defined]
        return i, self.intervals[i]

    @property
    def reasoning_intervals(self) -> tuple[Interval, ...]:
        return tuple(iv for iv in self.intervals if iv.is_reasoning)

    @property
    def has_events(self) -> bool:
        """Whether any reasoning interval records the event that opened it."""
        return any(iv.event is not None for iv in self.intervals)

    def after_failure(self) -> tuple[Interval, ...]:
        """The acting intervals between a failure's reasoning and the next reasoning interval: the
        retry (retract, re-approach, regrasp) that recovers from the failure."""
        out, active = [], False
        for iv in self.intervals:
            if iv.is_reasoning:
                active = iv.event == FAILURE
            elif active:
                out.append(iv)
        return tuple(out)

    # ------------------------------------------------------------------ dict round trip
    def to_dict(self) -> dict:
        return {
            "episode": self.episode,
            "num_frames": self.num_frames,
            "instruction": self.instruction,
            "vision_language": self.vision_language,
            "intervals": [_interval_to_dict(iv) for iv in self.intervals],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeAnnotation:
        ep = data.get("episode", "?") if isinstance(data, Mapping) else "?"
        if not isinstance(data, Mapping):
            raise AnnotationError(ep, None, "<root>", f"expected a mapping, got {type(data).__name__}")
        known = {"episode", "num_frames", "instruction", "vision_language", "intervals"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise AnnotationError(ep, None, unknown[0], f"unknown field(s) {unknown}; known: {sorted(known)}")
        for name in ("episode", "num_frames", "instruction", "intervals"):
            if name not in data:
                raise AnnotationError(ep, None, name, "missing")
        if not isinstance(data["intervals"], list):
            raise AnnotationError(ep, None, "intervals", "expected a list")
        intervals = tuple(_interval_from_dict(ep, i, d) for i, d in enumerate(data["intervals"]))
        return cls(
            episode=data["episode"],
            num_frames=data["num_frames"],
            instruction=data["instruction"],
            intervals=intervals,
            vision_language=bool(data.get("vision_language", False)),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), ensure_ascii=False)

    @classmethod
    def from_json(cls, text: str) -> EpisodeAnnotation:
        return cls.from_dict(json.loads(text))


def acting_interval(
    start: int,
    end: int,
    reasoning: ReasoningContent | None,
    reference: Range | None,
    previous: Sequence[Interval],
    interaction: Sequence[str] = (),
    grounding: tuple[GroundingAlternative, ...] = (),
) -> Interval:
    """The acting interval ``[start, end)`` after ``previous``: actions given ``reasoning`` (seen at
    ``reference``); when the interval before it reasoned from something else, that reasoning is
    the outdated one whose ``[BOR]`` is supervised early in this interval (paper appendix)."""
    last = previous[-1] if previous else None
    outdated = outdated_ref = None
    if last is not None and last.is_reasoning and last.reasoning is not None and last.reasoning != reasoning:
        outdated, outdated_ref = last.reasoning, last.reference
    return Interval(
        ACTING,
        start,
        end,
        reasoning=reasoning,
        reference=reference if reasoning is not None else None,
        outdated=outdated,
        outdated_reference=outdated_ref,
        interaction=tuple(interaction),
        grounding=grounding,
    )


_INTERVAL_FIELDS = {f.name for f in fields(Interval)}


def _rc_to(value: ReasoningContent | None) -> dict | None:
    return None if value is None else value.to_dict()


def _interval_to_dict(iv: Interval) -> dict:
    out: dict[str, Any] = {"kind": iv.kind, "start": iv.start, "end": iv.end}
    if iv.reasoning is not None:
        out["reasoning"] = iv.reasoning.to_dict()
    if iv.updated is not None:
        out["updated"] = iv.updated.to_dict()
    if iv.reference is not None:
        out["reference"] = list(iv.reference)
    if iv.outdated is not None:
        out["outdated"] = iv.outdated.to_dict()
        out["outdated_reference"] = list(iv.outdated_reference or ())
    if iv.interaction:
        out["interaction"] = list(iv.interaction)
    if iv.question is not None:
        q = iv.question
        out["question"] = {
            "question": q.question,
            "answer": q.answer,
            "after_answer": q.after_answer.to_dict(),
        }
    if iv.intervention is not None:
        out["intervention"] = {"utterance": iv.intervention.utterance}
    if iv.grounding:
        out["grounding"] = [
            {"instruction": g.instruction, "reasoning": _rc_to(g.reasoning), "updated": _rc_to(g.updated)}
            for g in iv.grounding
        ]
    if iv.event is not None:
        out["event"] = iv.event
    return out


def _interval_from_dict(ep: Any, i: int, d: Any) -> Interval:
    if not isinstance(d, Mapping):
        raise AnnotationError(ep, i, "<interval>", f"expected a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - _INTERVAL_FIELDS)
    if unknown:
        raise AnnotationError(
            ep, i, unknown[0], f"unknown field(s) {unknown}; known: {sorted(_INTERVAL_FIELDS)}"
        )
    for name in ("kind", "start", "end"):
        if name not in d:
            raise AnnotationError(ep, i, name, "missing")

    def rc(value: Any, name: str) -> ReasoningContent | None:
        if value is None:
            return None
        try:
            return ReasoningContent.from_dict(value, where=name)
        except ValueError as err:
            raise AnnotationError(ep, i, name, str(err)) from err

    def rng(value: Any, name: str) -> Range | None:
        if value is None:
            return None
        if not isinstance(value, list | tuple) or len(value) != 2:
            raise AnnotationError(ep, i, name, f"expected [start, end], got {value!r}")
        return (value[0], value[1])

    question = None
    if d.get("question") is not None:
        q = d["question"]
        if not isinstance(q, Mapping) or set(q) != {"question", "answer", "after_answer"}:
            raise AnnotationError(ep, i, "question", "expected {question, answer, after_answer}")
        question = Question(
            str(q["question"]), str(q["answer"]), rc(q["after_answer"], "question.after_answer")
        )
    intervention = None
    if d.get("intervention") is not None:
        v = d["intervention"]
        if not isinstance(v, Mapping) or set(v) != {"utterance"}:
            raise AnnotationError(ep, i, "intervention", "expected {utterance}")
        intervention = Intervention(str(v["utterance"]))
    grounding = []
    for j, g in enumerate(d.get("grounding") or ()):
        if not isinstance(g, Mapping) or not set(g) <= {"instruction", "reasoning", "updated"}:
            raise AnnotationError(ep, i, f"grounding[{j}]", "expected {instruction, reasoning, updated}")
        grounding.append(
            GroundingAlternative(
                str(g.get("instruction", "")),
                rc(g.get("reasoning"), f"grounding[{j}].reasoning"),
                rc(g.get("updated"), f"grounding[{j}].updated"),
            )
        )
    interaction = d.get("interaction") or ()
    if not isinstance(interaction, list | tuple):
        raise AnnotationError(ep, i, "interaction", "expected a list of turns")
    return Interval(
        kind=d["kind"],
        start=d["start"],
        end=d["end"],
        reasoning=rc(d.get("reasoning"), "reasoning"),
        updated=rc(d.get("updated"), "updated"),
        reference=rng(d.get("reference"), "reference"),
        outdated=rc(d.get("outdated"), "outdated"),
        outdated_reference=rng(d.get("outdated_reference"), "outdated_reference"),
        interaction=tuple(interaction),
        question=question,
        intervention=intervention,
        grounding=tuple(grounding),
        event=d.get("event"),
    )


# ---------------------------------------------------------------------- JSON lines files
def write_annotations_jsonl(path: str | os.PathLike, annotations: Iterable[EpisodeAnnotation]) -> None:
    """Write one annotation per line, atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(a.to_json() + "\n" for a in annotations)
    _atomic_write_text(path, text)


def read_annotations_jsonl(path: str | os.PathLike) -> list[EpisodeAnnotation]:
    path = Path(path)
    out = []
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                data = json.loads(line)
            except json.JSONDecodeError as err:
                raise ValueError(f"{path}:{lineno}: invalid JSON ({err})") from err
            try:
                out.append(EpisodeAnnotation.from_dict(data))
            except AnnotationError as err:
                raise AnnotationError(
                    err.episode, err.interval, err.field, f"{err} (in {path}:{lineno})"
                ) from err
    return out


def _atomic_write_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# ---------------------------------------------------------------------- authors' cot.json
def to_cot(annotations: Iterable[EpisodeAnnotation]) -> dict:
    """The authors' ``cot.json`` dict: ``{"<episode>": {"episode_start_interval", "segments"}, ...,
    "vision_language_episode_idx": [...]}``. Prefix strings carry the ``Instruction: ...`` line and the
    interaction turns (the ``content`` / ``*_w_instruction`` / ``user_*`` fields); ``updated_content``
    and ``*_update`` are reasoning text alone; the last segment's ``end_step`` is -1."""
    out: dict[str, Any] = {}
    vl: list[int] = []
    for a in annotations:
        if a.vision_language:
            # the authors' vision-language episodes list (instruction -> reasoning) pairs as segments
            vl.append(a.episode)
            pairs = [
                {
                    "start_step": 0,
                    "end_step": -1,
                    "reference_start_step": 0,
                    "reference_end_step": 1,
                    "content": prefix_text(g.instruction, (), g.reasoning),
                    "updated_content": g.updated.render() if g.updated is not None else None,
                    "updated_content_w_instruction": prefix_text(g.instruction, (), g.updated),
                }
                for g in a.intervals[0].grounding
            ]
            out[str(a.episode)] = {"episode_start_interval": [0, a.num_frames], "segments": pairs}
            continue
        segments = []
        for i, iv in enumerate(a.intervals):
            last = i == len(a.intervals) - 1
            seg: dict[str, Any] = {
                "start_step": iv.start,
                "end_step": -1 if last else iv.end,
                "reference_start_step": (iv.reference or (iv.start, iv.start + 1))[0],
                "reference_end_step": (iv.reference or (iv.start, iv.start + 1))[1],
                "content": prefix_text(a.instruction, iv.interaction, iv.reasoning),
                "updated_content": None if iv.updated is None else iv.updated.render(),
                "updated_content_w_instruction": None
                if iv.updated is None
                else prefix_text(a.instruction, iv.interaction, iv.updated),
            }
            if iv.outdated is not None:
                seg["outdated_content"] = prefix_text(a.instruction, iv.interaction, iv.outdated)
                seg["outdated_reference_start_step"] = iv.outdated_reference[0]  # type: ignore[index]
                seg["outdated_reference_end_step"] = iv.outdated_reference[1]  # type: ignore[index]
            if iv.question is not None:
                q = iv.question
                turns = (*iv.interaction, robot_line(q.question), human_line(q.answer))
                seg["user_answer"] = prefix_text(a.instruction, turns, iv.updated)
                seg["user_answer_update"] = q.after_answer.render()
                seg["user_answer_update_w_instruction"] = prefix_text(a.instruction, turns, q.after_answer)
            if iv.intervention is not None:
                turns = (*iv.interaction, human_line(iv.intervention.utterance))
                seg["user_intervention"] = prefix_text(a.instruction, turns, iv.reasoning)
                seg["user_intervention_update"] = None if iv.updated is None else iv.updated.render()
                seg["user_intervention_update_w_instruction"] = prefix_text(a.instruction, turns, iv.updated)
            if iv.grounding:
                seg["possible_contents"] = [
                    {
                        "content": prefix_text(g.instruction, iv.interaction, g.reasoning),
                        "updated_content": None if g.updated is None else g.updated.render(),
                        "updated_content_w_instruction": None
                        if g.updated is None
                        else prefix_text(g.instruction, iv.interaction, g.updated),
                    }
                    for g in iv.grounding
                ]
                if iv.updated is None:
                    first = seg["possible_contents"][0]
                    seg["content"] = first["content"]
                    seg["updated_content"] = first["updated_content"]
                    seg["updated_content_w_instruction"] = first["updated_content_w_instruction"]
            if iv.event is not None:
                seg["event"] = iv.event
            segments.append(seg)
        first = a.intervals[0]
        out[str(a.episode)] = {"episode_start_interval": [first.start, first.end], "segments": segments}
    out["vision_language_episode_idx"] = sorted(vl)
    return out


def _parse_reasoning(text: str | None, ep: Any, i: int, name: str) -> ReasoningContent | None:
    if text is None:
        return None
    if not isinstance(text, str):
        raise AnnotationError(ep, i, name, f"expected a string, got {type(text).__name__}")
    if not text.strip():
        return None
    res = ReasoningContent.parse(text, required=())
    if res.problems:
        log.warning("episode %s, segment %s, %s: %s", ep, i, name, "; ".join(res.problems))
    if res.content.is_empty:
        return None
    return res.content


def _parse_prefix(
    text: Any, ep: Any, i: int, name: str
) -> tuple[str | None, tuple[str, ...], ReasoningContent | None]:
    if text is None:
        return None, (), None
    if not isinstance(text, str):
        raise AnnotationError(ep, i, name, f"expected a string, got {type(text).__name__}")
    parts = split_prefix_text(text)
    return parts.instruction, parts.interaction, _parse_reasoning(parts.reasoning_text, ep, i, name)


_COT_SEGMENT_FIELDS = {
    "start_step",
    "end_step",
    "reference_start_step",
    "reference_end_step",
    "content",
    "updated_content",
    "updated_content_w_instruction",
    "outdated_content",
    "outdated_reference_start_step",
    "outdated_reference_end_step",
    "user_answer",
    "user_answer_update",
    "user_answer_update_w_instruction",
    "user_intervention",
    "user_intervention_update",
    "user_intervention_update_w_instruction",
    "possible_contents",
    "event",  # not one of the authors' fields: what opened a reasoning interval
}


def from_cot(
    cot: Mapping[str, Any],
    num_frames: Mapping[int, int] | Callable[[int], int] | None = None,
) -> list[EpisodeAnnotation]:
    """Read the authors' ``cot.json`` dict. ``num_frames`` gives each episode's length (needed when
    a segment ends at -1); without it the last segment's ``end_step`` must be explicit."""
    vl_ids = set(cot.get("vision_language_episode_idx", []) or [])
    out = []
    for key, entry in cot.items():
        if key == "vision_language_episode_idx":
            continue
        if not str(key).isdigit():
            raise AnnotationError(key, None, "<key>", "episode keys must be integers")
        ep = int(key)
        out.append(_episode_from_cot(ep, entry, ep in vl_ids, num_frames))
    return sorted(out, key=lambda a: a.episode)


def _length_of(ep: int, num_frames: Any) -> int | None:
    if num_frames is None:
        return None
    if callable(num_frames):
        return int(num_frames(ep))
    return int(num_frames[ep]) if ep in num_frames else None


def _episode_from_cot(ep: int, entry: Any, vl: bool, num_frames: Any) -> EpisodeAnnotation:
    if not isinstance(entry, Mapping) or "segments" not in entry:
        raise AnnotationError(ep, None, "segments", "missing")
    segs = entry["segments"]
    if not isinstance(segs, list) or not segs:
        raise AnnotationError(ep, None, "segments", "expected a non-empty list")
    length = _length_of(ep, num_frames)
    instruction: str | None = None
    intervals = []
    if vl:
        alts = []
        for i, seg in enumerate(segs):
            instr, turns, reasoning = _parse_prefix(seg.get("content"), ep, i, "content")
            updated = _parse_reasoning(seg.get("updated_content"), ep, i, "updated_content")
            if updated is None:
                raise AnnotationError(ep, i, "updated_content", "vision-language pair without reasoning")
            alts.append(GroundingAlternative(instr or "", reasoning, updated))
            instruction = instruction or instr
        n = length or 1
        iv = Interval(REASONING, 0, n, grounding=tuple(alts))
        return EpisodeAnnotation(ep, n, instruction or alts[0].instruction, (iv,), vision_language=True)
    for i, seg in enumerate(segs):
        if not isinstance(seg, Mapping):
            raise AnnotationError(ep, i, "<segment>", "expected a mapping")
        unknown = sorted(set(seg) - _COT_SEGMENT_FIELDS)
        if unknown:
            raise AnnotationError(ep, i, unknown[0], f"unknown cot.json segment field(s) {unknown}")
        for name in ("start_step", "end_step", "content"):
            if name not in seg:
                raise AnnotationError(ep, i, name, "missing")
        start, end = seg["start_step"], seg["end_step"]
        if end == -1:
            if i != len(segs) - 1:
                raise AnnotationError(ep, i, "end_step", "-1 (episode end) is only valid on the last segment")
            if length is None:
                raise AnnotationError(
                    ep, i, "end_step", "is -1 but the episode length is unknown (pass num_frames)"
                )
            end = length
        instr, turns, reasoning = _parse_prefix(seg["content"], ep, i, "content")
        updated = _parse_reasoning(seg.get("updated_content"), ep, i, "updated_content")
        if instr is not None and instruction is None:
            instruction = instr
        grounding = []
        for j, pc in enumerate(seg.get("possible_contents") or ()):
            g_instr, g_turns, g_reason = _parse_prefix(
                pc.get("content"), ep, i, f"possible_contents[{j}].content"
            )
            g_upd = _parse_reasoning(
                pc.get("updated_content"), ep, i, f"possible_contents[{j}].updated_content"
            )
            grounding.append(GroundingAlternative(g_instr or instr or "", g_reason, g_upd))
        question = intervention = None
        if seg.get("user_answer") is not None:
            _, ans_turns, _ = _parse_prefix(seg["user_answer"], ep, i, "user_answer")
            new_turns = ans_turns[len(turns) :]
            q_text = next(
                (t.split(":", 1)[1].strip() for t in new_turns if t.lower().startswith("robot:")), ""
            )
            a_text = next(
                (t.split(":", 1)[1].strip() for t in new_turns if t.lower().startswith("human:")), ""
            )
            after = _parse_reasoning(seg.get("user_answer_update"), ep, i, "user_answer_update")
            if after is None:
                raise AnnotationError(ep, i, "user_answer_update", "missing reasoning after the answer")
            if not q_text and updated is not None:
                q_text = updated.robot_question or ""
            question = Question(q_text or "?", a_text or "?", after)
        if seg.get("user_intervention") is not None:
            _, int_turns, _ = _parse_prefix(seg["user_intervention"], ep, i, "user_intervention")
            new_turns = int_turns[len(turns) :]
            u_text = next(
                (t.split(":", 1)[1].strip() for t in new_turns if t.lower().startswith("human:")), ""
            )
            intervention = Intervention(u_text or "?")
            upd = _parse_reasoning(seg.get("user_intervention_update"), ep, i, "user_intervention_update")
            updated = upd if upd is not None else updated
        is_reasoning = updated is not None or (grounding and grounding[0].updated is not None)
        ref = None
        if "reference_start_step" in seg and "reference_end_step" in seg:
            ref = (seg["reference_start_step"], seg["reference_end_step"])
        outdated = _parse_prefix(seg.get("outdated_content"), ep, i, "outdated_content")[2]
        outdated_ref = None
        if outdated is not None:
            outdated_ref = (seg.get("outdated_reference_start_step"), seg.get("outdated_reference_end_step"))
        intervals.append(
            Interval(
                kind=REASONING if is_reasoning else ACTING,
                start=start,
                end=end,
                reasoning=reasoning if not grounding else None,
                updated=updated if not grounding else None,
                reference=ref if reasoning is not None or any(g.reasoning for g in grounding) else None,
                outdated=outdated,
                outdated_reference=outdated_ref,
                interaction=turns,
                question=question,
                intervention=intervention,
                grounding=tuple(grounding),
                event=seg.get("event"),
            )
        )
    n = length if length is not None else intervals[-1].end
    if instruction is None:
        raise AnnotationError(ep, 0, "content", "no 'Instruction: ...' line found in any segment")
    return EpisodeAnnotation(ep, n, instruction, tuple(intervals))


def save_cot(path: str | os.PathLike, annotations: Iterable[EpisodeAnnotation]) -> None:
    _atomic_write_text(Path(path), json.dumps(to_cot(annotations), indent=1, ensure_ascii=False))


def load_cot(
    path: str | os.PathLike, num_frames: Mapping[int, int] | Callable[[int], int] | None = None
) -> list[EpisodeAnnotation]:
    with open(path, encoding="utf-8") as f:
        try:
            data = json.load(f)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: invalid JSON ({err})") from err
    return from_cot(data, num_frames)
