"""Object catalogue shared by every simulated task (paper Sec. 4.4 and appendix "Visual Grounding Tasks").

Each entry names an object, its colour, its primitive shape and size, attribute phrases (what it
looks like) and semantic facts (what it is for), and the data split it belongs to:

* ``seen_robot``: appears in robot demonstrations (the task props, the Single-Env objects and the
  paper's five Open-World objects seen in robot data: flower, mouse, cardholder, tissue, glasses case);
* ``seen_vl_only``: only in synthetic vision-language data (globe, teddy bear, straw hat, ...);
* ``unseen``: in neither (GoPro, Sprite, Starbucks Coffee, HDMI cable, Captain America model).

``category_id`` is the entry's position in ``CATALOGUE`` plus one (0 marks an empty object row):
new entries are appended so ids never move.

>>> by_name("blue cube").shape
'box'
>>> by_name("Sprite").split
'unseen'
"""

from __future__ import annotations

from dataclasses import dataclass

SPLITS = ("seen_robot", "seen_vl_only", "unseen")
SHAPES = ("box", "cylinder", "sphere", "capsule", "ellipsoid")


@dataclass(frozen=True)
class CatalogueEntry:
    """One object kind.

    ``size`` is the half-extent along the object's local x, y, z axes in metres (the gripper closes
    along y); ``attributes`` are visual phrases ("has a cylindrical form"), ``facts`` semantic
    phrases ("is a packaged drink"); both are written so that "the object which <phrase>" reads well.
    """

    name: str
    colour: str
    rgb: tuple[float, float, float]
    shape: str
    size: tuple[float, float, float]
    attributes: tuple[str, ...]
    facts: tuple[str, ...]
    split: str
    category_id: int = 0

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"catalogue entry {self.name!r}: shape {self.shape!r} not in {SHAPES}")
        if self.split not in SPLITS:
            raise ValueError(f"catalogue entry {self.name!r}: split {self.split!r} not in {SPLITS}")


def _e(name, colour, rgb, shape, size, attributes=(), facts=(), split="seen_robot") -> CatalogueEntry:
    return CatalogueEntry(
        name, colour, tuple(rgb), shape, tuple(size), tuple(attributes), tuple(facts), split
    )


_ENTRIES: tuple[CatalogueEntry, ...] = (
    # ---------------------------------------------------------------- Hotpot props
    _e("beef", "red", (0.72, 0.22, 0.25), "box", (0.030, 0.022, 0.010), facts=("is a kind of meat",)),
    _e(
        "green bok choy",
        "green",
        (0.25, 0.62, 0.22),
        "capsule",
        (0.028, 0.014, 0.014),
        facts=("is a leafy vegetable",),
    ),
    _e(
        "enoki mushrooms",
        "white",
        (0.93, 0.91, 0.80),
        "cylinder",
        (0.016, 0.016, 0.010),
        facts=("is a mushroom",),
    ),
    _e(
        "cabbage",
        "pale green",
        (0.72, 0.86, 0.55),
        "ellipsoid",
        (0.026, 0.020, 0.012),
        facts=("is a vegetable",),
    ),
    _e("plate", "white", (0.95, 0.95, 0.95), "cylinder", (0.055, 0.055, 0.006)),
    _e("pot", "dark grey", (0.25, 0.25, 0.28), "cylinder", (0.11, 0.11, 0.06)),
    _e("hotpot strainer", "silver", (0.78, 0.78, 0.82), "cylinder", (0.06, 0.06, 0.012)),
    # ---------------------------------------------------------------- Cocktail props (look-alike bottles)
    _e("white rum", "clear", (0.86, 0.86, 0.84), "cylinder", (0.021, 0.021, 0.07)),
    _e("lime juice", "lime green", (0.62, 0.80, 0.36), "cylinder", (0.021, 0.021, 0.07)),
    _e("mint syrup", "green", (0.40, 0.72, 0.45), "cylinder", (0.021, 0.021, 0.07)),
    _e("soda water", "clear blue", (0.78, 0.86, 0.92), "cylinder", (0.021, 0.021, 0.07)),
    _e("orange-flavored vodka", "orange", (0.92, 0.58, 0.30), "cylinder", (0.021, 0.021, 0.07)),
    _e("lemon-flavored vodka", "yellow", (0.92, 0.86, 0.38), "cylinder", (0.021, 0.021, 0.07)),
    _e("Blue Curacao", "blue", (0.25, 0.50, 0.85), "cylinder", (0.021, 0.021, 0.07)),
    _e("lemon juice", "yellow", (0.94, 0.90, 0.50), "cylinder", (0.021, 0.021, 0.07)),
    _e("yogurt", "white", (0.94, 0.93, 0.90), "cylinder", (0.021, 0.021, 0.07)),
    _e("grenadine syrup", "red", (0.78, 0.15, 0.22), "cylinder", (0.021, 0.021, 0.07)),
    _e("orange juice", "orange", (0.97, 0.65, 0.20), "cylinder", (0.021, 0.021, 0.07)),
    _e("glass", "clear", (0.80, 0.88, 0.92), "cylinder", (0.035, 0.035, 0.05)),
    # ---------------------------------------------------------------- TomatoEgg props
    _e("oil bottle", "yellow", (0.90, 0.78, 0.25), "cylinder", (0.022, 0.022, 0.075)),
    _e("tomato and egg liquid", "orange-red", (0.90, 0.40, 0.22), "cylinder", (0.030, 0.030, 0.045)),
    _e("cooking machine", "white", (0.88, 0.88, 0.86), "box", (0.09, 0.09, 0.06)),
    _e("spoon", "wooden", (0.70, 0.52, 0.32), "capsule", (0.012, 0.012, 0.09)),
    _e("tomato-egg scramble", "orange-yellow", (0.95, 0.55, 0.20), "ellipsoid", (0.022, 0.022, 0.008)),
    # ------------------------------------------------ Single-Env grounding (seen in robot data)
    _e(
        "blue cube",
        "blue",
        (0.15, 0.30, 0.85),
        "box",
        (0.022, 0.022, 0.022),
        attributes=("is identified by its blue shade", "has sharp corners and flat faces"),
        facts=("is a solid form useful for creating stable structures", "is a building block toy"),
    ),
    _e(
        "eggplant",
        "purple",
        (0.42, 0.18, 0.52),
        "ellipsoid",
        (0.045, 0.022, 0.022),
        attributes=("exhibits a purple coloration", "has an elongated, glossy body"),
        facts=("is a common ingredient in ratatouille", "is a vegetable"),
    ),
    _e(
        "coconut water bottle",
        "white and green",
        (0.86, 0.92, 0.84),
        "cylinder",
        (0.024, 0.024, 0.055),
        attributes=("has a cylindrical form", "is tall and narrow"),
        facts=("is a packaged drink", "keeps you hydrated"),
    ),
    _e(
        "black mouse",
        "black",
        (0.08, 0.08, 0.09),
        "ellipsoid",
        (0.035, 0.022, 0.016),
        attributes=("has a smooth, arching shape that fits the palm", "is black and low"),
        facts=("is a key component of a typical office workstation", "moves a cursor on a screen"),
    ),
    # ---------------------------------------------------------------- Open-World: seen in robot data
    _e(
        "flower",
        "pink",
        (0.92, 0.45, 0.65),
        "sphere",
        (0.024, 0.024, 0.024),
        attributes=("has soft pink petals",),
        facts=("is often given as a romantic gift", "grows in a garden"),
    ),
    _e(
        "cardholder",
        "brown",
        (0.45, 0.28, 0.15),
        "box",
        (0.040, 0.014, 0.008),
        attributes=("is flat and made of leather",),
        facts=("keeps bank cards together",),
    ),
    _e(
        "tissue",
        "white",
        (0.97, 0.97, 0.97),
        "box",
        (0.045, 0.028, 0.020),
        attributes=("is a soft white box",),
        facts=("is used to wipe a runny nose",),
    ),
    _e(
        "glasses case",
        "dark blue",
        (0.12, 0.16, 0.35),
        "capsule",
        (0.016, 0.016, 0.045),
        attributes=("has a rounded, hard shell",),
        facts=("protects a pair of spectacles",),
    ),
    # ------------------------------------------------ Open-World: only in vision-language data
    _e(
        "globe",
        "blue and green",
        (0.25, 0.55, 0.75),
        "sphere",
        (0.032, 0.032, 0.032),
        attributes=("is a round ball painted with continents",),
        facts=("shows the countries of the world",),
        split="seen_vl_only",
    ),
    _e(
        "teddy bear",
        "light brown",
        (0.72, 0.52, 0.32),
        "ellipsoid",
        (0.030, 0.026, 0.035),
        attributes=("is soft and furry",),
        facts=("is a cuddly toy for children",),
        split="seen_vl_only",
    ),
    _e(
        "straw hat",
        "beige",
        (0.90, 0.80, 0.55),
        "cylinder",
        (0.045, 0.045, 0.012),
        attributes=("is woven and wide-brimmed",),
        facts=("shades your head from the sun",),
        split="seen_vl_only",
    ),
    _e(
        "binoculars",
        "black",
        (0.10, 0.10, 0.10),
        "box",
        (0.030, 0.025, 0.018),
        attributes=("has two barrels side by side",),
        facts=("helps you see distant birds",),
        split="seen_vl_only",
    ),
    _e(
        "trowel",
        "silver",
        (0.70, 0.70, 0.72),
        "box",
        (0.050, 0.018, 0.008),
        attributes=("has a pointed metal blade",),
        facts=("is a gardening tool for digging",),
        split="seen_vl_only",
    ),
    _e(
        "croissant",
        "golden",
        (0.86, 0.62, 0.28),
        "capsule",
        (0.018, 0.018, 0.038),
        attributes=("is flaky and crescent-shaped",),
        facts=("is a French breakfast pastry",),
        split="seen_vl_only",
    ),
    _e(
        "map",
        "beige",
        (0.88, 0.83, 0.68),
        "box",
        (0.050, 0.035, 0.004),
        attributes=("is a flat paper item",),
        facts=("helps you find your way",),
        split="seen_vl_only",
    ),
    _e(
        "magnifying glass",
        "brown",
        (0.55, 0.36, 0.20),
        "cylinder",
        (0.030, 0.030, 0.008),
        attributes=("has a wooden handle and a circular lens",),
        facts=("is used to get a closer look at fine print",),
        split="seen_vl_only",
    ),
    _e(
        "VR headset",
        "grey",
        (0.35, 0.35, 0.38),
        "box",
        (0.040, 0.025, 0.022),
        attributes=("is a grey box-shaped goggle",),
        facts=("shows virtual worlds",),
        split="seen_vl_only",
    ),
    _e(
        "lantern",
        "black",
        (0.12, 0.12, 0.12),
        "cylinder",
        (0.025, 0.025, 0.045),
        attributes=("is black with a metal structure",),
        facts=("holds light and can be carried",),
        split="seen_vl_only",
    ),
    # ---------------------------------------------------------------- Open-World: unseen in either
    _e(
        "GoPro",
        "black",
        (0.15, 0.15, 0.15),
        "box",
        (0.022, 0.018, 0.018),
        attributes=("is a small black box with a lens",),
        facts=("films action videos",),
        split="unseen",
    ),
    _e(
        "Sprite",
        "green",
        (0.20, 0.65, 0.30),
        "cylinder",
        (0.022, 0.022, 0.055),
        attributes=("is a green can",),
        facts=("is a lemon-lime soda",),
        split="unseen",
    ),
    _e(
        "Starbucks Coffee",
        "white",
        (0.92, 0.90, 0.86),
        "cylinder",
        (0.024, 0.024, 0.050),
        attributes=("is a white cup with a green logo",),
        facts=("is a coffee drink that keeps you awake",),
        split="unseen",
    ),
    _e(
        "HDMI cable",
        "black",
        (0.05, 0.05, 0.06),
        "capsule",
        (0.010, 0.010, 0.045),
        attributes=("is a thin black cord",),
        facts=("connects a laptop to a screen",),
        split="unseen",
    ),
    _e(
        "Captain America model",
        "red, white and blue",
        (0.70, 0.20, 0.25),
        "capsule",
        (0.016, 0.016, 0.040),
        attributes=("carries a round striped shield",),
        facts=("is a superhero figure",),
        split="unseen",
    ),
    # ---------------------------------------------------------------- Open-World: extra robot-data objects
    _e(
        "apple",
        "red",
        (0.80, 0.12, 0.15),
        "sphere",
        (0.026, 0.026, 0.026),
        attributes=("is round and red",),
        facts=("is a fruit that grows on trees",),
    ),
    _e(
        "banana",
        "yellow",
        (0.95, 0.85, 0.25),
        "capsule",
        (0.016, 0.016, 0.045),
        attributes=("is long, curved and yellow",),
        facts=("is a fruit rich in potassium",),
    ),
    _e(
        "red pepper",
        "red",
        (0.85, 0.12, 0.10),
        "ellipsoid",
        (0.026, 0.024, 0.028),
        attributes=("is glossy and red",),
        facts=("is a vegetable used in stir-fries",),
    ),
    _e(
        "alarm clock",
        "black",
        (0.10, 0.10, 0.12),
        "cylinder",
        (0.030, 0.030, 0.022),
        attributes=("is black and round",),
        facts=("wakes you up in the morning",),
    ),
    _e(
        "seashell",
        "cream",
        (0.95, 0.88, 0.78),
        "ellipsoid",
        (0.030, 0.024, 0.012),
        attributes=("is ridged and fan-shaped",),
        facts=("is found on a beach",),
    ),
    _e(
        "mug",
        "red",
        (0.75, 0.15, 0.15),
        "cylinder",
        (0.028, 0.028, 0.035),
        attributes=("has a handle and an open top",),
        facts=("holds a hot drink",),
    ),
    _e(
        "book",
        "green",
        (0.15, 0.45, 0.25),
        "box",
        (0.045, 0.032, 0.012),
        attributes=("is open and has pages with text",),
        facts=("is something to read",),
    ),
    _e(
        "toy car",
        "yellow",
        (0.95, 0.75, 0.10),
        "box",
        (0.040, 0.020, 0.015),
        attributes=("has four little wheels",),
        facts=("is a toy that children push around",),
    ),
    _e(
        "sponge",
        "yellow",
        (0.95, 0.90, 0.35),
        "box",
        (0.035, 0.022, 0.014),
        attributes=("is soft and porous",),
        facts=("is used for washing dishes",),
    ),
    _e(
        "tennis ball",
        "fluorescent yellow",
        (0.80, 0.95, 0.20),
        "sphere",
        (0.024, 0.024, 0.024),
        attributes=("is fuzzy and round",),
        facts=("is hit with a racket",),
    ),
)

CATALOGUE: tuple[CatalogueEntry, ...] = tuple(
    CatalogueEntry(**{**e.__dict__, "category_id": i + 1}) for i, e in enumerate(_ENTRIES)
)
_BY_NAME = {e.name: e for e in CATALOGUE}
NUM_CATEGORIES = len(CATALOGUE) + 1  # ids 1..len, 0 = empty row

SINGLE_ENV_OBJECTS = ("blue cube", "eggplant", "coconut water bottle", "black mouse")
# The paper's twenty Open-World test objects (5 seen in robot data, 10 VL only, 5 unseen).
OPEN_WORLD_TEST_OBJECTS = (
    "flower",
    "black mouse",
    "cardholder",
    "tissue",
    "glasses case",
    "globe",
    "teddy bear",
    "straw hat",
    "binoculars",
    "trowel",
    "croissant",
    "map",
    "magnifying glass",
    "VR headset",
    "lantern",
    "GoPro",
    "Sprite",
    "Starbucks Coffee",
    "HDMI cable",
    "Captain America model",
)
_TASK_PROP_RANGE = range(0, 24)  # entries above are task props, not grounding objects


def by_name(name: str) -> CatalogueEntry:
    """The entry called ``name``; KeyError lists the known names."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no catalogue entry {name!r}; known: {sorted(_BY_NAME)}") from None


def by_id(category_id: int) -> CatalogueEntry:
    if not 1 <= category_id <= len(CATALOGUE):
        raise KeyError(f"category id {category_id} out of range 1..{len(CATALOGUE)}")
    return CATALOGUE[category_id - 1]


def grounding_objects(splits: tuple[str, ...] = SPLITS) -> tuple[CatalogueEntry, ...]:
    """Graspable grounding objects (the task props excluded) whose split is in ``splits``."""
    for s in splits:
        if s not in SPLITS:
            raise ValueError(f"unknown split {s!r}; known: {SPLITS}")
    props = {CATALOGUE[i].name for i in _TASK_PROP_RANGE}
    return tuple(e for e in CATALOGUE if e.name not in props and e.split in splits)
