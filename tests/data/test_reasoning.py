import random

import pytest

from onetwovla.data.prompt import human_line, prefix_text, robot_line, split_prefix_text
from onetwovla.data.reasoning import CORE_FIELDS, ReasoningContent, parse_steps, render_steps

PAPER_TEXT = (
    "Scene description: The beef is located on the bottom-right plate. The pot is in the center.\n"
    "Plan: 1. Put the beef into the hotpot strainer. 2. Put the green bok choy into the hotpot strainer.\n"
    "What I have done: Nothing.\n"
    "Now I need to: Put the beef into the hotpot strainer."
)


def test_paper_layout_renders_exactly():
    r = ReasoningContent(
        scene="The beef is located on the bottom-right plate. The pot is in the center.",
        plan=("Put the beef into the hotpot strainer.", "Put the green bok choy into the hotpot strainer."),
        history=(),
        next_step="Put the beef into the hotpot strainer.",
    )
    assert r.render() == PAPER_TEXT
    res = ReasoningContent.parse(PAPER_TEXT)
    assert res.ok and res.content == r


def test_history_renders_numbered():
    r = ReasoningContent(scene="s", plan=("a.", "b."), history=("a.",), next_step="b.")
    assert "What I have done: 1. a.\n" in r.render()


WORDS = ["cube", "bowl", "2.5", "left", "Red", "ml", "3.", "pour", "it", "then", "1.", "x:y", "green"]


def _random_text(rng: random.Random) -> str:
    return " ".join(rng.choice(WORDS) for _ in range(rng.randint(1, 6)))


def _random_steps(rng: random.Random) -> tuple[str, ...]:
    out = []
    for i in range(rng.randint(0, 4)):
        while True:
            s = _random_text(rng)
            try:
                ReasoningContent(plan=(*out, s))
                break
            except ValueError:
                continue
        out.append(s)
        del i
    return tuple(out)


def test_random_round_trip_is_lossless():
    rng = random.Random(0)
    names = ("scene", "next_step", "robot_question", "human_answer", "human_interjection", "free_text")
    for _ in range(300):
        kwargs = {n: _random_text(rng) for n in names if rng.random() < 0.5}
        kwargs["plan"] = _random_steps(rng)
        kwargs["history"] = _random_steps(rng)
        r = ReasoningContent(**kwargs)
        res = ReasoningContent.parse(r.render(), required=())
        assert res.content == r, r.render()
        assert res.ok
        assert ReasoningContent.from_dict(r.to_dict()) == r


def test_grounding_free_text():
    text = "I need to pick up the blue cube, which is left of the bowl."
    res = ReasoningContent.parse(text, required=())
    assert res.content == ReasoningContent(free_text=text) and res.ok
    assert ReasoningContent.parse(text).missing == CORE_FIELDS


@pytest.mark.parametrize(
    "text",
    [
        "",
        "Plan:",
        "Plan: pick things",
        "Scene description: a\nScene description: b",
        "\x00\x01 Now I need to:",
        "What I have done: 1.",
        "Plan: 1. 2. 3.",
        "random words Plan: 1. a 2.",
        "now i need to: lower case label",
        "Robot question:\n\n\nHuman answer: yes",
    ],
)
def test_parse_never_raises_on_garbage(text):
    res = ReasoningContent.parse(text)
    assert isinstance(res.content, ReasoningContent)
    assert isinstance(res.missing, tuple)


def test_parse_reports_missing_and_partial_generation():
    truncated = PAPER_TEXT.split("\nWhat I have")[0]  # generation stopped early
    res = ReasoningContent.parse(truncated)
    assert res.missing == ("history", "next_step")
    assert not res.ok
    assert res.content.scene.startswith("The beef")
    assert len(res.content.plan) == 2
    res = ReasoningContent.parse("Plan: pick things")
    assert res.problems and res.content.plan == ("pick things",)


def test_text_that_runs_past_its_end_is_read_up_to_the_repeated_label():
    # a generation that missed its end token: a complete R, then a second history and next step
    first = ReasoningContent.parse(PAPER_TEXT).content
    ran_on = PAPER_TEXT + "\nWhat I have done: Nothing.\nNow I need to: Something else."
    strict = ReasoningContent.parse(ran_on)
    assert not strict.ok and any("repeated field" in p for p in strict.problems)
    assert not strict.truncated
    read = ReasoningContent.parse(ran_on, stop_at_repeat=True)
    assert read.ok and read.truncated
    assert read.content == first
    # nothing after the repeat is read, not even a field seen for the first time
    read = ReasoningContent.parse(ran_on + "\nRobot: Which one?", stop_at_repeat=True)
    assert read.content.robot_question is None
    # text without a repeat is not marked truncated; a repeat before a field is complete stays missing
    assert not ReasoningContent.parse(PAPER_TEXT, stop_at_repeat=True).truncated
    early = PAPER_TEXT.split("\nWhat I have")[0] + "\nPlan: 1. Again."
    res = ReasoningContent.parse(early, stop_at_repeat=True)
    assert res.truncated and res.missing == ("history", "next_step") and not res.ok


def test_inline_layout_is_read():
    res = ReasoningContent.parse(PAPER_TEXT.replace("\n", " "))
    assert res.ok and res.content == ReasoningContent.parse(PAPER_TEXT).content


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scene": "two\nlines"},
        {"scene": " padded"},
        {"scene": ""},
        {"scene": "has Plan: inside"},
        {"plan": ("a 2. b",)},
        {"plan": "not a tuple"},
        {"free_text": "Plan: x"},
        {"next_step": 3},
    ],
)
def test_invalid_content_rejected(kwargs):
    with pytest.raises((ValueError, TypeError)):
        ReasoningContent(**kwargs)


def test_from_dict_unknown_field():
    with pytest.raises(ValueError, match="unknown reasoning field"):
        ReasoningContent.from_dict({"scene": "x", "mood": "happy"})


def test_steps_helpers():
    steps = ("Pour 2.5 ml.", "Stir 3 times.")
    assert parse_steps(render_steps(steps)) == (steps, True)


def test_prefix_text_layout_and_split():
    r = ReasoningContent(scene="s", plan=("a.",), next_step="a.")
    turns = (robot_line("Which one?"), human_line("The   red one."))
    text = prefix_text("Stack  the cubes.", turns, r)
    assert text.splitlines()[:3] == [
        "Instruction: Stack the cubes.",
        "Robot: Which one?",
        "Human: The red one.",
    ]
    parts = split_prefix_text(text)
    assert parts.instruction == "Stack the cubes."
    assert parts.interaction == ("Robot: Which one?", "Human: The red one.")
    assert ReasoningContent.parse(parts.reasoning_text).content == r
    assert prefix_text("Go.", (), None) == "Instruction: Go."
    assert prefix_text("Go.", (), ReasoningContent()) == "Instruction: Go."
    inline = split_prefix_text("Instruction: Go. Scene description: s")
    assert inline.instruction == "Go." and inline.reasoning_text == "Scene description: s"
