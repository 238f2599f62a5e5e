"""The generator's objects: shapes built from polygons, their colours, textures and heights.

Shapes are chosen so that a grasp is not simply the centroid closed across the principal axis: L, T
and U shapes, rings and mugs whose centroid lies off the object or on a part too wide to grasp, tools
with a head and a shaft, alongside boxes, discs, bars and irregular polygons; and pens, thin and barely
raised (a marker lies 1-2 cm high), which a height channel hardly shows, so that the segmenter learns to
find an object by its colours too, as Cornell's pens and markers need. Each object has its own size and
proportions, so a fixed-size rectangle fits only some of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maskgd.data.synthetic.config import OBJECT, POSE_SCALE, SyntheticConfig, stream
from maskgd.data.synthetic.drawing import COLS, ROWS, hsv_colour

SHAPES = ("box", "disc", "bar", "L", "T", "U", "handle", "ring", "mug", "tool", "polygon", "pen")
# Shapes whose grasps lie off the centroid or off the principal axis are drawn twice as often, and pens,
# whose height is the hardest to see.
_SHAPE_WEIGHTS = np.array([1, 1, 1, 2, 1, 2, 1, 2, 2, 2, 1, 2], dtype=np.float64) / 18
# A pen's height above the table is its diameter, in metres.
_PEN_HEIGHT_M = (0.007, 0.016)


@dataclass(frozen=True)
class ObjectSpec:
    """An object in its own frame, centred on its centroid: polygons (unioned), colours, texture
    and height."""

    object_id: int
    shape: str
    parts: tuple[np.ndarray, ...]
    colour: tuple[int, int, int]
    second_colour: tuple[int, int, int]
    texture: str
    height_m: float


def rectangle(length: float, width: float, cx: float = 0.0, cy: float = 0.0) -> np.ndarray:
    return np.array(
        [
            [cx - length / 2, cy - width / 2],
            [cx + length / 2, cy - width / 2],
            [cx + length / 2, cy + width / 2],
            [cx - length / 2, cy + width / 2],
        ]
    )


def ellipse(rx: float, ry: float, cx: float = 0.0, cy: float = 0.0, points: int = 48) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, points, endpoint=False)
    return np.column_stack([cx + rx * np.cos(t), cy + ry * np.sin(t)])


def annulus(outer: float, inner: float, segments: int = 16) -> list[np.ndarray]:
    """A ring as quadrilateral segments: each has edges along the rim (normals radial, the direction
    a gripper closes across it) and its union has the hole."""
    t = np.linspace(0, 2 * np.pi, segments + 1)
    return [
        np.array(
            [
                [outer * np.cos(a), outer * np.sin(a)],
                [outer * np.cos(b), outer * np.sin(b)],
                [inner * np.cos(b), inner * np.sin(b)],
                [inner * np.cos(a), inner * np.sin(a)],
            ]
        )
        for a, b in zip(t[:-1], t[1:], strict=True)
    ]


def shape_parts(shape: str, rng: np.random.Generator) -> list[np.ndarray]:
    if shape == "box":
        return [rectangle(rng.uniform(50, 105), rng.uniform(35, 85))]
    if shape == "disc":
        radius = rng.uniform(22, 48)
        return [ellipse(radius, radius * rng.uniform(0.8, 1.0))]
    if shape == "bar":
        return [rectangle(rng.uniform(90, 170), rng.uniform(10, 30))]
    if shape == "L":
        width, arm1, arm2 = rng.uniform(14, 26), rng.uniform(65, 115), rng.uniform(60, 105)
        return [rectangle(arm1, width, arm1 / 2, width / 2), rectangle(width, arm2, width / 2, arm2 / 2)]
    if shape == "T":
        width, top, stem = rng.uniform(16, 32), rng.uniform(70, 125), rng.uniform(50, 95)
        return [rectangle(top, width, 0, width / 2), rectangle(width, stem, 0, width + stem / 2 - 1)]
    if shape == "U":
        width, base, arm = rng.uniform(14, 26), rng.uniform(65, 110), rng.uniform(45, 90)
        return [
            rectangle(base, width, 0, width / 2),
            rectangle(width, arm, -base / 2 + width / 2, width + arm / 2 - 1),
            rectangle(width, arm, base / 2 - width / 2, width + arm / 2 - 1),
        ]
    if shape == "handle":  # a pan: a round head and a straight grip
        radius, grip, grip_width = rng.uniform(24, 40), rng.uniform(55, 95), rng.uniform(12, 22)
        return [ellipse(radius, radius), rectangle(grip, grip_width, radius + grip / 2 - 2, 0)]
    if shape == "ring":
        outer = rng.uniform(40, 62)
        return annulus(outer, outer - rng.uniform(12, 22))
    if shape == "mug":  # a body wider than the gripper opens, and a loop of a handle beside it
        radius, bar, reach, span = rng.uniform(58, 70), rng.uniform(8, 13), rng.uniform(26, 38), rng.uniform(40, 60)
        side = radius - 4
        return [
            ellipse(radius, radius),
            rectangle(reach, bar, side + reach / 2, -span / 2 + bar / 2),
            rectangle(reach, bar, side + reach / 2, span / 2 - bar / 2),
            rectangle(bar, span, side + reach - bar / 2, 0),
        ]
    if shape == "tool":  # a hammer: a shaft and a head across its end
        shaft, shaft_width = rng.uniform(110, 190), rng.uniform(10, 18)
        head, head_width = rng.uniform(45, 75), rng.uniform(18, 30)
        return [rectangle(shaft, shaft_width), rectangle(head_width, head, shaft / 2 + head_width / 2 - 1, 0)]
    if shape == "pen":  # a thin shaft and a slightly wider cap over one end
        shaft, width, cap = rng.uniform(70, 150), rng.uniform(7, 14), rng.uniform(15, 30)
        return [rectangle(shaft, width), rectangle(cap, width + rng.uniform(1, 4), (shaft - cap) / 2, 0)]
    if shape == "polygon":
        count = int(rng.integers(5, 10))
        angles = np.sort(rng.uniform(0, 2 * np.pi, count))
        radii = rng.uniform(25, 55, count)
        return [np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])]
    raise ValueError(f"unknown shape {shape!r}")


def make_object(config: SyntheticConfig, object_id: int) -> ObjectSpec:
    """Object ``object_id``: the first objects take every shape in turn, the rest draw one. Its size
    (``config.object_scale``) and proportions (squashed up to 20% one way) are its own."""
    rng = stream(config, OBJECT, object_id)
    shape = SHAPES[object_id % len(SHAPES)] if object_id < len(SHAPES) else str(rng.choice(SHAPES, p=_SHAPE_WEIGHTS))
    parts = shape_parts(shape, rng)
    squash = rng.uniform(0.83, 1.2)
    size = np.array([squash, 1 / squash]) * rng.uniform(*config.object_scale)
    if shape in ("mug", "ring"):  # smaller, a mug's body fits the gripper and a ring's hole closes up
        size = np.clip(size, 1.0, 1.15)
    parts = [part * size for part in parts]
    if len(parts) == 1:
        parts = [graspable(parts[0], config)]
    centroid = np.concatenate(parts).mean(axis=0)
    # Some are black, grey or pale (real objects often are: a phone, a white rack), the rest
    # coloured; all kept away from pure white, which is what the segmenter paints the background.
    neutral = rng.random() < config.neutral_share
    colour = hsv_colour(rng, (0.0, 0.12), (0.08, 0.85)) if neutral else hsv_colour(rng, (0.35, 1.0), (0.3, 0.85))
    return ObjectSpec(
        object_id=object_id,
        shape=shape,
        parts=tuple(part - centroid for part in parts),
        colour=colour,
        second_colour=hsv_colour(rng, (0.2, 1.0), (0.2, 0.8)),
        texture=str(rng.choice(["solid", "stripes", "checker", "speckle"])),
        height_m=float(rng.uniform(*_PEN_HEIGHT_M) if shape == "pen" else rng.uniform(0.01, 0.08)),  # a phone to a mug
    )


def narrowest_width(points: np.ndarray) -> float:
    """The least distance between two parallel lines that enclose ``points`` (to within a degree of
    their direction): how far a gripper must open to close across them at their narrowest."""
    angles = np.deg2rad(np.arange(180.0))
    # Element by element, not a matrix product, so that no CPU's fused multiply-add moves the figure.
    extents = points[:, :1] * np.cos(angles) + points[:, 1:] * np.sin(angles)
    return float(np.ptp(extents, axis=0).min())


def graspable(part: np.ndarray, config: SyntheticConfig) -> np.ndarray:
    """A one-part object (a box, disc, bar or polygon), which the gripper holds only across its
    narrowest width: one too wide for that in every pose (a disc of seed 3 was 110.6 px, so no scene
    of it had a grasp and the world was not generated) is made small enough for every pose. An object
    some pose can grasp is left as it is, so that every world generated before keeps its bytes."""
    room = config.max_opening - 2 * config.finger_margin
    width = narrowest_width(part)
    if width * POSE_SCALE[0] <= room:
        return part
    return part * (room / POSE_SCALE[1] / width)


def texture(kind: str, colour, second, rng: np.random.Generator, window: tuple[slice, slice]) -> np.ndarray:
    """The object's surface over the image ``window``."""
    rows, cols = ROWS[window], COLS[window]
    shape = rows.shape
    base = np.empty((*shape, 3), dtype=np.float32)
    base[:] = colour
    if kind == "solid":
        return base
    if kind == "stripes":
        direction = rng.uniform(0, np.pi)
        period = rng.uniform(6, 16)
        weight = (np.sin((cols * np.cos(direction) + rows * np.sin(direction)) * 2 * np.pi / period) > 0).astype(
            np.float32
        )
    elif kind == "checker":
        cell = int(rng.integers(6, 14))
        weight = (((rows // cell) + (cols // cell)) % 2).astype(np.float32)
    else:
        weight = (rng.random(shape) < 0.25).astype(np.float32)
    return base + weight[..., None] * (np.asarray(second, dtype=np.float32) - base) * 0.6
