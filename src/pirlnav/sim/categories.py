"""Semantic categories and room types of the embedded houses.

The first six categories are HM3D ObjectNav's goal categories, in the task's id order
(REFERENCE.md: chair 0, bed 1, plant 2, toilet 3, tv_monitor 4, sofa 5), so a category id is
also the `objectgoal` sensor value. Distractors follow, then structure.
"""

GOAL_CATEGORIES: tuple[str, ...] = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")

DISTRACTOR_CATEGORIES: tuple[str, ...] = (
    "table",
    "cabinet",
    "sink",
    "bathtub",
    "counter",
    "armchair",
    "shelf",
    "lamp",
    "nightstand",
    "wardrobe",
    "fridge",
    "desk",
)

STRUCTURE_CATEGORIES: tuple[str, ...] = ("wall", "floor", "ceiling", "stairs", "door_frame")

CATEGORIES: tuple[str, ...] = GOAL_CATEGORIES + DISTRACTOR_CATEGORIES + STRUCTURE_CATEGORIES
CATEGORY_ID: dict[str, int] = {name: i for i, name in enumerate(CATEGORIES)}

ROOM_TYPES: tuple[str, ...] = (
    "bedroom",
    "bathroom",
    "kitchen",
    "living_room",
    "dining_room",
    "office",
    "hallway",
)
ROOM_TYPE_ID: dict[str, int] = {name: i for i, name in enumerate(ROOM_TYPES)}

# Texture kinds the renderer knows (see sim/render.py, `_texture`).
TEXTURE_PLAIN, TEXTURE_WOOD, TEXTURE_TILES, TEXTURE_FABRIC, TEXTURE_STRIPES, TEXTURE_NOISE = range(
    6
)


def goal_category_id(name: str) -> int:
    """The `objectgoal` id of a goal category name; ValueError names the known ones."""
    if name not in GOAL_CATEGORIES:
        raise ValueError(f"unknown goal category {name!r}; known: {', '.join(GOAL_CATEGORIES)}")
    return GOAL_CATEGORIES.index(name)


# Objects an agent may take for a goal (paper section 7, "semantic confusion": an armchair for
# a sofa). Goal category -> categories that look or serve alike; used by failure analysis.
SIMILAR_CATEGORIES: dict[str, tuple[str, ...]] = {
    "chair": ("armchair", "sofa", "desk"),
    "bed": ("sofa", "nightstand"),
    "plant": ("lamp",),
    "toilet": ("sink", "bathtub"),
    "tv_monitor": ("cabinet", "table", "shelf", "desk"),  # what a TV stands on or near
    "sofa": ("armchair", "bed", "chair"),
}
