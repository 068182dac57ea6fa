"""Embodied reasoning content R and its text layout (paper Sec. 3.2, appendix "More Reasoning Examples").

The paper's reasoning has four fields: a scene description, a high-level plan, a historical summary
("What I have done") and the next step ("Now I need to"). Interaction adds the robot's question and
the human's answer (or an unprompted human interjection); visual grounding uses a single sentence
("I need to pick up the blue cube, which is ...") kept in ``free_text``.

Text layout, one field per line, in this order (absent fields are left out)::

    I need to pick up the blue cube, which is ...          <- free_text
    Scene description: The cube is on the left.
    Plan: 1. Pick up the cube. 2. Put it in the bowl.
    What I have done: Nothing.                             <- or "1. Pick up the cube."
    Now I need to: Pick up the cube.
    Human interjection: Use the red one instead.
    Robot question: Which bowl should I use?
    Human answer: The green one.

>>> r = ReasoningContent(scene="A cube.", plan=("Pick it.",), history=(), next_step="Pick it.")
>>> ReasoningContent.parse(r.render()).content == r
True
"""

from __future__ import annotations

import re
from dataclasses import dataclass, fields, replace

# Line labels, in render order. ``free_text`` has no label: it is the text before the first label.
SCENE_LABEL = "Scene description:"
PLAN_LABEL = "Plan:"
HISTORY_LABEL = "What I have done:"
NEXT_LABEL = "Now I need to:"
INTERJECTION_LABEL = "Human interjection:"
QUESTION_LABEL = "Robot question:"
ANSWER_LABEL = "Human answer:"
NOTHING = "Nothing."

_LABELS: tuple[tuple[str, str], ...] = (
    ("scene", SCENE_LABEL),
    ("plan", PLAN_LABEL),
    ("history", HISTORY_LABEL),
    ("next_step", NEXT_LABEL),
    ("human_interjection", INTERJECTION_LABEL),
    ("robot_question", QUESTION_LABEL),
    ("human_answer", ANSWER_LABEL),
)
_LABEL_OF = dict(_LABELS)
# The four fields of the paper's reasoning tuple (D_j, P, H_j, X_j); ``parse`` reports these as missing.
CORE_FIELDS: tuple[str, ...] = ("scene", "plan", "history", "next_step")
TEXT_FIELDS: tuple[str, ...] = (
    "scene",
    "next_step",
    "robot_question",
    "human_answer",
    "human_interjection",
    "free_text",
)
_LABEL_RE = re.compile(
    r"^\s*(" + "|".join(re.escape(label[:-1]) for _, label in _LABELS) + r")\s*:\s*(.*)$", re.IGNORECASE
)


def _check_step(name: str, step: str) -> None:
    if not isinstance(step, str):
        raise TypeError(f"ReasoningContent.{name}: steps must be str, got {type(step).__name__}")
    if step != step.strip() or not step:
        raise ValueError(f"ReasoningContent.{name}: step {step!r} is empty or has outer whitespace")
    if "\n" in step:
        raise ValueError(f"ReasoningContent.{name}: step {step!r} contains a newline")
    _check_no_label(name, step)


def _check_no_label(name: str, text: str) -> None:
    m = _INLINE_RE.search(text)
    if m is not None:
        raise ValueError(
            f"ReasoningContent.{name}: {text!r} contains the field label {m.group(1)!r}, "
            "which would not parse back"
        )


def render_steps(steps: tuple[str, ...]) -> str:
    """``("a", "b") -> "1. a 2. b"`` (the paper's numbered-step layout)."""
    return " ".join(f"{i}. {s}" for i, s in enumerate(steps, start=1))


def parse_steps(text: str) -> tuple[tuple[str, ...], bool]:
    """Inverse of ``render_steps``: split on the markers ``1.``, `` 2.``, ... in sequence.

    Only the next expected number is treated as a marker, so ``"1. Pour 2.5 ml 2. Stir"`` splits
    into ``("Pour 2.5 ml", "Stir")``. Returns ``(steps, well_formed)``; text without a leading ``1.``
    becomes one step and ``well_formed`` is False.
    """
    text = text.strip()
    if not text:
        return (), True
    m = re.match(r"1\.\s+", text)
    if m is None:
        return (text,), False
    steps: list[str] = []
    pos = m.end()
    n = 2
    while True:
        nxt = re.compile(rf"\s{n}\.\s+").search(text, pos)
        if nxt is None:
            steps.append(text[pos:].strip())
            break
        steps.append(text[pos : nxt.start()].strip())
        pos = nxt.end()
        n += 1
    well_formed = all(steps)
    return tuple(s for s in steps if s), well_formed


@dataclass(frozen=True)
class ParseResult:
    """What ``ReasoningContent.parse`` read.

    ``missing`` names the ``required`` fields that were not found, ``problems`` describes text that
    was read only approximately (e.g. a plan without step numbers), ``ok`` is True when nothing is
    missing and there were no problems.
    """

    content: ReasoningContent
    missing: tuple[str, ...]
    problems: tuple[str, ...] = ()
    truncated: bool = False
    """The text went on past a repeated label and was read up to it (``parse(stop_at_repeat=True)``)."""

    @property
    def ok(self) -> bool:
        return not self.missing and not self.problems


@dataclass(frozen=True)
class ReasoningContent:
    """The reasoning content R (paper Sec. 3.2): scene description, plan, history, next step.

    ``history`` is the ordered list of completed plan steps; an empty history renders as
    "What I have done: Nothing." when the content has both a plan and a next step (the four-field
    layout) and is left out otherwise (grounding and plan-only reasoning). Each text field is a
    single line.
    """

    scene: str | None = None
    plan: tuple[str, ...] = ()
    history: tuple[str, ...] = ()
    next_step: str | None = None
    robot_question: str | None = None
    human_answer: str | None = None
    human_interjection: str | None = None
    free_text: str | None = None

    def __post_init__(self) -> None:
        for name in ("plan", "history"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))
                value = tuple(value)
            if not isinstance(value, tuple):
                raise TypeError(f"ReasoningContent.{name} must be a tuple of str, got {type(value).__name__}")
            for i, step in enumerate(value, start=1):
                _check_step(name, step)
                if re.search(rf"\s{i + 1}\.(\s|$)", step):
                    raise ValueError(
                        f"ReasoningContent.{name}: step {i} {step!r} contains the marker '{i + 1}.', "
                        "which would split it on parsing"
                    )
        for name in TEXT_FIELDS:
            value = getattr(self, name)
            if value is None:
                continue
            if not isinstance(value, str):
                raise TypeError(f"ReasoningContent.{name} must be str or None, got {type(value).__name__}")
            if "\n" in value:
                raise ValueError(f"ReasoningContent.{name} contains a newline: {value!r}")
            if value != value.strip() or not value:
                raise ValueError(f"ReasoningContent.{name} is empty or has outer whitespace: {value!r}")
            _check_no_label(name, value)
        if self.free_text is not None and _LABEL_RE.match(self.free_text):
            raise ValueError(f"ReasoningContent.free_text starts with a field label: {self.free_text!r}")

    # ------------------------------------------------------------------ text
    def render(self) -> str:
        """The paper's text layout, one field per line (see the module docstring)."""
        lines: list[str] = []
        if self.free_text is not None:
            lines.append(self.free_text)
        if self.scene is not None:
            lines.append(f"{SCENE_LABEL} {self.scene}")
        if self.plan:
            lines.append(f"{PLAN_LABEL} {render_steps(self.plan)}")
        if self.history:
            lines.append(f"{HISTORY_LABEL} {render_steps(self.history)}")
        elif self.next_step is not None and self.plan:
            lines.append(f"{HISTORY_LABEL} {NOTHING}")
        if self.next_step is not None:
            lines.append(f"{NEXT_LABEL} {self.next_step}")
        for name in ("human_interjection", "robot_question", "human_answer"):
            value = getattr(self, name)
            if value is not None:
                lines.append(f"{_LABEL_OF[name]} {value}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.render()

    @property
    def is_empty(self) -> bool:
        return self == ReasoningContent()

    @classmethod
    def parse(
        cls, text: str, required: tuple[str, ...] = CORE_FIELDS, stop_at_repeat: bool = False
    ) -> ParseResult:
        """Read text in the layout of ``render``; never raises.

        Labels are matched case-insensitively at line starts; a line without a label continues the
        previous field (or ``free_text`` before any label). Inline layouts where all fields sit on
        one line (``"Scene description: ... Plan: 1. ..."``) are split at the labels too. Repeated
        labels keep the first occurrence and are reported as a problem; with ``stop_at_repeat`` the
        first repeated label ends the text instead (generated reasoning that ran past its end
        without an end token; ``ParseResult.truncated``). ``required`` lists the fields reported as
        ``missing``.
        """
        problems: list[str] = []
        if not isinstance(text, str):
            return ParseResult(cls(), tuple(required), (f"expected str, got {type(text).__name__}",))
        text = _split_inline_labels(text)
        values: dict[str, list[str]] = {}
        order: list[str] = []
        current = "free_text"
        truncated = False
        for raw in text.splitlines():
            line = raw.strip()
            if not line:
                continue
            m = _LABEL_RE.match(line)
            if m is not None:
                name = _name_of_label(m.group(1))
                if name in values:
                    if stop_at_repeat:
                        truncated = True
                        break
                    problems.append(f"repeated field {name!r}: later occurrence ignored")
                    current = "_ignored"
                    continue
                current = name
                values[current] = []
                order.append(current)
                if m.group(2).strip():
                    values[current].append(m.group(2).strip())
                continue
            if current == "_ignored":
                continue
            values.setdefault(current, []).append(line)

        kwargs: dict[str, object] = {}
        for name, parts in values.items():
            joined = " ".join(parts).strip()
            if name in ("plan", "history"):
                if name == "history" and joined.rstrip(".").lower() == "nothing":
                    kwargs[name] = ()
                    continue
                steps, well_formed = parse_steps(joined)
                if not well_formed:
                    problems.append(f"{name} is not a numbered list: {joined!r}")
                kwargs[name] = tuple(_clean(s) for s in steps if _clean(s))
            elif joined:
                kwargs[name] = _clean(joined)
            else:
                problems.append(f"field {name!r} is empty")
        if "free_text" in kwargs and _LABEL_RE.match(str(kwargs["free_text"])):
            kwargs.pop("free_text")
        try:
            content = cls(**kwargs)  # type: ignore[arg-type]
        except (TypeError, ValueError) as err:  # defensive: every value above is a clean single line
            problems.append(f"could not build content: {err}")
            content = cls()
        present = set(values)
        missing = tuple(name for name in required if name not in present)
        return ParseResult(content, missing, tuple(problems), truncated)

    # ------------------------------------------------------------------ dict form
    def to_dict(self) -> dict:
        out: dict = {}
        for f in fields(self):
            if f.name.startswith("_"):
                continue
            value = getattr(self, f.name)
            if f.name in ("plan", "history"):
                out[f.name] = list(value)
            elif value is not None:
                out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: dict, where: str = "reasoning") -> ReasoningContent:
        if not isinstance(data, dict):
            raise ValueError(f"{where}: expected a mapping of reasoning fields, got {type(data).__name__}")
        known = {f.name for f in fields(cls) if not f.name.startswith("_")}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{where}: unknown reasoning field(s) {unknown}; known: {sorted(known)}")
        kwargs = dict(data)
        for name in ("plan", "history"):
            if name in kwargs:
                if not isinstance(kwargs[name], list | tuple):
                    raise ValueError(f"{where}.{name}: expected a list of steps")
                kwargs[name] = tuple(kwargs[name])
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: {err}") from err

    def with_(self, **changes) -> ReasoningContent:
        """A copy with fields replaced (``dataclasses.replace``)."""
        return replace(self, **changes)


def _name_of_label(label: str) -> str:
    key = label.strip().lower()
    for name, full in _LABELS:
        if full[:-1].lower() == key:
            return name
    return "free_text"  # unreachable: the regex only matches known labels


def _clean(text: str) -> str:
    return " ".join(text.split())


_INLINE_RE = re.compile(r"\s+(?=(" + "|".join(re.escape(label) for _, label in _LABELS) + r"))")


def _split_inline_labels(text: str) -> str:
    """Put every label that follows whitespace mid-line at the start of its own line."""
    return _INLINE_RE.sub("\n", text)
