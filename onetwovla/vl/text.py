"""Instruction-reasoning pairs for synthetic tabletop images (paper Sec. 3.3, appendix "Synthetic
Vision-Language Data Examples").

Two kinds, as in the paper:

* **visual grounding**: 17 pairs per image, 2 by direct name, 5 by spatial relation, 5 by attribute,
  5 by semantic feature (``GROUNDING_COUNTS``). The instruction refers to one object of the scene
  implicitly; the reasoning names it and adds what the instruction did not say ("I need to pick up
  the globe, which is behind the book and shows the countries of the world."). Phrases come from
  the grounding task's own reference generator (``onetwovla.envs.tasks.grounding.references``) so
  synthetic and robot reasoning read the same; instructions are phrased with more verbs.
* **long-horizon**: one instruction with a multi-step objective over the objects on the table and
  the four-field reasoning of the robot data's first step (scene description, plan, nothing done
  yet, next step). With ``interaction`` the instruction is ambiguous: the robot asks, the human
  answers, and the plan after the answer replaces the provisional one (paper appendix, plan
  augmentation for human-robot interaction).

Every pair is an ``onetwovla.data.annotation.GroundingAlternative`` (instruction, reasoning in force,
updated reasoning), the vision-language pair format of the data layer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from onetwovla.data.annotation import GroundingAlternative
from onetwovla.data.reasoning import ReasoningContent
from onetwovla.envs.language import join_and, join_names, relation, side_phrase, table_area
from onetwovla.envs.tasks.grounding import REFERENCE_TYPES, references

GROUNDING_COUNTS: dict[str, int] = {"name": 2, "spatial": 5, "attribute": 5, "semantic": 5}
"""Pairs per grounding image by reference type (paper appendix: 2 / 5 / 5 / 5 = 17)."""

NAME_TEMPLATES = (
    "Pick up the {n}.",
    "Bring me the {n}.",
    "Can you pass me the {n}?",
    "Hand me the {n}, please.",
    "Could you give me the {n}?",
)
PHRASE_TEMPLATES = (
    "Pick up the object which {p}.",
    "Hand me the object which {p}.",
    "Give me the object which {p}.",
    "Could you pass me the item which {p}?",
    "I need the object which {p}.",
    "Please bring me the thing which {p}.",
)
_PHRASE_PREFIXES = ("Pick up the object which ", "Hand me the object which ", "Give me the object which ")


class NoPairs(ValueError):
    """A layout offers no unique reference of some type (the generator draws another layout)."""


@dataclass(frozen=True)
class TextPairs:
    """The pairs of one image: ``kind`` is ``grounding`` or ``long_horizon``; ``types`` gives each
    pair's reference type (``name`` / ``spatial`` / ``attribute`` / ``semantic`` / ``plan`` /
    ``ask`` / ``answer``)."""

    kind: str
    pairs: tuple[GroundingAlternative, ...]
    types: tuple[str, ...]
    interaction: bool = False
    template: str = ""


def _phrase_of(instruction: str) -> str:
    for p in _PHRASE_PREFIXES:
        if instruction.startswith(p):
            return instruction[len(p) :].rstrip(".")
    raise ValueError(f"unexpected grounding instruction layout: {instruction!r}")


def _pick(rng: np.random.Generator, candidates: list[tuple[str, str, str]], k: int) -> list[tuple[str, str]]:
    """``k`` (instruction, reasoning) pairs from (phrase key, instruction, reasoning) candidates:
    distinct phrases first (in random order), then further phrasings of them."""
    order = [candidates[i] for i in rng.permutation(len(candidates))]
    seen: set[str] = set()
    first, rest = [], []
    for key, ins, rea in order:
        (rest if key in seen else first).append((ins, rea))
        seen.add(key)
    chosen = (first + rest)[:k]
    if len(chosen) < k:
        raise NoPairs(f"only {len(chosen)} distinct pairs, {k} needed")
    return chosen


def grounding_pairs(
    positions: dict[str, np.ndarray], rng: np.random.Generator, counts: dict[str, int] = GROUNDING_COUNTS
) -> TextPairs:
    """The grounding pairs of one layout (``positions``: object name -> xyz), ``counts`` per type."""
    pools: dict[str, list[tuple[str, str, str]]] = {t: [] for t in REFERENCE_TYPES}
    for target in positions:
        refs = references(positions, target)
        name_reason = refs["name"][0][1]
        for tpl in NAME_TEMPLATES:
            pools["name"].append((target, tpl.format(n=target), name_reason))
        for kind in ("spatial", "attribute", "semantic"):
            for ins, rea in refs[kind]:
                phrase = _phrase_of(ins)
                for tpl in PHRASE_TEMPLATES:
                    pools[kind].append((phrase, tpl.format(p=phrase), rea))
    pairs: list[GroundingAlternative] = []
    types: list[str] = []
    for kind in REFERENCE_TYPES:
        n = counts.get(kind, 0)
        if n <= 0:
            continue
        try:
            chosen = _pick(rng, pools[kind], n)
        except NoPairs as err:
            raise NoPairs(f"{kind}: {err}") from None
        for ins, rea in chosen:
            pairs.append(GroundingAlternative(ins, None, ReasoningContent(free_text=rea)))
            types.append(kind)
    return TextPairs("grounding", tuple(pairs), tuple(types))


# ---------------------------------------------------------------------- long-horizon
def scene_description(positions: dict[str, np.ndarray]) -> str:
    """Where every object lies, in the words of the tasks' scene descriptions."""
    parts = [f"The {n} is {side_phrase(p)}." for n, p in positions.items()]
    return " ".join(parts)


_AREAS = {
    "left": "on the left side of the table",
    "right": "on the right side of the table",
    "front": "at the front of the table",
    "back": "at the back of the table",
    "center": "in the center of the table",
}


def _lh_sort(names: list[str], positions, rng) -> tuple[str, tuple[str, ...]]:
    side = ("left", "right")[int(rng.integers(2))]
    # "left" is +y (the base camera's left): line up from one side to the other
    order = sorted(names, key=lambda n: -positions[n][1] if side == "left" else positions[n][1])
    other = "right" if side == "left" else "left"
    instruction = f"Line up the {join_and(order)} from {side} to {other}."
    steps = []
    for i, n in enumerate(order):
        steps.append(f"Pick up the {n}.")
        spot = "at the front left of the table" if side == "left" else "at the front right of the table"
        steps.append(f"Place the {n} {spot}." if i == 0 else f"Place the {n} next to the {order[i - 1]}.")
    return instruction, tuple(steps)


def _lh_move_to(names: list[str], positions, rng) -> tuple[str, tuple[str, ...]]:
    area = ("left", "right", "front", "back", "center")[int(rng.integers(5))]
    movers = [n for n in names if area not in table_area(positions[n])] or list(names)
    movers = movers[:3]
    where = _AREAS[area]
    instruction = f"Gather the {join_and(movers)} {where}."
    steps = []
    for n in movers:
        steps += [f"Pick up the {n}.", f"Place the {n} {where}."]
    return instruction, tuple(steps)


def _lh_hand_over(names: list[str], positions, rng) -> tuple[str, tuple[str, ...]]:
    k = min(len(names), int(rng.integers(2, 4)))
    chosen = names[:k]
    instruction = "Hand me the " + ", then the ".join(chosen) + "."
    steps = []
    for n in chosen:
        steps += [f"Pick up the {n}.", f"Hand the {n} to the person."]
    return instruction, tuple(steps)


def _lh_swap(names: list[str], positions, rng) -> tuple[str, tuple[str, ...]]:
    a, b = names[0], names[1]
    instruction = f"Swap the places of the {a} and the {b}."
    steps = (
        f"Pick up the {a}.",
        f"Place the {a} in the center of the table.",
        f"Pick up the {b}.",
        f"Place the {b} where the {a} was.",
        f"Pick up the {a}.",
        f"Place the {a} where the {b} was.",
    )
    return instruction, steps


def _lh_next_to(names: list[str], positions, rng) -> tuple[str, tuple[str, ...]]:
    anchor = names[0]
    movers = names[1 : 1 + min(2, len(names) - 1)]
    instruction = f"Put the {join_and(movers)} next to the {anchor}."
    steps = []
    for n in movers:
        rel = relation(positions[n], positions[anchor], 0.0) or "near"
        steps += [f"Pick up the {n}, which is {rel} the {anchor}.", f"Place the {n} next to the {anchor}."]
    return instruction, tuple(steps)


def _lh_tidy(names: list[str], positions, rng) -> tuple[str, tuple[str, ...]]:
    side = ("left", "right")[int(rng.integers(2))]
    other = "right" if side == "left" else "left"
    movers = [n for n in names if side in table_area(positions[n])] or names[:2]
    instruction = f"Clear the {side} side of the table."
    steps = []
    for n in movers:
        steps += [f"Pick up the {n}.", f"Place the {n} on the {other} side of the table."]
    return instruction, tuple(steps)


LONG_HORIZON_TEMPLATES = {
    "line_up": _lh_sort,
    "gather": _lh_move_to,
    "hand_over": _lh_hand_over,
    "swap": _lh_swap,
    "next_to": _lh_next_to,
    "clear_side": _lh_tidy,
}


def long_horizon_pairs(
    positions: dict[str, np.ndarray], rng: np.random.Generator, interaction: bool = False
) -> TextPairs:
    """One long-horizon pair (two with ``interaction``: the question, then the plan after the answer)."""
    names = [list(positions)[i] for i in rng.permutation(len(positions))]
    scene = scene_description(positions)
    if interaction:
        return _interaction_pairs(names, positions, scene, rng)
    template = list(LONG_HORIZON_TEMPLATES)[int(rng.integers(len(LONG_HORIZON_TEMPLATES)))]
    instruction, steps = LONG_HORIZON_TEMPLATES[template](names, positions, rng)
    r = ReasoningContent(scene=scene, plan=steps, history=(), next_step=steps[0])
    return TextPairs(
        "long_horizon", (GroundingAlternative(instruction, None, r),), ("plan",), False, template
    )


ASK_STEP = "Ask the person which object they want."


def _interaction_pairs(names: list[str], positions, scene: str, rng: np.random.Generator) -> TextPairs:
    """Ambiguous request -> question (provisional plan P_pre) -> answer -> plan P_post.

    Paper appendix (plan augmentation, HRI): the reasoning tuple becomes (D, P_j, H_j, X_j, Q_j, A_j);
    before the dialogue P_j = P_pre, after the answer P_post replaces the remaining substeps, the
    history records the newly acquired information and the next step follows the answer.
    """
    options = names[: min(len(names), int(rng.integers(2, 4)))]
    choice = options[int(rng.integers(len(options)))]
    style = int(rng.integers(3))
    if style == 0:
        instruction = "Hand me one of the things on the table."
    elif style == 1:
        instruction = "Could you bring me something from the table?"
    else:
        instruction = "I need one of these objects, please."
    question = f"Which one would you like: {join_names([f'the {o}' for o in options])}?"
    answer = ("The {c}, please.", "I want the {c}.", "Give me the {c}.")[int(rng.integers(3))].format(
        c=choice
    )
    pre = (ASK_STEP, "Pick up the object the person chose.", "Hand the object to the person.")
    r_pre = ReasoningContent(scene=scene, plan=pre, history=(), next_step=ASK_STEP, robot_question=question)
    post = (f"Pick up the {choice}.", f"Hand the {choice} to the person.")
    where = side_phrase(positions[choice])
    heard = f"The person wants the {choice}, which is {where}."
    r_post = ReasoningContent(scene=scene, plan=post, history=(heard,), next_step=post[0])
    pairs = (
        GroundingAlternative(instruction, None, r_pre),
        GroundingAlternative(instruction, r_pre.with_(human_answer=answer), r_post),
    )
    return TextPairs("long_horizon", pairs, ("ask", "answer"), True, "interaction")


def count_types(all_types: Sequence[Sequence[str]]) -> dict[str, int]:
    """Total pairs per reference type over many images."""
    out: dict[str, int] = {}
    for ts in all_types:
        for t in ts:
            out[t] = out.get(t, 0) + 1
    return out
