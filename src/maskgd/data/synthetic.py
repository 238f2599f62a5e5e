"""A synthetic grasp dataset written in the real Cornell layout, so that the real reader is what runs.

Each scene is one object near the centre of a table, seen from above at 640x480. Objects come in
several shapes (boxes, discs, bars, L and T shapes, pans with handles, irregular polygons), colours
and textures; each object appears in several images in different poses, so an object-wise split
means something. Backgrounds come in families: ``plain`` tables and ``clutter`` (textures,
distractor shapes, cast shadows). The object, its pose and its grasps are drawn from random streams
that do not depend on the background family, so the same seed rendered on the other family gives
the same scenes on a new background: the background-shift test set.

Grasps are found on the rendered mask: a candidate closing direction (normal to one of the
object's edges) through a point of the object; the fingers close from just outside the object's
extent within the jaw's band, and the grasp is kept when that opening is within the gripper's
largest opening and the grasp's centre is on the object. Negatives are plausible but wrong: a
positive turned by 90 degrees, where a finger would land on the object, that matches no positive
under the rectangle metric.

Same seed, same bytes: every image draws from its own ``numpy`` generator seeded by
``(seed, stream, index)``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from maskgd.data.cornell import image_folder, write_point_cloud, write_rectangles
from maskgd.data.images import write_depth, write_mask, write_rgb
from maskgd.grasp import Grasp
from maskgd.metrics import match_matrix

HEIGHT, WIDTH = 480, 640
BACKGROUND_FAMILIES = ("plain", "clutter")
SHAPES = ("box", "disc", "bar", "L", "T", "handle", "polygon")

_ROWS, _COLS = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
_TABLE_DEPTH_M = 0.70 + 0.00006 * (_ROWS - HEIGHT / 2) + 0.00002 * (_COLS - WIDTH / 2)

# Random streams: one per purpose, so that changing one never shifts another.
_OBJECT, _SCENE, _BACKGROUND, _LIGHTING, _MULTI_OBJECT = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class SyntheticConfig:
    """What to generate. ``images_per_object`` poses of each object; ``max_opening`` and the jaw
    sizes are the gripper's, in pixels; ``max_grasps`` labels per object at most (20, Jacquard's
    density: with Cornell's 5 to 10, good grasps between two labels along a bar fail the metric)."""

    images: int = 500
    seed: int = 0
    background: str = "plain"
    images_per_object: int = 5
    backgrounds: int = 8
    max_opening: float = 110.0
    jaw_size: tuple[float, float] = (18.0, 32.0)
    finger_margin: float = 6.0
    max_grasps: int = 20
    max_negatives: int = 4
    depth_format: str = "tiff"
    first_image_id: int = 100
    workers: int = 1

    def __post_init__(self) -> None:
        if self.background not in BACKGROUND_FAMILIES:
            raise ValueError(f"background must be one of {BACKGROUND_FAMILIES}, got {self.background!r}")
        if self.depth_format not in ("tiff", "pcd"):
            raise ValueError(f"depth_format must be 'tiff' or 'pcd', got {self.depth_format!r}")
        if self.images < 1 or self.images_per_object < 1:
            raise ValueError("images and images_per_object must be positive")
        if self.first_image_id + self.images > 10_000:
            raise ValueError("Cornell ids have four digits: first_image_id + images must stay below 10000")

    @property
    def objects(self) -> int:
        return -(-self.images // self.images_per_object)


@dataclass(frozen=True)
class ObjectSpec:
    """An object in its own frame: polygons (unioned), colours, texture and height."""

    object_id: int
    shape: str
    parts: tuple[np.ndarray, ...]
    colour: tuple[int, int, int]
    second_colour: tuple[int, int, int]
    texture: str
    height_m: float


def _rng(config: SyntheticConfig, stream: int, *keys: int) -> np.random.Generator:
    return np.random.default_rng([config.seed, stream, *keys])


def _rectangle(length: float, width: float, cx: float = 0.0, cy: float = 0.0) -> np.ndarray:
    return np.array(
        [
            [cx - length / 2, cy - width / 2],
            [cx + length / 2, cy - width / 2],
            [cx + length / 2, cy + width / 2],
            [cx - length / 2, cy + width / 2],
        ]
    )


def _ellipse(rx: float, ry: float, cx: float = 0.0, cy: float = 0.0, points: int = 48) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, points, endpoint=False)
    return np.column_stack([cx + rx * np.cos(t), cy + ry * np.sin(t)])


def _shape_parts(shape: str, rng: np.random.Generator) -> list[np.ndarray]:
    if shape == "box":
        return [_rectangle(rng.uniform(50, 105), rng.uniform(35, 85))]
    if shape == "disc":
        radius = rng.uniform(22, 48)
        return [_ellipse(radius, radius * rng.uniform(0.8, 1.0))]
    if shape == "bar":
        return [_rectangle(rng.uniform(90, 160), rng.uniform(14, 30))]
    if shape == "L":
        width, arm1, arm2 = rng.uniform(18, 34), rng.uniform(60, 110), rng.uniform(55, 100)
        return [_rectangle(arm1, width, arm1 / 2, width / 2), _rectangle(width, arm2, width / 2, arm2 / 2)]
    if shape == "T":
        width, top, stem = rng.uniform(18, 32), rng.uniform(70, 120), rng.uniform(50, 90)
        return [_rectangle(top, width, 0, width / 2), _rectangle(width, stem, 0, width + stem / 2 - 1)]
    if shape == "handle":
        radius, grip, grip_width = rng.uniform(24, 40), rng.uniform(55, 95), rng.uniform(12, 22)
        return [_ellipse(radius, radius), _rectangle(grip, grip_width, radius + grip / 2 - 2, 0)]
    if shape == "polygon":
        count = int(rng.integers(5, 10))
        angles = np.sort(rng.uniform(0, 2 * np.pi, count))
        radii = rng.uniform(25, 55, count)
        return [np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])]
    raise ValueError(f"unknown shape {shape!r}")


def _hsv_colour(
    rng: np.random.Generator, saturation: tuple[float, float], value: tuple[float, float]
) -> tuple[int, int, int]:
    hsv = np.array([[[rng.uniform(0, 180), rng.uniform(*saturation) * 255, rng.uniform(*value) * 255]]], dtype=np.uint8)
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def make_object(config: SyntheticConfig, object_id: int) -> ObjectSpec:
    rng = _rng(config, _OBJECT, object_id)
    shape = SHAPES[object_id % len(SHAPES)] if object_id < len(SHAPES) else str(rng.choice(SHAPES))
    parts = _shape_parts(shape, rng)
    centroid = np.concatenate(parts).mean(axis=0)
    return ObjectSpec(
        object_id=object_id,
        shape=shape,
        parts=tuple(part - centroid for part in parts),
        # Kept away from pure white, which is what the segmenter paints the background.
        colour=_hsv_colour(rng, (0.35, 1.0), (0.3, 0.85)),
        second_colour=_hsv_colour(rng, (0.2, 1.0), (0.2, 0.8)),
        texture=str(rng.choice(["solid", "stripes", "checker", "speckle"])),
        height_m=float(rng.uniform(0.02, 0.08)),
    )


def _place(parts: tuple[np.ndarray, ...], angle_deg: float, centre: np.ndarray, scale: float) -> list[np.ndarray]:
    rad = np.deg2rad(angle_deg)
    rotation = np.array([[np.cos(rad), -np.sin(rad)], [np.sin(rad), np.cos(rad)]])
    return [part @ rotation.T * scale + centre for part in parts]


def _fill(parts: list[np.ndarray], shape: tuple[int, int] = (HEIGHT, WIDTH)) -> np.ndarray:
    mask = np.zeros(shape, dtype=np.uint8)
    for part in parts:
        cv2.fillPoly(mask, [np.round(part * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def _texture(kind: str, colour, second, rng: np.random.Generator, window: tuple[slice, slice]) -> np.ndarray:
    """The object's surface over the image ``window``."""
    rows, cols = _ROWS[window], _COLS[window]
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


def _smooth_noise(rng: np.random.Generator, cells: int, shape=(HEIGHT, WIDTH)) -> np.ndarray:
    """Low-frequency noise in [0, 1]: random cells resized up."""
    small = rng.random((cells, int(cells * shape[1] / shape[0]) + 1)).astype(np.float32)
    return cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def make_background(config: SyntheticConfig, background_id: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """An empty table of the configured family: the RGB image and, for clutter, the distractors'
    polygons (they also stand in the depth image)."""
    rng = _rng(config, _BACKGROUND, BACKGROUND_FAMILIES.index(config.background), background_id)
    rows, cols = _ROWS, _COLS
    if config.background == "plain":
        table = np.array(_hsv_colour(rng, (0.0, 0.25), (0.7, 0.95)), dtype=np.float32)
        gradient = 1.0 + 0.08 * ((cols / WIDTH - 0.5) * rng.uniform(-1, 1) + (rows / HEIGHT - 0.5) * rng.uniform(-1, 1))
        image = table * gradient[..., None] * (0.97 + 0.06 * _smooth_noise(rng, 6))[..., None]
        return image.clip(0, 255).astype(np.uint8), []
    first = np.array(_hsv_colour(rng, (0.2, 0.9), (0.3, 0.9)), dtype=np.float32)
    second = np.array(_hsv_colour(rng, (0.2, 0.9), (0.3, 0.9)), dtype=np.float32)
    if rng.random() < 0.5:  # wood-like grain
        grain = 0.5 + 0.5 * np.sin(cols / rng.uniform(5, 15) + 4 * _smooth_noise(rng, 4))
    else:  # blotches
        grain = _smooth_noise(rng, int(rng.integers(8, 20)))
    image = first + grain[..., None] * (second - first)
    distractors = []
    for _ in range(int(rng.integers(4, 9))):
        # In a ring around the centre, clear of where the object stands but in view of a centre crop.
        angle, radius = rng.uniform(0, 2 * np.pi), rng.uniform(185, 260)
        x = np.clip(WIDTH / 2 + radius * np.cos(angle), 10, WIDTH - 10)
        y = np.clip(HEIGHT / 2 + radius * np.sin(angle), 10, HEIGHT - 10)
        shape_parts = _shape_parts(str(rng.choice(["box", "disc", "polygon"])), rng)
        placed = _place(tuple(shape_parts), rng.uniform(0, 360), np.array([x, y]), rng.uniform(0.4, 0.8))
        mask = _fill(placed)
        image[mask] = _hsv_colour(rng, (0.3, 1.0), (0.2, 0.9))
        distractors.extend(placed)
    image += 4 * rng.standard_normal(image.shape, dtype=np.float32)
    return image.clip(0, 255).astype(np.uint8), distractors


def _extent_along(boundary: np.ndarray, centre: np.ndarray, theta: float, jaw: float) -> tuple[float, float] | None:
    """Extent ``(lo, hi)`` along the closing direction of the object's boundary points within the
    jaw's band through ``centre``; ``None`` when the band misses the object."""
    rad = np.deg2rad(theta)
    opening = np.array([np.cos(rad), -np.sin(rad)])
    across = np.array([np.sin(rad), np.cos(rad)])
    offsets = boundary - centre
    in_band = np.abs(offsets @ across) <= jaw / 2
    if not in_band.any():
        return None
    along = offsets[in_band] @ opening
    return float(along.min()), float(along.max())


def find_grasps(
    parts: list[np.ndarray], config: SyntheticConfig, rng: np.random.Generator
) -> tuple[list[Grasp], list[Grasp]]:
    """Positive grasps across parts of the object narrower than the gripper, and negatives.

    Each try picks a part first, then one of its edge normals and a point inside it, so that every
    part gets its share of the labels: drawn over the whole object, a big round head would take
    them all and leave a handle that is just as graspable unlabelled.
    """
    mask = _fill(parts)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    boundary = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float64)
    part_points = [np.argwhere(_fill([part]) & mask)[:, ::-1].astype(np.float64) for part in parts]
    part_normals = [_edge_normals(part, rng) for part in parts]
    usable = [i for i, points in enumerate(part_points) if len(points)]
    positives: list[Grasp] = []
    negatives: list[Grasp] = []
    for _ in range(6 * config.max_grasps):
        if len(positives) >= config.max_grasps:
            break
        part = usable[int(rng.integers(len(usable)))]
        theta = float(rng.choice(part_normals[part])) + rng.normal(0, 2)
        jaw = rng.uniform(*config.jaw_size)
        start = part_points[part][rng.integers(len(part_points[part]))]
        extent = _extent_along(boundary, start, theta, jaw)
        if extent is None:
            continue
        lo, hi = extent
        opening = hi - lo + 2 * config.finger_margin
        if opening > config.max_opening:
            continue
        rad = np.deg2rad(theta)
        centre = start + np.array([np.cos(rad), -np.sin(rad)]) * (lo + hi) / 2
        x, y = centre
        if not (0 <= x < WIDTH and 0 <= y < HEIGHT and mask[int(y), int(x)]):
            continue
        grasp = Grasp(x, y, theta, opening, jaw)
        if not (0 <= grasp.corners()).all() or not (grasp.corners() < [WIDTH, HEIGHT]).all():
            continue
        if any(np.hypot(x - g.x, y - g.y) < 12 and abs(((theta - g.theta + 90) % 180) - 90) < 20 for g in positives):
            continue
        positives.append(grasp)
        turned = _extent_along(boundary, centre, theta + 90, jaw)
        # Turned a quarter, the grasp is wrong where a finger would come down on the object.
        if turned is not None and (turned[0] < -opening / 2 or turned[1] > opening / 2):
            negatives.append(Grasp(x, y, theta + 90, opening, jaw))
    if negatives:
        # A turned grasp can coincide with another positive (a square box is grasped both ways).
        wrong = ~match_matrix(negatives, positives).any(axis=1)
        negatives = [n for n, keep in zip(negatives, wrong, strict=True) if keep][: config.max_negatives]
    return positives, negatives


def _edge_normals(part: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Closing directions normal to a part's edges, in degrees (any direction for a round part)."""
    if len(part) > 12:
        # Round: every direction is a normal. Label them 15 degrees apart: a good grasp must match one
        # label in angle (within 30 degrees) and in overlap (Jaccard 0.25) at once, and with labels at
        # random offsets 30 degrees apart, grasps through the centre often matched neither.
        return rng.uniform(0, 15) + np.arange(-90, 90, 15)
    # Edge direction (dx, dy) has the normal (dy, -dx); the angle is counter-clockwise on screen.
    edges = np.roll(part, -1, axis=0) - part
    return np.degrees(np.arctan2(edges[:, 0], edges[:, 1]))


@dataclass(frozen=True)
class Scene:
    image_id: int
    object_id: int
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    background_id: int
    grasps: list[Grasp]
    negatives: list[Grasp]


def render_scene(config: SyntheticConfig, index: int, backgrounds: list[tuple[np.ndarray, list[np.ndarray]]]) -> Scene:
    """Scene ``index``: its object, pose and grasps come from streams independent of the family."""
    rng = _rng(config, _SCENE, index)
    obj = make_object(config, index % config.objects)
    for _attempt in range(20):
        centre = np.array([WIDTH / 2, HEIGHT / 2]) + rng.uniform([-60, -45], [60, 45])
        parts = _place(obj.parts, rng.uniform(0, 360), centre, rng.uniform(0.9, 1.1))
        grasps, negatives = find_grasps(parts, config, rng)
        if len(grasps) >= 2:
            break
    else:
        raise RuntimeError(f"scene {index}: no pose of object {obj.object_id} ({obj.shape}) gave two grasps")
    background_id = int(rng.integers(config.backgrounds))
    rgb, depth, instances = _paint(config, index, [(obj, parts)], backgrounds[background_id], rng)
    return Scene(
        image_id=config.first_image_id + index,
        object_id=obj.object_id,
        rgb=rgb,
        depth=depth,
        mask=instances > 0,
        background_id=background_id,
        grasps=grasps,
        negatives=negatives,
    )


def _paint(
    config: SyntheticConfig,
    index: int,
    placed: list[tuple[ObjectSpec, list[np.ndarray]]],
    background: tuple[np.ndarray, list[np.ndarray]],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB, depth and instance labels (1, 2, ... in ``placed`` order) of objects on a table; the
    family-specific lighting draws from its own stream, so the scene's stream stays the same."""
    instances = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    surfaces = []
    for number, (obj, parts) in enumerate(placed, 1):
        mask = _fill(parts) & (instances == 0)
        instances[mask] = number
        ys, xs = np.nonzero(mask)
        window = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
        surface = _texture(obj.texture, obj.colour, obj.second_colour, rng, window)
        surface *= (0.9 + 0.2 * _smooth_noise(rng, 3))[window][..., None]
        surfaces.append((window, mask, surface))

    lighting = _rng(config, _LIGHTING, BACKGROUND_FAMILIES.index(config.background), index)
    table, distractors = background
    scene = table.astype(np.float32)
    if config.background == "clutter":
        shift = lighting.uniform([6, 4], [16, 12])
        shadow = _fill([part + shift for _, parts in placed for part in parts])
        shadow = cv2.GaussianBlur(shadow.astype(np.float32), (0, 0), 4)
        scene *= 1 - lighting.uniform(0.25, 0.45) * shadow[..., None]
    for window, mask, surface in surfaces:
        scene[window][mask[window]] = surface[mask[window]]
    scene = scene * lighting.uniform(0.9, 1.08) + 3 * lighting.standard_normal(scene.shape, dtype=np.float32)
    rgb = cv2.GaussianBlur(scene.clip(0, 255).astype(np.uint8), (3, 3), 0.6)

    depth = _TABLE_DEPTH_M.copy()
    for part in distractors:
        depth[_fill([part])] -= 0.01
    for number, (obj, _) in enumerate(placed, 1):
        depth[instances == number] -= obj.height_m
    depth += 0.0008 * rng.standard_normal(depth.shape, dtype=np.float32)
    depth = (np.round(depth * 1000) / 1000).astype(np.float32)  # a sensor's millimetre steps
    return rgb, depth, instances


# Where multi-object scenes put their objects: inside the default 320-pixel centre crop, with a margin.
MULTI_OBJECT_REGION = (170, 90, 470, 390)  # x0, y0, x1, y1


@dataclass(frozen=True)
class PlacedObject:
    """An object of a multi-object scene: its id, its label in the instance image, its grasps."""

    object_id: int
    instance: int
    grasps: list[Grasp]


@dataclass(frozen=True)
class MultiObjectScene:
    image_id: int
    rgb: np.ndarray
    depth: np.ndarray
    instances: np.ndarray
    background_id: int
    objects: list[PlacedObject]


def render_multi_object_scene(
    config: SyntheticConfig,
    index: int,
    object_ids: Sequence[int],
    backgrounds: list[tuple[np.ndarray, list[np.ndarray]]],
) -> MultiObjectScene:
    """Scene ``index`` with the objects ``object_ids`` side by side (touching allowed, overlapping
    not) in :data:`MULTI_OBJECT_REGION`. An object's grasps are its own grasps that keep clear of
    the other objects (a finger landing on a neighbour is no grasp); an object with no room left, or
    no such grasp, is left out."""
    rng = _rng(config, _MULTI_OBJECT, index)
    x0, y0, x1, y1 = MULTI_OBJECT_REGION
    region = np.zeros((HEIGHT, WIDTH), dtype=bool)
    region[y0:y1, x0:x1] = True
    occupied = np.zeros((HEIGHT, WIDTH), dtype=bool)
    placed = []
    for object_id in object_ids:
        obj = make_object(config, object_id)
        for _attempt in range(40):
            parts = _place(obj.parts, rng.uniform(0, 360), rng.uniform([x0, y0], [x1, y1]), rng.uniform(0.9, 1.1))
            mask = _fill(parts)
            if not (mask & ~region).any() and not (mask & occupied).any():
                occupied |= mask
                placed.append((obj, parts, mask))
                break
    kept = []
    for obj, parts, mask in placed:
        others = occupied & ~mask
        grasps = [g for g in find_grasps(parts, config, rng)[0] if not (_fill([g.corners()]) & others).any()]
        if grasps:
            kept.append((obj, parts, grasps))
    background_id = int(rng.integers(config.backgrounds))
    rgb, depth, instances = _paint(config, index, [(o, p) for o, p, _ in kept], backgrounds[background_id], rng)
    objects = [PlacedObject(o.object_id, number, g) for number, (o, _, g) in enumerate(kept, 1)]
    return MultiObjectScene(config.first_image_id + index, rgb, depth, instances, background_id, objects)


def generate_multi_object(
    out_dir: Path,
    config: SyntheticConfig,
    scenes: int,
    object_ids: Sequence[int],
    objects_per_scene: tuple[int, int] = (2, 5),
) -> dict:
    """Write ``scenes`` multi-object scenes of objects drawn from ``object_ids`` in the Cornell
    layout (``cpos`` holds every object's grasps, ``mask`` their union), plus per scene
    ``pcdXXXXinstances.png`` (object ``k`` has grey value ``k``) and ``pcdXXXXobjects.json`` (each
    object's id, instance and grasps): a test set for choosing the target among several objects."""
    out_dir = Path(out_dir)
    _require_empty(out_dir)
    low, high = objects_per_scene
    if not 1 <= low <= high or high > len(object_ids):
        raise ValueError(f"objects_per_scene {objects_per_scene}: needs 1 <= low <= high <= {len(object_ids)} objects")
    backgrounds = [make_background(config, b) for b in range(config.backgrounds)]
    for background_id, (table, _) in enumerate(backgrounds):
        write_rgb(out_dir / _background_name(background_id), table)
    mapping, targets = [], 0
    for index in range(scenes):
        pick = _rng(config, _MULTI_OBJECT, index, 1)
        chosen = pick.choice(np.asarray(object_ids), int(pick.integers(low, high + 1)), replace=False)
        scene = render_multi_object_scene(config, index, [int(i) for i in chosen], backgrounds)
        grasps = [g for o in scene.objects for g in o.grasps]
        folder, stem = _write_frame(
            out_dir, config, scene.image_id, scene.rgb, scene.depth, scene.instances > 0, grasps, []
        )
        cv2.imwrite(str(folder / f"{stem}instances.png"), scene.instances)
        (folder / f"{stem}objects.json").write_text(
            json.dumps([{**asdict(o), "grasps": [list(g.as_tuple()) for g in o.grasps]} for o in scene.objects])
        )
        mapping.append(f"{stem}r.png {_background_name(scene.background_id)}\n")
        targets += len(scene.objects)
    (out_dir / "backgroundMapping.txt").write_text("".join(mapping))
    return {"scenes": scenes, "objects": targets}


def read_scene_objects(rgb_path: Path) -> tuple[np.ndarray, list[PlacedObject]]:
    """The instance image and objects of a multi-object scene, from beside its ``pcdXXXXr.png``."""
    rgb_path = Path(rgb_path)
    stem = rgb_path.name.removesuffix("r.png")
    instances = cv2.imread(str(rgb_path.with_name(f"{stem}instances.png")), cv2.IMREAD_UNCHANGED)
    if instances is None:
        raise FileNotFoundError(f"{rgb_path.with_name(stem + 'instances.png')}: no instance image for this scene")
    rows = json.loads(rgb_path.with_name(f"{stem}objects.json").read_text())
    objects = [
        PlacedObject(row["object_id"], row["instance"], [Grasp(*grasp) for grasp in row["grasps"]]) for row in rows
    ]
    return instances, objects


def _write_frame(
    out_dir: Path,
    config: SyntheticConfig,
    image_id: int,
    rgb: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    grasps: list[Grasp],
    negatives: list[Grasp],
) -> tuple[Path, str]:
    """One frame's Cornell files; returns its folder and file stem (``pcdXXXX``)."""
    folder = out_dir / image_folder(image_id)
    stem = f"pcd{image_id:04d}"
    write_rgb(folder / f"{stem}r.png", rgb)
    write_mask(folder / f"{stem}mask.png", mask)
    write_rectangles(folder / f"{stem}cpos.txt", grasps)
    write_rectangles(folder / f"{stem}cneg.txt", negatives)
    if config.depth_format == "tiff":
        write_depth(folder / f"{stem}d.tiff", depth)
    else:
        write_point_cloud(folder / f"{stem}.txt", depth)
    return folder, stem


def _require_empty(out_dir: Path) -> None:
    if out_dir.exists() and any(out_dir.iterdir()):
        raise FileExistsError(f"{out_dir}: not empty; generate into a new folder")


def _background_name(background_id: int) -> str:
    return f"pcdb_{background_id + 1:04d}.png"


def _generate_chunk(out_dir: Path, config: SyntheticConfig, indices: list[int]) -> list[tuple[int, int, int, int, int]]:
    backgrounds = [make_background(config, b) for b in range(config.backgrounds)]
    rows = []
    for index in indices:
        scene = render_scene(config, index, backgrounds)
        _write_frame(out_dir, config, scene.image_id, scene.rgb, scene.depth, scene.mask, scene.grasps, scene.negatives)
        rows.append((scene.image_id, scene.object_id, scene.background_id, len(scene.grasps), len(scene.negatives)))
    return rows


def generate(out_dir: Path, config: SyntheticConfig, indices: Sequence[int] | None = None) -> dict:
    """Write the dataset under ``out_dir`` (which must not hold an earlier one) and return counts.

    ``indices`` renders only those scenes (scene ``i`` is image id ``first_image_id + i``): with the
    other background family, that is how the background-shift test set is made.
    """
    out_dir = Path(out_dir)
    _require_empty(out_dir)
    scenes = sorted(indices) if indices is not None else list(range(config.images))
    if any(not 0 <= i < config.images for i in scenes):
        raise ValueError(f"scene indices must lie in 0..{config.images - 1}")
    out_dir.mkdir(parents=True, exist_ok=True)
    for background_id in range(config.backgrounds):
        write_rgb(out_dir / _background_name(background_id), make_background(config, background_id)[0])

    workers = max(1, min(config.workers, len(scenes)))
    chunks = [scenes[start::workers] for start in range(workers)]
    if workers == 1:
        results = [_generate_chunk(out_dir, config, chunk) for chunk in chunks]
    else:
        with ProcessPoolExecutor(workers) as pool:
            results = list(pool.map(_generate_chunk, [out_dir] * len(chunks), [config] * len(chunks), chunks))
    rows = sorted(row for chunk in results for row in chunk)

    (out_dir / "backgroundMapping.txt").write_text(
        "".join(
            f"pcd{image_id:04d}r.png {_background_name(background_id)}\n" for image_id, _, background_id, _, _ in rows
        )
    )
    shapes = {object_id: make_object(config, object_id).shape for object_id in {row[1] for row in rows}}
    (out_dir / "z.txt").write_text(
        "".join(f"{image_id:04d} {object_id} synthetic_{shapes[object_id]}\n" for image_id, object_id, _, _, _ in rows)
    )
    summary = {
        "images": len(rows),
        "objects": len({row[1] for row in rows}),
        "positive_rectangles": sum(row[3] for row in rows),
        "negative_rectangles": sum(row[4] for row in rows),
        "config": {key: value for key, value in asdict(config).items() if key != "workers"},
    }
    (out_dir / "synthetic.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
