"""Simulated human: asks, answers and interrupts (paper Sec. 4.3 and appendix "Long-horizon Tasks").

The human reacts to what the robot says through ``env.unwrapped.say(text)`` and speaks through the
``human_utterance`` observation (``utterance_count`` increments on every new utterance). An answer
comes only after the robot asked a matching question ("Which ...?"), a few frames later, as a
person would; an unprompted request or interruption comes when its trigger fires in the task state.

>>> h = Answerer(answer="I want some green bok choy.", keywords=("vegetable", "bok choy"))
>>> h.is_question("Sure! Would you like green bok choy, enoki mushrooms, or cabbage?")
True
>>> h.is_question("I will dip the beef.")
False
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

REPLY_DELAY = 3  # frames between the robot's question and the human's answer


@dataclass
class Answerer:
    """Answers once the robot asks a question that mentions one of ``keywords`` (or "which")."""

    answer: str
    keywords: tuple[str, ...]
    asked_at: int | None = None
    answered: bool = False

    def is_question(self, text: str) -> bool:
        t = text.lower()
        return "?" in t and ("which" in t or any(k.lower() in t for k in self.keywords))


@dataclass
class Trigger:
    """Says ``text`` (of ``kind`` ``request`` or ``intervention``) once ``when(env)`` holds."""

    text: str
    kind: str
    when: Callable[[object], bool]
    fired_at: int | None = None


@dataclass
class SimulatedHuman:
    """A scripted person: unprompted ``triggers`` plus ``answerers`` waiting for the robot's questions.

    An answerer becomes active only after the trigger listed in ``after`` has fired (or at once when
    ``after`` is None): the human answers the question about the vegetable only after having asked
    for one.
    """

    triggers: list[Trigger] = field(default_factory=list)
    answerers: list[tuple[Answerer, int | None]] = field(default_factory=list)
    heard: list[tuple[int, str]] = field(default_factory=list)

    def hear(self, env, text: str) -> None:
        self.heard.append((env.frame, text))
        for a, after in self.answerers:
            if a.answered or a.asked_at is not None:
                continue
            if after is not None and self.triggers[after].fired_at is None:
                continue
            if a.is_question(text):
                a.asked_at = env.frame

    def update(self, env) -> None:
        for a, _ in self.answerers:
            if a.asked_at is not None and not a.answered and env.frame - a.asked_at >= REPLY_DELAY:
                a.answered = True
                env.human_says(a.answer, kind="answer")
                env.on_human(a.answer, "answer")
                return
        for t in self.triggers:
            if t.fired_at is None and t.when(env):
                t.fired_at = env.frame
                env.human_says(t.text, kind=t.kind)
                env.on_human(t.text, t.kind)
                return
