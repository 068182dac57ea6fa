"""Cocktail (paper Sec. 4.1 and 4.3, appendix "Long-horizon Tasks").

Eleven look-alike bottles stand on a two-tier shelf (random slots); the robot pours the 3-4
ingredients of ``Mojito``, ``Mountain Fuji`` or ``Vodka Sunrise`` into a glass, returning each bottle
to its slot. What was poured is not visible: progress has to be remembered.

Switches:

* ``ask``: the instruction is "Make me a cocktail."; the robot must ask which one, and the human
  names it only after being asked;
* ``interruption``: a ``Vodka Sunrise`` in which the human says "I don't want orange vodka, I want
  lemon-flavored one" once the orange-flavored vodka is picked up; the robot must put it back and
  use the lemon-flavored vodka;
* ``pours``: each recipe cut to its first ``pours`` ingredients, and the shelf holds only the bottles
  those recipes use (``pours=2``: six bottles, two pours per episode);
* ``rest_between_pours``: the scripted expert carries the gripper back to its rest pose over the
  table and holds still there after returning each bottle. The observation after a pour is then the
  one before it (the bottle stands in its slot again, the glass shows nothing, the gripper is where
  the episode began): which bottle comes next can only be remembered. Without it the gripper's
  place above the last slot tells the stage;
* ``miss_prob``: chance per bottle that its first grasp misses: the bottle slides ``BOTTLE_SLIDE``
  across its shelf as the gripper comes down, so the gripper closes beside it. A grasp that closes
  past a bottle's width beside it with nothing held is a failure whether injected or not (a
  policy's missed grasp is one), with its own reasoning point ("But the gripper closed beside the
  white rum.", next step "Retry to grasp the white rum."); the expert retries where the bottle
  stands now and returns it to its slot after the pour. 0 by default: the default episodes are
  those without the switch.
"""

from __future__ import annotations

import numpy as np

from onetwovla.data.reasoning import ReasoningContent
from onetwovla.envs.base import ObjectSpec, SceneObject, TabletopEnv
from onetwovla.envs.human import Answerer, SimulatedHuman, Trigger
from onetwovla.envs.language import NUMBERS, ORDINALS, join_and

BOTTLES = (
    "white rum",
    "lime juice",
    "mint syrup",
    "soda water",
    "orange-flavored vodka",
    "lemon-flavored vodka",
    "Blue Curacao",
    "lemon juice",
    "yogurt",
    "grenadine syrup",
    "orange juice",
)
RECIPES: dict[str, tuple[str, ...]] = {
    "Mojito": ("white rum", "lime juice", "mint syrup", "soda water"),
    "Mountain Fuji": ("orange-flavored vodka", "Blue Curacao", "lemon juice", "yogurt"),
    "Vodka Sunrise": ("grenadine syrup", "orange juice", "orange-flavored vodka"),
}
INSTRUCTIONS = {
    "Mojito": "Make me a cup of Mojito.",
    "Mountain Fuji": "Make me a cup of Mountain Fuji cocktail.",
    "Vodka Sunrise": "Make me a cup of Vodka Sunrise.",
}
ANSWERS = {
    "Mojito": "I'd like a Mojito.",
    "Mountain Fuji": "Mountain Fuji, please.",
    "Vodka Sunrise": "A Vodka Sunrise, please.",
}
QUESTION = "Which cocktail would you like?"
ASK_STEP = "Ask which cocktail the human would like."
INTERRUPTION = "I don't want orange vodka, I want lemon-flavored one."
SWAP_STEP = "Put down the orange-flavored vodka, and retrieve the lemon-flavored vodka."
SLOT_Y = (0.25, 0.15, 0.05, -0.05, -0.15, -0.25)
SHELVES = {"bottom": (0.24, 0.02), "top": (0.36, 0.12)}  # x, board top z
GRASP_BELOW_TOP = 0.025
POUR_STEPS = 5
POUR_TILT = 1.2
BOTTLE_SLIDE = 0.035  # m an injected miss moves the bottle along its shelf (TomatoEgg's, Hotpot's)
MISS_ACROSS, MISS_HEIGHT = 0.07, 0.04  # a close with nothing held this near a bottle's grasp point misses it


def key_of(name: str) -> str:
    return name.lower().replace(" ", "_").replace("-", "_")


def pour_step(name: str) -> str:
    return f"Pour the {name} into the glass."


def missed_text(name: str) -> str:
    return f"But the gripper closed beside the {name}."


def retry_step(name: str) -> str:
    return f"Retry to grasp the {name}."


class CocktailEnv(TabletopEnv):
    """Pour a cocktail's ingredients from look-alike bottles into the glass."""

    task_id = "Cocktail"
    default_max_steps = 800

    def __init__(
        self,
        ask: bool = False,
        interruption: bool = False,
        recipe: str | None = None,
        pours: int | None = None,
        rest_between_pours: bool = False,
        miss_prob: float = 0.0,
        **kwargs,
    ):
        if not 0.0 <= float(miss_prob) <= 1.0:
            raise ValueError(f"Cocktail: miss_prob={miss_prob} must lie in [0, 1]")
        self.miss_prob = float(miss_prob)
        if recipe is not None and recipe not in RECIPES:
            raise ValueError(f"Cocktail: recipe {recipe!r} not in {sorted(RECIPES)}")
        if interruption and recipe not in (None, "Vodka Sunrise"):
            raise ValueError("Cocktail: the orange-vodka interruption needs recipe='Vodka Sunrise' (or None)")
        longest = max(map(len, RECIPES.values()))
        if pours is not None and not 1 <= int(pours) <= longest:
            raise ValueError(f"Cocktail: pours={pours} must lie in 1..{longest}")
        self.recipes = {k: v[: int(pours)] if pours is not None else v for k, v in RECIPES.items()}
        if interruption and "orange-flavored vodka" not in self.recipes["Vodka Sunrise"]:
            raise ValueError(f"Cocktail: the orange-vodka interruption needs pours >= 3 (got pours={pours})")
        used = {b for r in self.recipes.values() for b in r}  # without ``pours`` the shelf keeps every bottle
        self.bottles = BOTTLES if pours is None else tuple(b for b in BOTTLES if b in used)
        if interruption and "lemon-flavored vodka" not in self.bottles:
            self.bottles = (*self.bottles, "lemon-flavored vodka")
        self.ask = bool(ask)
        self.interruption = bool(interruption)
        self.fixed_recipe = recipe
        self.rest_between_pours = bool(rest_between_pours)
        super().__init__(**kwargs)

    def object_specs(self) -> list[ObjectSpec]:
        specs = []
        for name in self.bottles:
            e_h = 0.07
            cap = (
                f'<geom type="cylinder" size="0.012 0.008" pos="0 0 {e_h + 0.006}" rgba="0.15 0.15 0.15 1"/>'
            )
            body = f'<geom type="cylinder" size="0.021 {e_h}" rgba="{{}}"/>'
            from onetwovla.envs.catalogue import by_name

            rgb = by_name(name).rgb
            specs.append(
                ObjectSpec(
                    key_of(name),
                    name,
                    geoms=(body.format(f"{rgb[0]} {rgb[1]} {rgb[2]} 1"), cap),
                    grasp_offset=(0.0, 0.0, e_h - GRASP_BELOW_TOP),
                )
            )
        specs.append(
            ObjectSpec(
                "glass",
                "glass",
                graspable=False,
                geoms=(
                    '<geom type="cylinder" size="0.035 0.003" pos="0 0 -0.047" rgba="0.8 0.88 0.92 1"/>',
                    '<geom type="cylinder" size="0.035 0.05" rgba="0.8 0.88 0.92 0.5"/>',
                ),
            )
        )
        return specs

    def static_xml(self) -> str:
        bx, bz = SHELVES["bottom"]
        tx, tz = SHELVES["top"]
        wood = 'rgba="0.45 0.3 0.18 1"'
        return (
            f'<geom type="box" size="0.06 0.33 {bz / 2}" pos="{bx} 0 {bz / 2}" {wood}/>'
            f'<geom type="box" size="0.06 0.33 {tz / 2}" pos="{tx} 0 {tz / 2}" {wood}/>'
        )

    # ------------------------------------------------------------------ episode
    def reset_task(self, rng, options) -> None:
        slots = [(shelf, i) for shelf in ("bottom", "top") for i in range(len(SLOT_Y))]
        order = rng.permutation(len(slots))[: len(self.bottles)]
        self.home: dict[str, np.ndarray] = {}
        for name, s in zip(self.bottles, order):
            shelf, i = slots[s]
            x, z = SHELVES[shelf]
            p = np.array([x + rng.uniform(-0.01, 0.01), SLOT_Y[i] + rng.uniform(-0.01, 0.01), z + 0.07])
            self.place(key_of(name), p, support=shelf)
            self.home[name] = p
        g = np.array([rng.uniform(-0.02, 0.06), rng.uniform(-0.08, 0.08), 0.05])
        self.place("glass", g)
        if self.interruption:
            recipe = "Vodka Sunrise"
        else:
            recipe = self.fixed_recipe or sorted(self.recipes)[int(rng.integers(len(self.recipes)))]
        self.recipe_name = recipe
        self.ingredients = list(self.recipes[recipe])
        self.poured: list[str] = []
        self.missed = 0
        self.missed_bottle: str | None = None
        self.pour_count: dict[str, int] = {}
        self.returned: list[str] = []
        self.wrong: str | None = None
        self.swapped = False
        self.known = not self.ask
        triggers, answerers = [], []
        if self.interruption:
            triggers.append(Trigger(INTERRUPTION, "intervention", lambda env: env._interrupt_due()))
        if self.ask:
            answerers.append((Answerer(ANSWERS[recipe], ("cocktail", "drink")), None))
        self.human = (
            SimulatedHuman(triggers=triggers, answerers=answerers) if (triggers or answerers) else None
        )
        if self.ask:
            self.instruction = "Make me a cocktail."
            self.plan = [ASK_STEP]
            self.mark_reasoning("question", self.reasoning())
        else:
            self.instruction = INSTRUCTIONS[recipe]
            self.plan = [pour_step(n) for n in self.ingredients]
            self.mark_reasoning("start", self.reasoning())
        self._held_since: int | None = None
        # bottles whose first grasp will miss (drawn last, and only when on: the default episodes
        # stay as they were)
        p = self.miss_prob
        self.miss_pending = {n for n in self.bottles if rng.random() < p} if p > 0 else set()

    def _interrupt_due(self) -> bool:
        h = self.held
        return (
            h is not None
            and h.entry.name == "orange-flavored vodka"
            and self._held_since is not None
            and self.frame - self._held_since >= 2
            and not self.swapped
        )

    def remaining(self) -> list[str]:
        return [n for n in self.ingredients if n not in self.poured]

    # ------------------------------------------------------------------ dynamics
    def support_at(self, obj: SceneObject, xy) -> tuple[float, str]:
        for shelf in ("top", "bottom"):
            x, z = SHELVES[shelf]
            if abs(xy[0] - x) <= 0.06 and abs(xy[1]) <= 0.33:
                return z, shelf
        return 0.0, "table"

    def on_grasped(self, obj: SceneObject) -> None:
        self._held_since = self.frame
        self.missed_bottle = None
        if self.swapped and obj.entry.name == "lemon-flavored vodka" and SWAP_STEP not in self.done_steps:
            self.complete_step(SWAP_STEP)
            self.mark_reasoning("subtask", self.reasoning())

    def on_released(self, obj: SceneObject) -> None:
        self._held_since = None
        name = obj.entry.name
        if name in self.poured and name not in self.returned:
            self.returned.append(name)
            step = pour_step(name)
            if step in self.plan and step not in self.done_steps:
                self.complete_step(step)
                self.mark_reasoning("subtask", self.reasoning())

    def on_human(self, text: str, kind: str) -> None:
        if kind == "answer":
            self.known = True
            self.plan = [pour_step(n) for n in self.ingredients]
            self.mark_reasoning("answer", self.reasoning(answer=text), utterance=text)
        elif kind == "intervention":
            self.swapped = True
            self.ingredients = [
                ("lemon-flavored vodka" if n == "orange-flavored vodka" else n) for n in self.ingredients
            ]
            done = [p for p in self.plan if p in self.done_steps]
            self.plan = [*done, SWAP_STEP, pour_step("lemon-flavored vodka")]
            self.mark_reasoning("intervention", self.reasoning(), utterance=text)

    def _grasp_misses(self) -> None:
        """Injected misses (a bottle slides along its shelf as the gripper comes down on it) and
        detected ones (the fingers closed past a bottle's width beside it, nothing held)."""
        waiting = [n for n in self.bottles if n not in self.poured]
        near = self.missed_grasps(self.miss_pending, waiting, key_of, BOTTLE_SLIDE, MISS_ACROSS, MISS_HEIGHT)
        if near:
            self.missed += 1
            self.missed_bottle = min(near)[1]
            self.emit("failure", what="bottle_grasp_missed", ingredient=self.missed_bottle)
            self.mark_reasoning("failure", self.reasoning())

    def update_task(self) -> None:
        self._grasp_misses()
        h = self.held
        if h is not None and h.key != "glass":
            glass = self.objects["glass"]
            mouth = h.top()
            from onetwovla.envs.geometry import tilt_of

            over = np.hypot(*(mouth[:2] - glass.pos[:2])) < 0.05 and mouth[2] > glass.top()[2]
            if over and tilt_of(h.rot) > POUR_TILT and h.entry.name not in self.poured:
                c = self.pour_count.get(h.entry.name, 0) + 1
                self.pour_count[h.entry.name] = c
                if c >= POUR_STEPS:
                    self.poured.append(h.entry.name)
                    self.emit("poured", ingredient=h.entry.name)
                    if self.swapped and h.entry.name == "lemon-flavored vodka":
                        self.emit("request_done", what=h.entry.name)  # the human's swap, followed
                    if h.entry.name not in self.ingredients:
                        self.wrong = h.entry.name
                        self.emit("failure", what="wrong_ingredient", ingredient=h.entry.name)
        if (
            self.known
            and self.held is None
            and set(self.poured) == set(self.ingredients)
            and not self.success
            and self.wrong is None
        ):
            self.success = True

    def _failed(self) -> bool:
        return self.wrong is not None

    def task_info(self) -> dict:
        return {
            "recipe": self.recipe_name if self.known else None,
            "poured": list(self.poured),
            "missed": self.missed,
        }

    # ------------------------------------------------------------------ words
    def location(self, name: str) -> str:
        o = self.objects[key_of(name)]
        if o.held:
            return "in my gripper"
        shelf = o.support if o.support in SHELVES else None
        if shelf is None:
            return "on the table"
        row = sorted(
            (
                b
                for b in self.bottles
                if self.objects[key_of(b)].support == shelf and not self.objects[key_of(b)].held
            ),
            key=lambda b: -self.objects[key_of(b)].pos[1],
        )
        i, n = row.index(name), len(row)
        if n % 2 == 1 and i == n // 2:
            return f"in the middle of the {shelf} shelf"
        if i < n / 2:
            return f"the {ORDINALS[i]} from the left on the {shelf} shelf"
        return f"the {ORDINALS[n - 1 - i]} from the right on the {shelf} shelf"

    def scene(self) -> str:
        if not self.known:
            n = NUMBERS[len(self.bottles)]
            return f"There are {n} bottles on the shelf and an empty glass on the table."
        parts = []
        if self.poured:
            verb = "has" if len(self.poured) == 1 else "have"
            parts.append(f"The {join_and(self.poured)} {verb} been poured into the glass.")
        for n in self.remaining():
            parts.append(f"The {n} is {self.location(n)}.")
        if not parts:
            parts.append("All the ingredients are in the glass.")
        if self.missed_bottle is not None:
            parts.append(missed_text(self.missed_bottle))
        return " ".join(parts)

    def reasoning(self, answer: str | None = None) -> ReasoningContent:
        todo = [p for p in self.plan if p not in self.done_steps]
        if self.missed_bottle is not None:  # the failure's reasoning until the bottle is held
            nxt = retry_step(self.missed_bottle)
        else:
            nxt = todo[0] if todo else "The task is complete."
        return ReasoningContent(
            scene=self.scene(),
            plan=tuple(self.plan),
            history=tuple(self.done_steps),
            next_step=nxt,
            human_answer=answer,
        )
