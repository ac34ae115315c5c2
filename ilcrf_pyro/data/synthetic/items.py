"""The small objects: each kind's category, base size and shape, and the categories."""

from __future__ import annotations

from dataclasses import dataclass

from ilcrf_pyro.scene import Vec3

#: The paper's 19 arrangement categories (Section 6.2), in snake case.
OBJECT_CATEGORIES = (
    "book", "clean_tool", "laptop", "monitor", "keyboard", "mouse", "pen", "decoration",
    "dishware", "pan", "cushion", "tv", "desk_light", "floor_light", "utensil", "food",
    "shoe", "remote", "phone",
)


@dataclass(frozen=True)
class Item:
    """A kind of small object: its category, base size (front, side, height), shape."""

    category: str
    size: Vec3
    shape: str = "box"


#: The kinds of small object by name (an object's ``source_type``).
ITEMS: dict[str, Item] = {
    "laptop": Item("laptop", (0.25, 0.34, 0.23)),
    "monitor": Item("monitor", (0.2, 0.55, 0.45)),
    "keyboard": Item("keyboard", (0.15, 0.44, 0.03)),
    "mouse": Item("mouse", (0.11, 0.065, 0.04)),
    "tv": Item("tv", (0.22, 1.1, 0.65)),
    "remote": Item("remote", (0.05, 0.18, 0.025)),
    "phone": Item("phone", (0.15, 0.075, 0.01)),
    "book": Item("book", (0.23, 0.16, 0.035)),
    "book_upright": Item("book", (0.16, 0.035, 0.23)),
    "pen": Item("pen", (0.14, 0.012, 0.012)),
    "cushion": Item("cushion", (0.14, 0.42, 0.42)),
    "pillow": Item("cushion", (0.38, 0.6, 0.13)),
    "desk_lamp": Item("desk_light", (0.16, 0.16, 0.42), "cylinder"),
    "floor_lamp": Item("floor_light", (0.35, 0.35, 1.6), "cylinder"),
    "mug": Item("dishware", (0.09, 0.09, 0.1), "cylinder"),
    "glass": Item("dishware", (0.07, 0.07, 0.13), "cylinder"),
    "plate": Item("dishware", (0.26, 0.26, 0.025), "cylinder"),
    "bowl": Item("dishware", (0.16, 0.16, 0.07), "cylinder"),
    "frying_pan": Item("pan", (0.28, 0.28, 0.06), "cylinder"),
    "pot": Item("pan", (0.24, 0.24, 0.16), "cylinder"),
    "fork": Item("utensil", (0.19, 0.025, 0.015)),
    "knife": Item("utensil", (0.21, 0.02, 0.015)),
    "utensil_holder": Item("utensil", (0.11, 0.11, 0.2), "cylinder"),
    "fruit_bowl": Item("food", (0.28, 0.28, 0.12), "cylinder"),
    "snack": Item("food", (0.15, 0.2, 0.06)),
    "bread": Item("food", (0.12, 0.25, 0.1)),
    "vegetables": Item("food", (0.18, 0.22, 0.08)),
    "cereal_box": Item("food", (0.07, 0.2, 0.3)),
    "vase": Item("decoration", (0.12, 0.12, 0.3), "cylinder"),
    "plant": Item("decoration", (0.22, 0.22, 0.35), "cylinder"),
    "picture_frame": Item("decoration", (0.06, 0.2, 0.25)),
    "dish_soap": Item("clean_tool", (0.07, 0.07, 0.2), "cylinder"),
    "sponge": Item("clean_tool", (0.07, 0.1, 0.04)),
    "shoe": Item("shoe", (0.28, 0.1, 0.1)),
}

#: The kinds that fill free spots (top-up, decorating rules).
DECORATIONS = ("vase", "plant", "picture_frame")
