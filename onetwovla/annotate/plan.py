"""The plan a dataset is annotated against, and its augmentation for recovery and interaction
(paper Sec. 3.2 and appendix "More Reasoning Examples", plan augmentation).

A plan is K ordered subtasks P = (p_1, ..., p_K). Annotation places a reasoning interval right after
each subtask completes (K + 1 intervals with the episode start). Recovery and human-robot
interaction extend P to an augmented plan P~ by inserting explicit substeps (detect failure,
retract, retry; ask question, receive answer), used to prompt the interval annotator so that
reasoning intervals align with these events; reasoning content is assembled back over P.

A plan file (JSON) the CLI reads::

    {"instruction": "Make me a plate of tomato-egg scramble.",
     "plan": ["Pour the oil into the cooking machine.", "..."],
     "interactions": [{"after": 1, "question": "Which cocktail would you like?", "answer": "Mojito.",
                       "plan": ["Pour the white rum into the glass.", "..."]}]}

``interactions[i].after`` is the number of subtasks done when the robot asks; ``plan`` is P_post,
the steps that replace the remaining ones once the answer is heard (omit it to keep P).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

GRASP = "grasp"
RELEASE = "release"
ANY = "any"

# The completion of a subtask is visible in the gripper: steps that end with the object set down
# finish with the gripper opening, steps that end holding something finish with it closing.
_RELEASE_VERBS = (
    "put",
    "place",
    "pour",
    "drop",
    "dip",
    "transfer",
    "insert",
    "hand",
    "give",
    "set",
    "return",
    "stack",
    "serve",
    "scoop",
    "throw",
    "hang",
    "release",
    "open",
)
_GRASP_VERBS = ("pick", "grasp", "grab", "take", "lift", "retrieve", "hold", "get", "fetch", "collect")


def completion_event(step: str) -> str:
    """``"release"``, ``"grasp"`` or ``"any"``: the gripper event expected when ``step`` is done,
    from its last action verb ("Pick up the cup and put it on the plate." -> release)."""
    words = re.findall(r"[a-z]+", step.lower())
    for w in reversed(words):
        if w in _RELEASE_VERBS:
            return RELEASE
        if w in _GRASP_VERBS:
            return GRASP
    return ANY


@dataclass(frozen=True)
class InteractionTurn:
    """The robot asks after ``after`` subtasks, the human answers; ``plan_after`` (P_post) replaces
    the remaining steps (empty: keep P)."""

    after: int
    question: str
    answer: str
    plan_after: tuple[str, ...] = ()


@dataclass(frozen=True)
class PlanSpec:
    """Instruction, plan P and interaction turns of a dataset (all its episodes share them)."""

    instruction: str
    plan: tuple[str, ...]
    interactions: tuple[InteractionTurn, ...] = ()
    recovery: bool = True
    """Insert failure / retract / retry substeps into the augmented plan and detect failures."""
    retry_template: str = "Retry: {step}"
    """Next step after a failure of ``step`` (paper: X_j = retry(p_k))."""
    failure_note: str = "But I notice that the last attempt failed."
    """Appended to the scene description of a failure interval."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "plan", tuple(self.plan))
        object.__setattr__(self, "interactions", tuple(self.interactions))
        if not self.instruction.strip():
            raise ValueError("plan: 'instruction' must be a non-empty string")
        if not self.plan or not all(isinstance(s, str) and s.strip() for s in self.plan):
            raise ValueError("plan: 'plan' must be a non-empty list of non-empty strings (the subtasks)")
        for i, turn in enumerate(self.interactions):
            if not 0 <= turn.after <= len(self.plan):  # asked before the remaining steps of P
                raise ValueError(
                    f"plan: interactions[{i}].after={turn.after} must be in [0, {len(self.plan)}]"
                )
            if not turn.question.strip() or not turn.answer.strip():
                raise ValueError(f"plan: interactions[{i}] needs a non-empty question and answer")

    @property
    def k(self) -> int:
        """Subtasks completed in a demonstration (P, with P_post replacing the rest after an answer)."""
        return len(self.executed())

    def executed(self) -> tuple[str, ...]:
        """The subtasks in the order a demonstration completes them."""
        steps = tuple(self.plan)
        for t in sorted(self.interactions, key=lambda t: t.after):
            if t.plan_after:
                steps = steps[: t.after] + tuple(t.plan_after)
        return steps

    def retry(self, step: str) -> str:
        s = step.rstrip(".")
        return self.retry_template.format(step=s[:1].lower() + s[1:]) + "."

    def augmented(self) -> list[tuple[str, str]]:
        """The augmented plan P~ as ``(label, text)``: ``done:<k>`` after subtask k (1-based),
        ``failure:<k>`` for an optional failure while doing it, ``question:<k>`` / ``answer:<k>``
        for an interaction after k subtasks."""
        out: list[tuple[str, str]] = []
        asks = {t.after: t for t in self.interactions}
        steps = self.executed()
        for k in range(len(steps) + 1):
            if k in asks:
                t = asks[k]
                out.append((f"question:{k}", f"Ask the human: {t.question}"))
                out.append((f"answer:{k}", f"Receive the answer: {t.answer}"))
            if k == len(steps):
                break
            step = steps[k]
            if self.recovery:
                out.append(
                    (
                        f"failure:{k + 1}",
                        f"(only if it happens) Detect a failure of: {step} Retract and retry.",
                    )
                )
            out.append((f"done:{k + 1}", step))
        return out

    @classmethod
    def from_dict(cls, d: dict, where: str = "plan") -> PlanSpec:
        if not isinstance(d, dict):
            raise ValueError(f"{where}: expected a JSON object with 'instruction' and 'plan'")
        known = {"instruction", "plan", "interactions", "recovery", "retry_template", "failure_note"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {unknown}; known: {sorted(known)}")
        for name in ("instruction", "plan"):
            if name not in d:
                raise ValueError(f"{where}: missing field {name!r}")
        turns = []
        for i, t in enumerate(d.get("interactions") or ()):
            try:
                turns.append(
                    InteractionTurn(
                        int(t["after"]), str(t["question"]), str(t["answer"]), tuple(t.get("plan", ()))
                    )
                )
            except (KeyError, TypeError) as err:
                raise ValueError(
                    f"{where}: interactions[{i}] needs 'after', 'question', 'answer' ({err})"
                ) from err
        kw = {k: d[k] for k in ("recovery", "retry_template", "failure_note") if k in d}
        try:
            return cls(str(d["instruction"]), tuple(d["plan"]), tuple(turns), **kw)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: {err}") from err


def load_plan(path: str | os.PathLike) -> PlanSpec:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: invalid JSON ({err})") from err
    return PlanSpec.from_dict(data, where=str(path))


@dataclass(frozen=True)
class ReasoningPoint:
    """Stage-1 output: a reasoning interval ``[start, end)`` and what it follows.

    ``kind``: ``start`` (episode start), ``subtask`` (``step`` subtasks are now done), ``failure``
    (while doing subtask ``step``; 1-based), ``question`` / ``answer`` (interaction after ``step``
    subtasks).
    """

    start: int
    end: int
    kind: str
    step: int
    score: float = 0.0
    evidence: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in ("start", "subtask", "failure", "question", "answer"):
            raise ValueError(f"ReasoningPoint: unknown kind {self.kind!r}")
        if self.end <= self.start:
            raise ValueError(f"ReasoningPoint: end {self.end} must exceed start {self.start}")
