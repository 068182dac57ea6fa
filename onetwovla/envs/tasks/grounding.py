"""Visual grounding: pick up the object the instruction refers to (paper Sec. 4.4, appendix
"Visual Grounding Tasks").

* ``GroundingSingle``: the paper's Single-Env set, blue cube, eggplant, coconut water bottle and
  black mouse, at random positions;
* ``GroundingOpenWorld``: five objects drawn from the catalogue's ``splits`` (default: seen in robot
  data) on a table whose colours change per episode (a stand-in for the paper's diverse
  environments); ``target_splits`` picks where the target comes from at evaluation.

Instructions refer to the target by ``name``, ``spatial`` relation, ``attribute`` or ``semantic``
feature and are unique in the scene; the reasoning is one sentence naming the object and adding
the information the instruction did not give ("I need to pick up the black mouse, which is to
the left back of the eggplant, ..."). Success: the target held 8 cm up for ``LIFT_HOLD`` frames
(see ``onetwovla.envs.base``); lifting another object to that height ends the episode as a failure.

The first time the gripper closes in an episode (on an object or on nothing), the task emits a
``first_close`` event: the frame, the tool point's distance to the target's grasp point (3-D, and
split into across and above) and the scene object whose grasp point is nearest. It tells an
action that went for the named object and missed the grasp from one that went elsewhere, which
success alone does not, and a close beside the object from one above it. Where the close is more
than ``MISS_XY_CM`` across from the target's grasp point, the event also says whether the miss
points at another scene object (within ``TOWARD_DEG`` of the direction to its grasp point): an
action that reads a blend of the target's row and another's lands between them. ``toward_chance``
is the share of all directions that would count, the rate a miss in a random direction scores.
"""

from __future__ import annotations

import numpy as np

from onetwovla.data.reasoning import ReasoningContent
from onetwovla.envs.base import ObjectSpec, TabletopEnv
from onetwovla.envs.catalogue import SINGLE_ENV_OBJECTS, SPLITS, by_name, grounding_objects
from onetwovla.envs.language import join_and, relation, side_phrase

REFERENCE_TYPES = ("name", "spatial", "attribute", "semantic")
LIFT = 0.08
MISS_XY_CM = 1.0
"""A first close further across from the target's grasp point has a direction (``toward``)."""
TOWARD_DEG = 25.0
"""A miss points at an object when it is within this angle of the direction to the object."""
_DIRECTIONS = np.linspace(0.0, 2.0 * np.pi, 3600, endpoint=False)


def miss_direction(miss_xy, others_xy, names) -> tuple[str, float]:
    """``(name, chance)``: the object among ``others_xy`` (offsets from the target, (N, 2)) that the
    miss ``miss_xy`` (tool point - target, (2,)) points at within ``TOWARD_DEG`` (the nearest in angle;
    ``""``: none), and the share of directions in the plane that point at one of them (the union of
    their cones, on a 0.1 degree grid)."""
    others = np.asarray(others_xy, dtype=np.float64).reshape(-1, 2)
    miss = np.asarray(miss_xy, dtype=np.float64)
    if not len(others):
        return "", 0.0
    angles = np.arctan2(others[:, 1], others[:, 0])

    def gap(a):  # the unsigned angle between a and each object's direction, in [0, pi]
        return np.abs((np.asarray(a)[..., None] - angles + np.pi) % (2 * np.pi) - np.pi)

    cone = np.deg2rad(TOWARD_DEG)
    chance = float((gap(_DIRECTIONS) <= cone).any(axis=1).mean())
    gaps = gap(np.arctan2(miss[1], miss[0]))
    i = int(np.argmin(gaps))
    return (names[i] if gaps[i] <= cone else ""), chance


TABLE_COLOURS = (
    (0.62, 0.48, 0.34),
    (0.85, 0.85, 0.82),
    (0.35, 0.25, 0.18),
    (0.55, 0.6, 0.65),
    (0.75, 0.65, 0.5),
    (0.3, 0.4, 0.35),
    (0.8, 0.72, 0.6),
    (0.5, 0.45, 0.5),
)
FLOOR_COLOURS = ((0.35, 0.33, 0.32), (0.2, 0.22, 0.25), (0.5, 0.45, 0.4), (0.42, 0.36, 0.3))


def key_of(name: str) -> str:
    return name.lower().replace(" ", "_").replace("-", "_").replace(",", "")


def references(positions: dict[str, np.ndarray], target: str) -> dict[str, list[tuple[str, str]]]:
    """Unique ways to refer to ``target`` among the objects at ``positions`` (name -> xyz):
    ``{type: [(instruction, reasoning sentence), ...]}`` for the four reference types."""
    others = [n for n in positions if n != target]
    e = by_name(target)
    tpos = positions[target]

    def rel_to(anchor: str) -> str | None:
        return relation(tpos, positions[anchor], min_dist=0.05)

    # spatial phrases that single the target out
    spatial: list[str] = []
    for a in sorted(others, key=lambda n: np.linalg.norm(positions[n][:2] - tpos[:2])):
        r = rel_to(a)
        if r is None:
            continue
        clash = any(relation(positions[o], positions[a], 0.05) == r for o in others if o != a)
        if not clash:
            spatial.append(f"is {r} the {a}")
    ys = sorted(positions.values(), key=lambda p: -p[1])
    if ys[0] is tpos and ys[0][1] - ys[1][1] > 0.05:
        spatial.append("is on the left side of the table")
    if ys[-1] is tpos and ys[-2][1] - ys[-1][1] > 0.05:
        spatial.append("is on the right side of the table")
    xs = sorted(positions.values(), key=lambda p: -p[0])
    if xs[0] is tpos and xs[0][0] - xs[1][0] > 0.05:
        spatial.append("is at the back of the table")
    if xs[-1] is tpos and xs[-2][0] - xs[-1][0] > 0.05:
        spatial.append("is at the front of the table")
    colour = f"exhibits a {e.colour} coloration"
    attrs = [a for a in e.attributes if all(a not in by_name(o).attributes for o in others)]
    if all(by_name(o).colour != e.colour for o in others):
        attrs.insert(0, colour)
    facts = [f for f in e.facts if all(f not in by_name(o).facts for o in others)]

    where = spatial[0] if spatial else f"is {side_phrase(tpos)}"
    look = e.attributes[0] if e.attributes else f"is {e.colour}"
    fact = e.facts[0] if e.facts else None

    def sentence(*pieces: str | None) -> str:
        ps = [p for p in pieces if p]
        return f"I need to pick up the {target}, which {join_and(ps)}."

    out: dict[str, list[tuple[str, str]]] = {t: [] for t in REFERENCE_TYPES}
    out["name"] = [
        (f"Pick up the {target}.", sentence(where, look, fact)),
        (f"Bring me the {target}.", sentence(where, fact)),
    ]
    for i, s in enumerate(spatial[:5]):
        verb = ("Pick up", "Hand me", "Give me")[i % 3]
        out["spatial"].append((f"{verb} the object which {s}.", sentence(look, fact)))
    for i, a in enumerate(attrs[:5]):
        verb = ("Pick up", "Hand me", "Give me")[i % 3]
        out["attribute"].append((f"{verb} the object which {a}.", sentence(where, fact)))
    for i, f in enumerate(facts[:5]):
        verb = ("Pick up", "Hand me", "Give me")[i % 3]
        out["semantic"].append((f"{verb} the object which {f}.", sentence(where, look)))
    return out


class GroundingEnv(TabletopEnv):
    """Base of the two grounding tasks: ``pool`` lists every object that may appear."""

    task_id = "Grounding"
    default_max_steps = 150
    pool: tuple[str, ...] = SINGLE_ENV_OBJECTS

    def __init__(self, reference: str | None = None, **kwargs):
        if reference is not None and reference not in REFERENCE_TYPES:
            raise ValueError(f"{self.task_id}: reference {reference!r} not in {REFERENCE_TYPES}")
        self.reference = reference
        super().__init__(**kwargs)

    def object_specs(self) -> list[ObjectSpec]:
        return [ObjectSpec(key_of(n), n, grasp_width=min(2 * by_name(n).size[1], 0.07)) for n in self.pool]

    def choose_scene(self, rng) -> tuple[list[str], str]:
        names = list(self.pool)
        return names, names[int(rng.integers(len(names)))]

    def reset_task(self, rng, options) -> None:
        names, target = self.choose_scene(rng)
        order = [names[i] for i in rng.permutation(len(names))]
        self.row_keys = [key_of(n) for n in order]
        placed: list[np.ndarray] = []
        for n in order:
            for _ in range(200):
                p = np.array([rng.uniform(-0.08, 0.24), rng.uniform(-0.26, 0.26)])
                if all(np.linalg.norm(p - q) > 0.11 for q in placed):
                    break
            placed.append(p)
            self.place(key_of(n), (p[0], p[1], by_name(n).size[2]), yaw=rng.uniform(-0.4, 0.4))
        self.scene_names = order
        self.target = target
        positions = {n: self.objects[key_of(n)].pos for n in order}
        self.refs = references(positions, target)
        types = [t for t in REFERENCE_TYPES if self.refs[t]]
        kind = self.reference if self.reference in types else types[int(rng.integers(len(types)))]
        self.reference_type = kind
        self.instruction, text = self.refs[kind][int(rng.integers(len(self.refs[kind])))]
        self.wrong: str | None = None
        self.first_close: dict | None = None
        self.plan = [f"Pick up the {target}."]
        alternatives = [(i, r) for t in REFERENCE_TYPES for (i, r) in self.refs[t]]
        self.mark_reasoning(
            "start",
            ReasoningContent(free_text=text),
            alternatives=[(i, ReasoningContent(free_text=r)) for i, r in alternatives],
        )

    def update_task(self) -> None:
        if self.first_close is None:
            self._record_first_close()
        h = self.held
        if h is None or self.success or self.wrong is not None:
            self.lift_held(False)
            return
        up = h.pos[2] - h.half[2] > LIFT
        if up and h.entry.name != self.target:
            self.wrong = h.entry.name
            self.emit("failure", what="wrong_object", object=h.entry.name)
        elif self.lift_held(up):
            self.success = True
            self.complete_step(self.plan[0])
            self.mark_reasoning("subtask", ReasoningContent(free_text=f"I have picked up the {self.target}."))

    def _record_first_close(self) -> None:
        """At the episode's first close (``grasped`` or ``closed_empty`` this step): how far the
        tool point is from each scene object's grasp point (3-D, cm), and from the target's
        horizontally and in height (positive: above it), with the frame and, for a miss across,
        the object it points at (``toward``, see :func:`miss_direction`), as a ``first_close``
        event."""
        if not any(e["type"] in ("grasped", "closed_empty") for e in self.events):
            return
        tcp = self.ee_pos
        dist = {
            n: 100.0 * float(np.linalg.norm(self.objects[key_of(n)].grasp_point() - tcp))
            for n in self.scene_names
        }
        nearest = min(dist, key=dist.__getitem__)
        target_gp = self.objects[key_of(self.target)].grasp_point()
        to_target = target_gp - tcp
        xy_cm = 100.0 * float(np.hypot(to_target[0], to_target[1]))
        toward, chance = None, None
        if xy_cm > MISS_XY_CM:
            others = [n for n in self.scene_names if n != self.target]
            offsets = [self.objects[key_of(n)].grasp_point()[:2] - target_gp[:2] for n in others]
            toward, chance = miss_direction(-to_target[:2], offsets, others)
            chance = round(chance, 3)
        self.first_close = {
            "frame": int(self.frame),
            "target_cm": round(dist[self.target], 2),
            "target_xy_cm": round(xy_cm, 2),
            "above_target_cm": round(-100.0 * float(to_target[2]), 2),
            "nearest": nearest,
            "nearest_cm": round(dist[nearest], 2),
            "on_target": nearest == self.target,
            "toward": toward,
            "toward_chance": chance,
        }
        self.emit("first_close", **self.first_close)

    def _failed(self) -> bool:
        return self.wrong is not None

    def task_info(self) -> dict:
        return {"target": self.target, "reference_type": self.reference_type}


class GroundingSingleEnv(GroundingEnv):
    """Single-Env: the paper's four objects (blue cube, eggplant, coconut water bottle, black mouse)."""

    task_id = "GroundingSingle"
    pool = SINGLE_ENV_OBJECTS


class GroundingOpenWorldEnv(GroundingEnv):
    """Open-World: ``num_scene_objects`` catalogue objects per episode, varied table and floor colours."""

    task_id = "GroundingOpenWorld"
    pool = tuple(e.name for e in grounding_objects())

    def __init__(
        self,
        splits: tuple[str, ...] | list[str] = ("seen_robot",),
        target_splits: tuple[str, ...] | list[str] | None = None,
        num_scene_objects: int = 5,
        **kwargs,
    ):
        self.splits = tuple(splits)
        self.target_splits = tuple(target_splits) if target_splits is not None else self.splits
        for s in (*self.splits, *self.target_splits):
            if s not in SPLITS:
                raise ValueError(f"GroundingOpenWorld: unknown split {s!r}; known: {SPLITS}")
        self.num_scene_objects = int(num_scene_objects)
        if not 2 <= self.num_scene_objects <= 8:
            raise ValueError(
                f"GroundingOpenWorld: num_scene_objects must be in [2, 8], got {num_scene_objects}"
            )
        super().__init__(**kwargs)
        if self.num_objects < self.num_scene_objects:
            raise ValueError(
                f"GroundingOpenWorld: num_objects={self.num_objects} < num_scene_objects="
                f"{self.num_scene_objects}"
            )

    def object_specs(self) -> list[ObjectSpec]:
        # rows are assigned per episode to the objects in the scene (see reset_task)
        return [
            ObjectSpec(key_of(n), n, grasp_width=min(2 * by_name(n).size[1], 0.07), row=False)
            for n in self.pool
        ]

    def choose_scene(self, rng) -> tuple[list[str], str]:
        targets = [e.name for e in grounding_objects(self.target_splits)]
        target = targets[int(rng.integers(len(targets)))]
        others = [e.name for e in grounding_objects(self.splits) if e.name != target]
        pick = [others[i] for i in rng.permutation(len(others))[: self.num_scene_objects - 1]]
        t = TABLE_COLOURS[int(rng.integers(len(TABLE_COLOURS)))]
        f = FLOOR_COLOURS[int(rng.integers(len(FLOOR_COLOURS)))]
        self.model.geom_rgba[self.model.geom("table").id, :3] = t
        self.model.geom_rgba[self.model.geom("floor").id, :3] = f
        return [target, *pick], target
