"""Hotpot (paper Sec. 4.1-4.3, appendix "Long-horizon Tasks").

Four plates (beef, green bok choy, enoki mushrooms, cabbage) in random order on the left of the
table and a pot with a strainer on the right. "Dip the beef and the <vegetable>": put each into the
strainer, wait for them to cook, lift the strainer: success once it has stayed held 12 cm up
(``STRAINER_LIFT``) for ``LIFT_HOLD`` frames, so the expert finishes its lift before it stops and
the demonstrations end with the strainer 3-4 cm above that height. Ingredients in the strainer
sit under the broth, hidden from the base camera, so progress has to be remembered.

Switches:

* ``misalign_prob``: chance per episode that the first strainer grasp is misaligned (the strainer
  drifts in the broth as the gripper comes down); the gripper closes on nothing, a ``failure``
  event fires, and the task expects a retract, reposition, regrasp;
* ``misalign_repeat_prob``: in a misaligned episode, the chance that the strainer drifts once more
  as the gripper comes down again, so the regrasp misses too and a second retry follows (0 by
  default). It shows a policy the state after a second miss, where the reasoning it learned after
  the first one would otherwise be followed only by the lift;
* ``food_miss_prob``: chance per ingredient that its first grasp misses (it slides 3.5 cm across
  its plate as the gripper comes down, about the size of a policy's missed grasp); the same
  ``failure`` event and a regrasp. A closed gripper that comes up empty next to an ingredient or
  the strainer handle is a failure whether injected or not, and each such close is one: a second
  miss in a row is a second failure, with its own reasoning point;
* ``interaction``: the instruction is "Dip the beef for me."; while the beef cooks the human asks
  "Could you also dip another vegetable for me?", answers which one after the robot asks;
* ``food_offset``: how far (m, per axis, uniform) an ingredient may sit from its plate's centre,
  0.01 by default. At 0.01 the plate's row locates the grasp about as well as the ingredient's own
  row, which a policy can learn in place of the ingredient's (a slid ingredient then gets grasped
  where it used to be); a spread as wide as the slide takes that shortcut away;
* ``strainer_offset``: the same for the strainer in the pot, 0 (centred) by default. With an offset
  a misaligned strainer drifts towards the pot's centre, so it stays in the pot;
* ``retry_step``: the next step a failure's reasoning names. ``"retract"`` (default) is the
  paper's wording, "Retract, reposition to align with the strainer, and try grasping again.";
  ``"plan"`` names the plan step being retried, verbatim (the paper's appendix: the next step is
  ``retry(p_k)``, "optionally preceded by a retraction"), so a policy that reads R in its prefix
  reads the same command for a regrasp as for the first grasp. The scene description still says
  the grasp failed. The ``hotpot_recovery`` and ``hotpot_regrasp`` recipes collect with ``"plan"``.
"""

from __future__ import annotations

import numpy as np

from onetwovla.data.reasoning import ReasoningContent
from onetwovla.envs.base import ObjectSpec, SceneObject, TabletopEnv
from onetwovla.envs.catalogue import by_name
from onetwovla.envs.human import Answerer, SimulatedHuman, Trigger
from onetwovla.envs.language import join_and, join_names, table_area

INGREDIENTS = ("beef", "bok_choy", "enoki", "cabbage")
NAMES = {"beef": "beef", "bok_choy": "green bok choy", "enoki": "enoki mushrooms", "cabbage": "cabbage"}
VEGETABLES = ("bok_choy", "enoki", "cabbage")
PLATE_SLOTS = ((0.02, 0.29), (0.02, 0.14), (0.17, 0.29), (0.17, 0.14))  # (x, y): bottom/top x left/right
PLATE_TOP = 0.012
POT_TOP = 0.12
SOUP = 0.081
STRAINER_Z = 0.045
STRAINER_LIFT = 0.12
HANDLE = (-0.13, 0.0, 0.08)  # grasp point on the strainer handle, strainer frame
COOK_STEPS = 16
REQUEST = "Could you also dip another vegetable for me?"
RETRY = "Retract, reposition to align with the strainer, and try grasping again."
MISALIGNED = "But I fail to grasp the hotpot strainer due to misalignment."
FOOD_SLIDE = 0.035  # m an injected food miss moves the ingredient
RETRY_STEPS = ("retract", "plan")


def food_retry(key: str) -> str:
    return f"Retract, reposition to align with the {NAMES[key]}, and try grasping again."


def food_missed(key: str) -> str:
    return f"But I fail to grasp the {NAMES[key]}."


def _ring(radius, z, half_h, n, rgba, thickness=0.004) -> list[str]:
    out = []
    half_len = np.pi * radius / n * 1.05
    for i in range(n):
        a = 2 * np.pi * i / n
        out.append(
            f'<geom type="box" size="{thickness} {half_len:.4f} {half_h}" pos="{radius * np.cos(a):.4f} '
            f'{radius * np.sin(a):.4f} {z}" euler="0 0 {a:.4f}" rgba="{rgba}"/>'
        )
    return out


class HotpotEnv(TabletopEnv):
    """Dip the beef and a vegetable into the hotpot strainer, wait, lift the strainer."""

    task_id = "Hotpot"
    default_max_steps = 400

    def __init__(
        self,
        misalign_prob: float = 0.0,
        misalign_repeat_prob: float = 0.0,
        interaction: bool = False,
        vegetable: str | None = None,
        food_miss_prob: float = 0.0,
        food_offset: float = 0.01,
        strainer_offset: float = 0.0,
        retry_step: str = "retract",
        **kwargs,
    ):
        if retry_step not in RETRY_STEPS:
            raise ValueError(f"Hotpot: retry_step must be one of {RETRY_STEPS}, got {retry_step!r}")
        if vegetable is not None and vegetable not in VEGETABLES:
            raise ValueError(f"Hotpot: vegetable {vegetable!r} not in {VEGETABLES}")
        for name, v in (
            ("misalign_prob", misalign_prob),
            ("misalign_repeat_prob", misalign_repeat_prob),
            ("food_miss_prob", food_miss_prob),
        ):
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"Hotpot: {name} must lie in [0, 1], got {v}")
        for name, v, hi in (
            ("food_offset", food_offset, FOOD_SLIDE),
            ("strainer_offset", strainer_offset, 0.03),
        ):
            if not 0.0 <= v <= hi:
                raise ValueError(f"Hotpot: {name} must lie in [0, {hi}] m, got {v}")
        self.food_offset = float(food_offset)
        self.retry_step = retry_step
        self.strainer_offset = float(strainer_offset)
        self.misalign_prob = float(misalign_prob)
        self.misalign_repeat_prob = float(misalign_repeat_prob)
        self.food_miss_prob = float(food_miss_prob)
        self.interaction = bool(interaction)
        self.fixed_vegetable = vegetable
        super().__init__(**kwargs)

    # ------------------------------------------------------------------ scene
    def object_specs(self) -> list[ObjectSpec]:
        specs = []
        for key in INGREDIENTS:
            e = by_name(NAMES[key])
            if key == "bok_choy":
                r = e.size[1]
                g = (
                    f'<geom type="capsule" size="{r} {e.size[0] - r}" euler="0 1.5708 0" '
                    f'rgba="{e.rgb[0]} {e.rgb[1]} {e.rgb[2]} 1"/>',
                )
                specs.append(ObjectSpec(key, e.name, geoms=g, grasp_width=2 * r))
            else:
                specs.append(ObjectSpec(key, e.name))
        for key in INGREDIENTS:
            specs.append(ObjectSpec(f"plate_{key}", "plate", graspable=False))
        pot = [
            '<geom type="cylinder" size="0.11 0.04" pos="0 0 -0.02" rgba="0.25 0.25 0.28 1"/>',
            f'<geom type="cylinder" size="0.102 0.002" pos="0 0 {SOUP - 0.06}" rgba="0.55 0.3 0.15 1"/>',
            *_ring(0.106, 0.04, 0.02, 14, "0.25 0.25 0.28 1", 0.005),
        ]
        specs.append(
            ObjectSpec(
                "pot",
                "pot",
                geoms=tuple(pot),
                graspable=False,
                vis_points=((0.0, 0.0, SOUP - 0.06), (0.1, 0.0, 0.05), (-0.1, 0.0, 0.05)),
            )
        )
        hx, _, hz = HANDLE
        strainer = [
            '<geom type="cylinder" size="0.06 0.003" rgba="0.78 0.78 0.82 1"/>',
            *_ring(0.06, 0.008, 0.008, 10, "0.78 0.78 0.82 1", 0.002),
            f'<geom type="capsule" size="0.007" fromto="-0.055 0 0.02 {hx - 0.012} 0 {hz}" '
            'rgba="0.7 0.7 0.75 1"/>',
        ]
        specs.append(
            ObjectSpec(
                "strainer",
                "hotpot strainer",
                geoms=tuple(strainer),
                grasp_offset=HANDLE,
                grasp_width=0.016,
                vis_points=(HANDLE, (-0.1, 0.0, 0.06), (0.0, 0.0, 0.0)),
            )
        )
        return specs

    # ------------------------------------------------------------------ episode
    def reset_task(self, rng, options) -> None:
        order = rng.permutation(4)
        self.plate_slot = {}
        for key, slot in zip(INGREDIENTS, order):
            x, y = PLATE_SLOTS[slot]
            p = np.array([x, y]) + rng.uniform(-0.015, 0.015, 2)
            self.plate_slot[key] = int(slot)
            self.place(f"plate_{key}", (p[0], p[1], 0.006))
            h = self.objects[key].half[2]
            f = self.food_offset
            self.place(
                key,
                (p[0] + rng.uniform(-f, f), p[1] + rng.uniform(-f, f), PLATE_TOP + h),
                yaw=rng.uniform(-0.3, 0.3),
                support=f"plate_{key}",
            )
        c = np.array([0.12, -0.17]) + rng.uniform(-0.03, 0.03, 2)
        self.place("pot", (c[0], c[1], 0.06))
        # no draw when centred: the default episodes stay as they were
        so = self.strainer_offset
        c = c + rng.uniform(-so, so, 2) if so > 0 else c
        self.place("strainer", (c[0], c[1], STRAINER_Z), support="pot")
        veg = self.fixed_vegetable or VEGETABLES[int(rng.integers(3))]
        self.vegetable = veg
        self.in_strainer: dict[str, int] = {}  # ingredient -> frame it went in
        # drifts still to come, one per approach of the handle (no second draw when off: the
        # default episodes stay as they were)
        self.misalign_pending = int(rng.random() < self.misalign_prob)
        if self.misalign_pending and self.misalign_repeat_prob > 0:
            self.misalign_pending += int(rng.random() < self.misalign_repeat_prob)
        self.near_handle = False
        self.failure_active = False
        self.failures = 0
        self.lifted = False
        self.human = None
        if self.interaction:
            self.required = ["beef"]
            self.instruction = "Dip the beef for me."
            self.human = SimulatedHuman(
                triggers=[Trigger(REQUEST, "request", lambda env: env._request_due())],
                answerers=[(Answerer(f"I want some {NAMES[veg]}.", ("vegetable", *NAMES.values())), 0)],
            )
            self.asked = False
        else:
            self.required = ["beef", veg]
            self.instruction = f"Dip the beef and the {NAMES[veg]}."
        self.plan = self._plan()
        # ingredients whose first grasp will miss (no draw when off: the default episodes stay as they were)
        p_miss = self.food_miss_prob
        self.miss_pending = {k for k in INGREDIENTS if rng.random() < p_miss} if p_miss > 0 else set()
        self.failed_food: str | None = None
        self.mark_reasoning("start", self.reasoning())

    def _plan(self) -> list[str]:
        steps = [f"Put the {NAMES[k]} into the hotpot strainer." for k in self.required]
        return [*steps, "Wait for the ingredients to cook and then pick up the hotpot strainer."]

    def _request_due(self) -> bool:
        f = self.in_strainer.get("beef")
        return f is not None and self.frame - f >= 6 and not self.lifted

    # ------------------------------------------------------------------ dynamics of the task
    def support_at(self, obj: SceneObject, xy) -> tuple[float, str]:
        s = self.objects["strainer"]
        if obj.key != "strainer" and np.hypot(*(xy - s.pos[:2])) < 0.075:
            return s.pos[2] + 0.003, "strainer"
        p = self.objects["pot"]
        if obj.key == "strainer" and np.hypot(*(xy - p.pos[:2])) < 0.1:
            return STRAINER_Z, "pot"
        for key in INGREDIENTS:
            pl = self.objects[f"plate_{key}"]
            if np.hypot(*(xy - pl.pos[:2])) < 0.055:
                return PLATE_TOP, pl.key
        return 0.0, "table"

    def on_released(self, obj: SceneObject) -> None:
        if obj.key in INGREDIENTS and obj.support == "strainer":
            s = self.objects["strainer"]
            off = obj.pos[:2] - s.pos[:2]
            n = np.linalg.norm(off)
            if n > 0.03:  # settle inside the basket
                obj.pos[:2] = s.pos[:2] + off / n * 0.03
            self.put_in(obj.key, "strainer")
            self.in_strainer[obj.key] = self.frame
            if self.interaction and obj.key == self.vegetable and self.vegetable in self.required:
                self.emit("request_done", what=obj.key)  # the vegetable the human named, after the answer
            step = f"Put the {NAMES[obj.key]} into the hotpot strainer."
            if step in self.plan and step not in self.done_steps:
                self.complete_step(step)
                self.mark_reasoning("subtask", self.reasoning())

    def on_grasped(self, obj: SceneObject) -> None:
        if obj.key in self.in_strainer:  # taken back out of the strainer
            del self.in_strainer[obj.key]
        self.failure_active = False
        self.failed_food = None

    def on_human(self, text: str, kind: str) -> None:
        if kind == "request":
            self.mark_reasoning("question", self.reasoning(interjection=text), utterance=text)
        elif kind == "answer":
            self.required.append(self.vegetable)
            self.plan = self._plan()
            self.mark_reasoning("answer", self.reasoning(answer=text), utterance=text)

    def update_task(self) -> None:
        s = self.objects["strainer"]
        handle = s.grasp_point()
        # injected failure: the strainer drifts as the gripper comes down on its handle (on entering
        # 5 cm of it, so a second drift waits for the next approach)
        near = self.held is None and np.linalg.norm(self.ee_pos - handle) < 0.05
        entered, self.near_handle = near and not self.near_handle, near
        if self.misalign_pending and entered:
            self.misalign_pending -= 1
            shift = np.array([0.0, 0.035 * (1 if self.np_random.random() < 0.5 else -1), 0.0])
            if shift[1] * (s.pos[1] - self.objects["pot"].pos[1]) > 0:  # drift towards the pot's centre
                shift = -shift
            s.pos = s.pos + shift
            self.emit("strainer_drifted", shift=shift.round(4).tolist())
        if self.miss_pending and self.held is None:
            for key in sorted(self.miss_pending):
                o = self.objects[key]
                if key in self.in_strainer or np.linalg.norm(self.ee_pos - o.grasp_point()) >= 0.05:
                    continue
                # injected food miss: the ingredient slides across its plate as the gripper comes down
                self.miss_pending.discard(key)
                plate = self.objects[f"plate_{key}"].pos[:2]
                a = self.np_random.uniform(0, 2 * np.pi)
                to_centre = plate - o.pos[:2]
                d = np.array([np.cos(a), np.sin(a)])
                if d @ to_centre < 0:  # slide across the plate's centre, so it stays on the plate
                    d = -d
                o.pos = o.pos + np.r_[d * FOOD_SLIDE, 0.0]
                self.emit("food_slid", what=key, shift=(d * FOOD_SLIDE).round(4).tolist())
        for ev in self.events:
            if ev["type"] == "closed_empty" and self.held is None:
                near = [
                    k
                    for k in self.required
                    if k not in self.in_strainer
                    and np.hypot(*(self.ee_pos[:2] - self.objects[k].pos[:2])) < 0.07
                    and self.ee_pos[2] < PLATE_TOP + 0.08
                ]
                if np.hypot(*(self.ee_pos[:2] - handle[:2])) < 0.08 and self.ee_pos[2] < POT_TOP + 0.05:
                    self._missed(None)
                elif near:
                    self._missed(near[0])
        up = self.held is s and s.pos[2] > STRAINER_Z + STRAINER_LIFT
        self.lifted = self.lifted or up
        if self.lift_held(up):
            cooked = all(
                k in self.in_strainer and self.frame - self.in_strainer[k] >= COOK_STEPS
                for k in self.required
            )
            exact = set(self.in_strainer) == set(self.required)
            answered = not self.interaction or self.vegetable in self.required
            if cooked and exact and answered and not self.success:
                self.success = True
                self.complete_step(self.plan[-1])
                self.mark_reasoning("subtask", self.reasoning())

    def _missed(self, food: str | None) -> None:
        """A grasp came up empty: on the strainer handle (``food`` None) or on an ingredient."""
        self.failure_active = True
        self.failures += 1
        self.failed_food = food
        if food is None:
            self.emit("failure", what="strainer_grasp_missed")
        else:
            self.emit("failure", what="food_grasp_missed", food=food)
        self.mark_reasoning("failure", self.reasoning(failure=True))

    def task_info(self) -> dict:
        return {
            "in_strainer": sorted(self.in_strainer),
            "required": list(self.required),
            "failures": self.failures,
        }

    # ------------------------------------------------------------------ words
    def plate_area(self, key: str) -> str:
        x, y = self.objects[f"plate_{key}"].pos[:2]
        xs = sorted(self.objects[f"plate_{k}"].pos[0] for k in INGREDIENTS)
        ys = sorted(self.objects[f"plate_{k}"].pos[1] for k in INGREDIENTS)
        tb = "top" if x > (xs[1] + xs[2]) / 2 else "bottom"
        lr = "left" if y > (ys[1] + ys[2]) / 2 else "right"
        return f"{tb}-{lr}"

    def scene(self, failure: bool = False) -> str:
        parts = []
        inside = [NAMES[k] for k in INGREDIENTS if k in self.in_strainer]
        if inside:
            first = f"some of the {inside[0]}" if inside[0] == "beef" else f"the {inside[0]}"
            names = [first, *[f"the {n}" for n in inside[1:]]]
            verb = "is" if len(names) == 1 else "are"
            parts.append(f"{join_and(names)[0].upper()}{join_and(names)[1:]} {verb} in the hotpot strainer.")
        todo = [k for k in self.required if k not in self.in_strainer]
        for i, k in enumerate(todo):
            verb = "is located on" if i == 0 and not inside else "is on"
            parts.append(f"The {NAMES[k]} {verb} the {self.plate_area(k)} plate.")
        if not inside:
            area = table_area(self.objects["pot"].pos)
            area = "center" if area == "center" else f"{area}"
            parts.append(f"The pot is in the {area} area of the table and contains a hotpot strainer.")
        if failure:
            parts.append(food_missed(self.failed_food) if self.failed_food else MISALIGNED)
        return " ".join(parts)

    def reasoning(
        self, failure: bool = False, interjection: str | None = None, answer: str | None = None
    ) -> ReasoningContent:
        history = tuple(self.done_steps)
        todo = [p for p in self.plan if p not in self.done_steps]
        if failure and self.retry_step == "plan":
            nxt = self._retried_step()
        elif failure:
            nxt = food_retry(self.failed_food) if self.failed_food else RETRY
        elif interjection is not None:
            nxt = "Ask which vegetable the human would like."
        else:
            nxt = todo[0] if todo else "The task is complete."
        return ReasoningContent(
            scene=self.scene(failure=failure),
            plan=tuple(self.plan),
            history=history,
            next_step=nxt,
            human_interjection=interjection,
            human_answer=answer,
        )

    def _retried_step(self) -> str:
        """The plan step a failed grasp belongs to: the ingredient's, or the strainer lift."""
        if self.failed_food is not None:
            return f"Put the {NAMES[self.failed_food]} into the hotpot strainer."
        return self.plan[-1]

    def question_text(self) -> str:
        """What the robot asks after the human's request."""
        names = [NAMES[k] for k in VEGETABLES]
        return f"Sure! Would you like {join_names(names)}?"
