"""Words for places on the table, as the paper's scene descriptions use them.

Directions are those of the base camera, which faces the table from the robot's side: "left" is
+y, "back" (the top of the image) is +x.
"""

from __future__ import annotations

import numpy as np

ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh")
NUMBERS = (
    "zero",
    "one",
    "two",
    "three",
    "four",
    "five",
    "six",
    "seven",
    "eight",
    "nine",
    "ten",
    "eleven",
    "twelve",
)


def table_area(pos, x_mid: float = 0.10, y_mid: float = 0.0, margin: float = 0.06) -> str:
    """``"front-left"``-style area of the table, ``"center"`` near the middle."""
    dx, dy = pos[0] - x_mid, pos[1] - y_mid
    fb = "back" if dx > margin else "front" if dx < -margin else ""
    lr = "left" if dy > margin else "right" if dy < -margin else ""
    if fb and lr:
        return f"{fb}-{lr}"
    return fb or lr or "center"


def side_phrase(pos) -> str:
    """``"on the left side of the table"``, ``"at the front of the table"``, ``"in the center of the
    table"``."""
    area = table_area(pos)
    if area == "center":
        return "in the center of the table"
    if area in ("front", "back"):
        return f"at the {area} of the table"
    if area in ("left", "right"):
        return f"on the {area} side of the table"
    return f"on the {area} part of the table"


def relation(target, anchor, min_dist: float = 0.03) -> str | None:
    """Direction of ``target`` seen from ``anchor``: ``"to the left of"``, ``"behind"``,
    ``"to the right front of"``...; None when they are too close to tell."""
    dx, dy = target[0] - anchor[0], target[1] - anchor[1]
    if np.hypot(dx, dy) < min_dist:
        return None
    lr = "left" if dy > 0 else "right"
    fb = "back" if dx > 0 else "front"
    if abs(dy) > 2.0 * abs(dx):
        return f"to the {lr} of"
    if abs(dx) > 2.0 * abs(dy):
        return "behind" if fb == "back" else "in front of"
    return f"to the {lr} {fb} of"


def join_names(names: list[str]) -> str:
    """``["a", "b", "c"] -> "a, b, or c"``."""
    if len(names) == 1:
        return names[0]
    if len(names) == 2:
        return f"{names[0]} or {names[1]}"
    return ", ".join(names[:-1]) + f", or {names[-1]}"


def join_and(names: list[str]) -> str:
    if len(names) == 1:
        return names[0]
    if len(names) == 2:
        return f"{names[0]} and {names[1]}"
    return ", ".join(names[:-1]) + f", and {names[-1]}"
