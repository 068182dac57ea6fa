"""Prefix text: instruction, interaction turns and the reasoning in force (paper Sec. 3.1, Fig. 3).

"When human interaction occurs, any interaction text will be consistently added to the language
instruction in subsequent steps" (Sec. 3.1). The prefix text is therefore::

    Instruction: Dip the beef for me.
    Human: Could you also dip another vegetable for me?
    Robot: Sure! Would you like green bok choy or cabbage?
    Human: I want some green bok choy.
    Scene description: ...                  <- ReasoningContent.render()
    ...

The tokenizer adds ``[BOS]`` before and ``[EOP]`` after it.

>>> prefix_text("Stack the cubes.", [human_line("Red first.")], None)
'Instruction: Stack the cubes.\\nHuman: Red first.'
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from onetwovla.data.reasoning import ReasoningContent

INSTRUCTION_LABEL = "Instruction:"
HUMAN_LABEL = "Human:"
ROBOT_LABEL = "Robot:"


def human_line(text: str) -> str:
    """An interaction turn spoken by the human: ``"Human: <text>"``."""
    return f"{HUMAN_LABEL} {_one_line(text)}"


def robot_line(text: str) -> str:
    """An interaction turn spoken by the robot (its question): ``"Robot: <text>"``."""
    return f"{ROBOT_LABEL} {_one_line(text)}"


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def instruction_text(instruction: str, interaction: Sequence[str] = ()) -> str:
    """``"Instruction: ..."`` followed by one line per interaction turn."""
    lines = [f"{INSTRUCTION_LABEL} {_one_line(instruction)}"]
    for turn in interaction:
        turn = _one_line(turn)
        if turn:
            lines.append(turn)
    return "\n".join(lines)


def prefix_text(
    instruction: str,
    interaction: Sequence[str] = (),
    reasoning: ReasoningContent | str | None = None,
) -> str:
    """Text of the prefix: instruction, interaction turns (already labelled, see ``human_line`` /
    ``robot_line``), then the reasoning R in force (left out when None or empty)."""
    head = instruction_text(instruction, interaction)
    if reasoning is None:
        return head
    body = reasoning.render() if isinstance(reasoning, ReasoningContent) else str(reasoning).strip()
    return f"{head}\n{body}" if body else head


def context_text(
    reasoning: ReasoningContent | str | None, keep_scene: bool = True, keep_plan: bool = True
) -> ReasoningContent | str | None:
    """The reasoning in force as the prefix carries it: unchanged, or without its scene description
    (``keep_scene=False``, ``OneTwoVLAConfig.context_scene``) and/or its plan (``keep_plan=False``,
    ``OneTwoVLAConfig.context_plan``: history, next step and dialogue remain; a plan without a next
    step is kept, it is then the only command). Text is parsed leniently first; a next-step command
    (text without field labels) is left as it is."""
    if (keep_scene and keep_plan) or reasoning is None:
        return reasoning
    content = reasoning
    if isinstance(reasoning, str):
        parsed = ReasoningContent.parse(reasoning, required=())
        if not parsed.ok:
            return reasoning
        content = parsed.content
    changes: dict = {}
    if not keep_scene and content.scene is not None:
        changes["scene"] = None
    if not keep_plan and content.plan and content.next_step is not None:
        changes["plan"] = ()
    return content.with_(**changes) if changes else reasoning


@dataclass(frozen=True)
class PrefixParts:
    """``split_prefix_text`` result: the instruction, the interaction turns and the reasoning text."""

    instruction: str | None
    interaction: tuple[str, ...]
    reasoning_text: str


def split_prefix_text(text: str) -> PrefixParts:
    """Inverse of ``prefix_text`` (never raises): leading ``Instruction:`` line, then ``Human:`` /
    ``Robot:`` lines, then the reasoning text. Used to read the authors' ``*_w_instruction`` strings."""
    lines = [ln.strip() for ln in str(text).splitlines()]
    lines = [ln for ln in lines if ln]
    instruction: str | None = None
    interaction: list[str] = []
    i = 0
    if i < len(lines) and lines[i].lower().startswith(INSTRUCTION_LABEL.lower()):
        head = lines[i][len(INSTRUCTION_LABEL) :].strip()
        # the authors' strings may continue the instruction and the reasoning on the same line
        instruction, rest = _split_instruction_line(head)
        if rest:
            lines.insert(i + 1, rest)
        i += 1
    while i < len(lines) and (
        lines[i].lower().startswith(HUMAN_LABEL.lower()) or lines[i].lower().startswith(ROBOT_LABEL.lower())
    ):
        interaction.append(lines[i])
        i += 1
    return PrefixParts(instruction, tuple(interaction), "\n".join(lines[i:]))


def _split_instruction_line(head: str) -> tuple[str, str]:
    from onetwovla.data.reasoning import _INLINE_RE  # labels that may follow on the same line

    m = _INLINE_RE.search(head)
    if m is None:
        return head, ""
    return head[: m.start()].strip(), head[m.start() :].strip()
