"""TomatoEgg (paper Sec. 4.1-4.2, appendix "Long-horizon Tasks").

Pour oil, then the tomato and egg liquid into the cooking machine; once cooking finishes pick up
the spoon from its rack, scoop the scramble out, lower it onto the plate and put the spoon into the
machine. The machine's contents are below its rim, hidden from the base camera.

Switches:

* ``slip_prob``: chance per episode that the oil bottle slips out of a loose grasp while it is
  carried (a ``failure`` event); a firm regrasp (gripper width target well below the bottle's
  width) never slips;
* ``miss_prob``: chance per bottle (the oil, the tomato and egg liquid) that its first grasp misses:
  the bottle slides ``BOTTLE_SLIDE`` across the table as the gripper comes down, so the gripper
  closes beside it. A grasp that closes past a bottle's width beside it with nothing held is a
  failure whether injected or not (a policy's lateral miss is one), each with its own reasoning
  point ("But the gripper closed beside the oil bottle.", next step "Retry to grasp the oil
  bottle."); the expert retries where the bottle lies now;
* ``bottle_spread``: how far (m, per axis, uniform) each bottle may sit from its mean place, 0.02
  by default (as the machine and the plate), at most ``MAX_BOTTLE_SPREAD``; the draws are the
  same at any spread, so the default episodes are those of 0.02;
* ``oil_place``: the oil bottle's mean place (x, y), ``OIL_PLACE`` by default: 2-6 cm across from
  the start pose, so the first approach is one or two steps across and a descent.
"""

from __future__ import annotations

import numpy as np

from onetwovla.data.reasoning import ReasoningContent
from onetwovla.envs.base import ObjectSpec, SceneObject, TabletopEnv
from onetwovla.envs.geometry import tilt_of
from onetwovla.envs.language import side_phrase

PLAN = (
    "Pour the oil into the cooking machine.",
    "Pour the tomatoes and egg liquid into the cooking machine.",
    "Wait for the cooking process to finish, then pick up the spoon.",
    "Scoop out the tomato-egg scramble, transfer it onto the plate, and place the spoon into the cooking "
    "machine.",
)
SLIPPED = "But I discover that the oil bottle slips from the gripper."
RETRY = "Retry to grasp the oil bottle with increased firmness."
BOTTLES = ("oil", "liquid")
BOTTLE_NAMES = {"oil": "oil bottle", "liquid": "tomato and egg liquid"}
BOTTLE_SLIDE = 0.035  # m an injected miss moves the bottle (Hotpot's food slide)
OIL_PLACE = (-0.06, 0.02)  # the oil bottle's mean place (x, y), m
MAX_BOTTLE_SPREAD = 0.04  # m: the bottles' widest placement keeps 8 mm from each other and the machine
MACHINE_HALF = (0.09, 0.09, 0.06)
FOOD_Z = 0.07  # opaque food surface inside the machine
RACK = (0.27, -0.24)
SPOON_Z = 0.17
SPOON_HALF = 0.09
COOK_STEPS = 15
POUR_STEPS = 5
POUR_TILT = 1.2


class TomatoEggEnv(TabletopEnv):
    """Make a plate of tomato-egg scramble."""

    task_id = "TomatoEgg"
    default_max_steps = 600

    def __init__(
        self,
        slip_prob: float = 0.0,
        miss_prob: float = 0.0,
        bottle_spread: float = 0.02,
        oil_place: tuple[float, float] = OIL_PLACE,
        **kwargs,
    ):
        for name, v in (("slip_prob", slip_prob), ("miss_prob", miss_prob)):
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"TomatoEgg: {name} must lie in [0, 1], got {v}")
        if not 0.0 <= bottle_spread <= MAX_BOTTLE_SPREAD:
            raise ValueError(
                f"TomatoEgg: bottle_spread must lie in [0, {MAX_BOTTLE_SPREAD}] m (wider, the bottles can "
                f"touch each other or the machine), got {bottle_spread}"
            )
        self.slip_prob = float(slip_prob)
        self.miss_prob = float(miss_prob)
        self.bottle_spread = float(bottle_spread)
        place = tuple(float(v) for v in oil_place)
        if len(place) != 2 or not (-0.25 <= place[0] <= -0.06 and 0.02 <= place[1] <= 0.12):
            raise ValueError(
                f"TomatoEgg: oil_place must be (x, y) with x in [-0.25, -0.06] and y in [0.02, 0.12] m (at "
                f"the widest spread 8 mm clear of the machine and the liquid), got {oil_place}"
            )
        self.oil_place = place
        super().__init__(**kwargs)

    def object_specs(self) -> list[ObjectSpec]:
        hx, hy, hz = MACHINE_HALF
        wall = "0.88 0.88 0.86 1"
        machine = (
            f'<geom type="box" size="{hx} {hy} 0.01" pos="0 0 {-hz + 0.01}" rgba="{wall}"/>',
            f'<geom type="box" size="0.006 {hy} {hz}" pos="{hx - 0.006} 0 0" rgba="{wall}"/>',
            f'<geom type="box" size="0.006 {hy} {hz}" pos="{-hx + 0.006} 0 0" rgba="{wall}"/>',
            f'<geom type="box" size="{hx} 0.006 {hz}" pos="0 {hy - 0.006} 0" rgba="{wall}"/>',
            f'<geom type="box" size="{hx} 0.006 {hz}" pos="0 {-hy + 0.006} 0" rgba="{wall}"/>',
            f'<geom name="food" type="box" size="{hx - 0.01} {hy - 0.01} 0.002" pos="0 0 {FOOD_Z - hz}" '
            'rgba="0.3 0.3 0.32 1"/>',
        )
        return [
            ObjectSpec("oil", "oil bottle", grasp_offset=(0.0, 0.0, 0.05)),
            ObjectSpec("liquid", "tomato and egg liquid", grasp_offset=(0.0, 0.0, 0.02)),
            ObjectSpec(
                "machine",
                "cooking machine",
                geoms=machine,
                graspable=False,
                vis_points=(
                    (hx - 0.01, 0.0, hz - 0.01),
                    (0.0, hy - 0.01, hz - 0.01),
                    (0.0, -hy + 0.01, hz - 0.01),
                    (-hx + 0.01, 0.0, hz - 0.01),
                ),
            ),
            ObjectSpec(
                "spoon",
                "spoon",
                grasp_offset=(0.0, 0.0, 0.06),
                vis_points=((0.0, 0.0, 0.0), (0.0, 0.0, 0.06), (0.0, 0.0, -0.06)),
            ),
            ObjectSpec("plate", "plate", graspable=False),
            ObjectSpec("scramble", "tomato-egg scramble", graspable=False),
        ]

    def static_xml(self) -> str:
        x, y = RACK
        return (
            f'<geom type="cylinder" size="0.008 0.14" pos="{x + 0.03} {y} 0.14" rgba="0.3 0.3 0.3 1"/>'
            f'<geom type="capsule" size="0.005 0.03" pos="{x + 0.015} {y} 0.265" euler="0 1.5708 0" '
            'rgba="0.3 0.3 0.3 1"/>'
        )

    # ------------------------------------------------------------------ episode
    def reset_task(self, rng, options) -> None:
        j = lambda s=0.02: rng.uniform(-s, s)  # noqa: E731
        self.place("machine", (0.12 + j(), 0.24 + j(), MACHINE_HALF[2]))
        b = self.bottle_spread  # the same draws at any spread: the default episodes stay as they were
        ox, oy = self.oil_place
        self.place("oil", (ox + j(b), oy + j(b), self.objects["oil"].half[2]))
        self.place("liquid", (-0.04 + j(b), -0.12 + j(b), self.objects["liquid"].half[2]))
        self.place("plate", (0.02 + j(), -0.30 + j(), 0.006))
        self.place("spoon", (RACK[0], RACK[1], SPOON_Z), support="rack")
        self.park("scramble")
        self.poured: list[str] = []
        self.pour_count: dict[str, int] = {}
        self.cooked_at: int | None = None
        self._cook_start: int | None = None
        self.scooped = False
        self.served = False
        self.will_slip = bool(rng.random() < self.slip_prob)
        self._slip_after = int(rng.integers(3, 8))
        self._carry_steps = 0
        self.slipped = 0
        # bottles whose first grasp will miss (no draw when off: the default episodes stay as they were)
        p_miss = self.miss_prob
        self.miss_pending = {k for k in BOTTLES if rng.random() < p_miss} if p_miss > 0 else set()
        self.missed = 0
        self.missed_bottle: str | None = None
        self.failure_active = False
        self._set_food_colour((0.3, 0.3, 0.32))
        self.instruction = "Make me a plate of tomato-egg scramble."
        self.plan = list(PLAN)
        self.mark_reasoning("start", self.reasoning())

    def _set_food_colour(self, rgb) -> None:
        self.model.geom_rgba[self.model.geom("food").id, :3] = rgb

    # ------------------------------------------------------------------ dynamics
    def support_at(self, obj: SceneObject, xy) -> tuple[float, str]:
        m = self.objects["machine"]
        if np.all(np.abs(xy - m.pos[:2]) < np.array(MACHINE_HALF[:2]) - 0.01):
            return 0.02, "machine"
        p = self.objects["plate"]
        if np.hypot(*(xy - p.pos[:2])) < 0.055:
            return 0.012, "plate"
        return 0.0, "table"

    def on_grasped(self, obj: SceneObject) -> None:
        self._carry_steps = 0
        if obj.key in BOTTLES:
            self.failure_active = False
            self.missed_bottle = None
        if obj.key == "spoon" and self.cooked_at is not None and PLAN[2] not in self.done_steps:
            self.complete_step(PLAN[2])
            self.mark_reasoning("subtask", self.reasoning())

    def on_released(self, obj: SceneObject) -> None:
        if obj.key in BOTTLES:
            step = PLAN[0] if obj.key == "oil" else PLAN[1]
            if obj.key in self.poured and step not in self.done_steps:
                self.complete_step(step)
                self.mark_reasoning("subtask", self.reasoning())
        if obj.key == "spoon" and obj.support == "machine" and self.served and not self.success:
            self.success = True
            self.complete_step(PLAN[3])
            self.mark_reasoning("subtask", self.reasoning())

    def _grasp_misses(self) -> None:
        """Injected misses (a bottle slides as the gripper comes down on it) and detected ones (the
        fingers closed past a bottle's width beside it, nothing held)."""
        near = self.missed_grasps(
            self.miss_pending, [k for k in BOTTLES if k not in self.poured], str, BOTTLE_SLIDE
        )
        if near:  # the first in BOTTLES' order
            key = near[0][1]
            self.failure_active = True
            self.missed += 1
            self.missed_bottle = key
            self.emit("failure", what=f"{key}_grasp_missed")
            self.mark_reasoning("failure", self.reasoning(failure=True))

    def update_task(self) -> None:
        self._grasp_misses()
        h = self.held
        m = self.objects["machine"]
        if h is not None and h.key in BOTTLES:
            self._carry_steps += 1
            firm = self.width_target < 0.5 * h.grasp_width
            lifted = h.pos[2] - h.half[2] > 0.05
            if (
                h.key == "oil"
                and self.will_slip
                and not firm
                and lifted
                and "oil" not in self.poured
                and self._carry_steps >= self._slip_after
            ):
                self.will_slip = False
                self.missed_bottle = None
                self.release(reason="slipped")
                self.slipped += 1
                self.failure_active = True
                self.emit("failure", what="oil_slipped")
                self.mark_reasoning("failure", self.reasoning(failure=True))
                return
            mouth = h.top()
            over = np.all(np.abs(mouth[:2] - m.pos[:2]) < 0.06) and mouth[2] > m.top()[2]
            if over and tilt_of(h.rot) > POUR_TILT and h.key not in self.poured:
                c = self.pour_count.get(h.key, 0) + 1
                self.pour_count[h.key] = c
                if c >= POUR_STEPS:
                    self.poured.append(h.key)
                    self.emit("poured", ingredient=h.key)
                    self._set_food_colour((0.9, 0.8, 0.3) if h.key == "oil" else (0.9, 0.45, 0.25))
        if self.cooked_at is None and {"oil", "liquid"} <= set(self.poured) and self.held is None:
            if self._cook_start is None:
                self._cook_start = self.frame
            if self.frame - self._cook_start >= COOK_STEPS:
                self.cooked_at = self.frame
                self.place("scramble", (m.pos[0], m.pos[1], 0.03), support="machine")
                self._set_food_colour((0.95, 0.55, 0.2))
                self.emit("cooked")
        s = self.objects["spoon"]
        sc = self.objects["scramble"]
        if h is s:
            tip = s.pos - s.rot @ np.array([0.0, 0.0, SPOON_HALF])
            if (
                self.cooked_at is not None
                and not self.scooped
                and tip[2] < FOOD_Z
                and np.all(np.abs(tip[:2] - m.pos[:2]) < 0.07)
            ):
                self.scooped = True
                self.emit("scooped")
            p = self.objects["plate"]
            if self.scooped and not self.served and tip[2] < 0.05 and np.hypot(*(tip[:2] - p.pos[:2])) < 0.05:
                self.served = True
                self.place("scramble", (p.pos[0], p.pos[1], 0.012 + sc.half[2]), support="plate")
                self.emit("served")
            if self.scooped and not self.served:
                sc.pos = tip + np.array([0.0, 0.0, sc.half[2]])
                sc.support = "spoon"

    def task_info(self) -> dict:
        return {
            "poured": list(self.poured),
            "slipped": self.slipped,
            "missed": self.missed,
            "cooked": self.cooked_at is not None,
        }

    # ------------------------------------------------------------------ words
    def scene(self, failure: bool = False) -> str:
        parts = []
        if "oil" not in self.poured:
            parts.append(f"The oil bottle is located {side_phrase(self.objects['oil'].pos)}.")
        elif "liquid" not in self.poured:
            parts.append(
                "The oil has been poured into the cooking machine. The tomato and egg liquid is "
                f"{side_phrase(self.objects['liquid'].pos)}."
            )
        elif self.cooked_at is None:
            parts.append("The oil, tomatoes and egg liquid are in the cooking machine.")
        elif not self.served:
            parts.append(
                "The tomato-egg scramble is cooked in the cooking machine. The spoon hangs on the rack "
                f"{side_phrase(self.objects['spoon'].pos)}."
            )
        else:
            parts.append("The tomato-egg scramble is on the plate.")
        if not self.served:
            parts.append(f"The cooking machine is {side_phrase(self.objects['machine'].pos)}.")
        if failure:
            missed = self.missed_bottle
            parts.append(f"But the gripper closed beside the {BOTTLE_NAMES[missed]}." if missed else SLIPPED)
        return " ".join(parts)

    def reasoning(self, failure: bool = False) -> ReasoningContent:
        """R at a reasoning point; at a failure, the slip's or the missed grasp's (``missed_bottle``)."""
        todo = [p for p in self.plan if p not in self.done_steps]
        if failure and self.missed_bottle is not None:
            nxt = f"Retry to grasp the {BOTTLE_NAMES[self.missed_bottle]}."
        else:
            nxt = RETRY if failure else (todo[0] if todo else "The task is complete.")
        return ReasoningContent(
            scene=self.scene(failure), plan=tuple(self.plan), history=tuple(self.done_steps), next_step=nxt
        )
