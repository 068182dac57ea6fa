"""Small synthetic episodes (random arrays + handmade interval annotations) for tests and benchmarks.

They exercise every interval type of the paper's robot data (appendix "Robot Data Intervals"): a
first reasoning interval, acting intervals with outdated reasoning, subtask reasoning intervals, a
robot question, a human intervention, visual-grounding alternatives, and the final interval.
"""

from __future__ import annotations

import numpy as np

from onetwovla.data.annotation import (
    ACTING,
    REASONING,
    EpisodeAnnotation,
    GroundingAlternative,
    Interval,
    Intervention,
    Question,
)
from onetwovla.data.prompt import human_line, robot_line
from onetwovla.data.reasoning import ReasoningContent

PLAN = ("Pick up the red cube.", "Put the red cube in the bowl.", "Pick up the blue cube.")


def _reasoning(
    done: int, plan: tuple[str, ...] = PLAN, scene: str = "The red cube is left of the bowl."
) -> ReasoningContent:
    nxt = plan[done] if done < len(plan) else "Nothing, the task is done."
    return ReasoningContent(scene=scene, plan=plan, history=plan[:done], next_step=nxt)


def long_horizon_annotation(
    episode: int = 0, num_frames: int = 60, interaction: str | None = None
) -> EpisodeAnnotation:
    """Reasoning/acting intervals after each of the plan's subtasks, with outdated reasoning in the
    acting intervals. ``interaction`` = "question" puts a robot question in the second reasoning
    interval, "intervention" a human intervention there."""
    k = len(PLAN)
    seg = num_frames // (k + 1)
    if seg < 4:
        raise ValueError(f"num_frames={num_frames} is too short for {k + 1} segments of at least 4 frames")
    r_len = max(2, seg // 4)
    instruction = "Put the red cube in the bowl, then pick up the blue cube."
    intervals: list[Interval] = []
    prev: ReasoningContent | None = None
    prev_ref: tuple[int, int] | None = None
    older: ReasoningContent | None = None
    older_ref: tuple[int, int] | None = None
    turns: tuple[str, ...] = ()
    for j in range(k + 1):
        start = j * seg
        r_end = start + r_len
        end = num_frames if j == k else (j + 1) * seg
        updated = _reasoning(j)
        question = intervention = None
        if j == 1 and interaction == "question":
            updated = updated.with_(robot_question="Which bowl should I use?")
            question = Question(
                "Which bowl should I use?",
                "The green one.",
                _reasoning(j).with_(human_answer="The green one."),
            )
        elif j == 1 and interaction == "intervention":
            intervention = Intervention("Use the green bowl instead.")
            updated = updated.with_(human_interjection="Use the green bowl instead.")
        final = j == k
        intervals.append(
            Interval(
                REASONING,
                start,
                end if final else r_end,
                reasoning=prev,
                updated=updated,
                reference=prev_ref,
                interaction=turns,
                question=question,
                intervention=intervention,
            )
        )
        if question is not None:
            turns = (*turns, robot_line(question.question), human_line(question.answer))
            updated = question.after_answer
        if intervention is not None:
            turns = (*turns, human_line(intervention.utterance))
        older, older_ref = prev, prev_ref
        prev, prev_ref = updated, (start, r_end)
        if not final:
            intervals.append(
                Interval(
                    ACTING,
                    r_end,
                    end,
                    reasoning=prev,
                    reference=prev_ref,
                    outdated=older,
                    outdated_reference=older_ref if older is not None else None,
                    interaction=turns,
                )
            )
    return EpisodeAnnotation(episode, num_frames, instruction, tuple(intervals))


def grounding_annotation(episode: int = 0, num_frames: int = 30) -> EpisodeAnnotation:
    """Single-Env grounding (paper Sec. 4.4): a first reasoning interval with alternatives, then acting."""
    cut = max(2, num_frames // 5)
    names = ("Pick up the blue cube.", "Pick up the object left of the bowl.", "Pick up the blue object.")
    reasons = tuple(
        ReasoningContent(free_text=f"I need to pick up the blue cube, which is {w}.")
        for w in ("left of the bowl", "the cube next to the bowl", "coloured blue")
    )
    first = Interval(
        REASONING, 0, cut, grounding=tuple(GroundingAlternative(n, None, r) for n, r in zip(names, reasons))
    )
    second = Interval(
        ACTING,
        cut,
        num_frames,
        reference=(0, cut),
        grounding=tuple(GroundingAlternative(n, r, None) for n, r in zip(names, reasons)),
    )
    return EpisodeAnnotation(episode, num_frames, names[0], (first, second))


def vision_language_annotation(episode: int = 0, num_frames: int = 1) -> EpisodeAnnotation:
    """Vision-language pairs (instruction -> reasoning) over ``num_frames`` images, no actions."""
    alts = (
        GroundingAlternative(
            "Pick up the blue cube.", None, ReasoningContent(free_text="I need to pick up the blue cube.")
        ),
        GroundingAlternative(
            "Make a drink.", None, ReasoningContent(scene="A cup.", plan=("Pour juice.", "Add ice."))
        ),
    )
    return EpisodeAnnotation(
        episode, num_frames, alts[0].instruction, (Interval(REASONING, 0, num_frames, grounding=alts),), True
    )


def random_frames(
    num_frames: int,
    rng: np.random.Generator,
    image_size: int = 64,
    cameras: int = 2,
    max_objects: int = 4,
    object_dim: int = 8,
    proprio_dim: int = 7,
    action_dim: int = 7,
) -> dict[str, np.ndarray]:
    """Random per-frame arrays in the dataset layout: ``images`` (T, C, H, W, 3) uint8, ``objects``
    (T, K, D_obj), ``proprio`` (T, D_s) and ``action`` (T, D_a) float32; proprio follows a random walk
    so history offsets are distinguishable."""
    images = rng.integers(0, 256, size=(num_frames, cameras, image_size, image_size, 3), dtype=np.uint8)
    objects = rng.normal(size=(num_frames, max_objects, object_dim)).astype(np.float32)
    objects[:, :, 0] = np.arange(1, max_objects + 1, dtype=np.float32)
    objects[:, :, 1] = 1.0
    proprio = np.cumsum(rng.normal(size=(num_frames, proprio_dim)), axis=0).astype(np.float32)
    action = rng.normal(size=(num_frames, action_dim)).astype(np.float32)
    return {"images": images, "objects": objects, "proprio": proprio, "action": action}
