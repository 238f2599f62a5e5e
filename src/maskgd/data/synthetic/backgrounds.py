"""The generator's tables, in named families, and the things in view that are not the object.

A family is a seeded generator of empty tables (:data:`FAMILIES`): ``plain`` boards, procedural
``wood``, ``fabric`` and ``tiles``, ``clutter`` (textures with distractor shapes in a ring around
the work area), and photographs from scikit-image's wheel, read with no download: ``photo``
(scenes and objects, cropped, rescaled, turned and recoloured) and ``stone`` (brick, grass and
gravel, tinted). A training set names the families it is drawn from; a test may hold one out.

:func:`place_distractors` adds what real frames have beside the object: the board's edge with the
floor beyond it, a board standing at the back (Cornell's wall), the corner of a box, a cable. They
keep clear of the object and its grasps, and the depth image has them too, so the labeller's cue is
what a real sensor would give.
"""

from __future__ import annotations

from functools import cache
from importlib.resources import files

import cv2
import numpy as np
from skimage.color import hsv2rgb, rgb2hsv

from maskgd.data.synthetic.config import BACKGROUND, BACKGROUND_FAMILIES, HEIGHT, WIDTH, SyntheticConfig, stream
from maskgd.data.synthetic.drawing import COLS, ROWS, fill, hsv_colour, place, smooth_noise
from maskgd.data.synthetic.objects import shape_parts

Table = tuple[np.ndarray, list[np.ndarray]]  # RGB (float32) and the polygons of raised distractors

# scikit-image's photographs (skimage/data/): colour scenes for ``photo``, grey textures for ``stone``.
_PHOTOS = (
    "coffee.png",
    "chelsea.png",
    "astronaut.png",
    "rocket.jpg",
    "hubble_deep_field.jpg",
    "ihc.png",
    "retina.jpg",
    "motorcycle_left.png",
)
_STONES = ("brick.png", "grass.png", "gravel.png")


@cache
def read_photo(name: str) -> np.ndarray:
    """One of scikit-image's bundled photographs as RGB uint8 (the package must be installed)."""
    path = files("skimage") / "data" / name
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"{path}: scikit-image's photograph is missing; reinstall scikit-image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _photo_patch(rng: np.random.Generator, name: str) -> np.ndarray:
    """A frame-sized piece of a photograph: rescaled, turned by a multiple of 90 degrees, and
    mirror-tiled where the photograph is smaller than the frame (mirrored, the tiles meet without
    a seam)."""
    photo = read_photo(name)
    scale = rng.uniform(0.4, 1.5)
    photo = cv2.resize(photo, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    photo = np.rot90(photo, int(rng.integers(4)))
    block = np.concatenate([photo, photo[::-1]], axis=0)
    block = np.concatenate([block, block[:, ::-1]], axis=1)
    tiled = np.tile(block, (-(-HEIGHT // block.shape[0]) + 1, -(-WIDTH // block.shape[1]) + 1, 1))
    top = int(rng.integers(0, tiled.shape[0] - HEIGHT + 1))
    left = int(rng.integers(0, tiled.shape[1] - WIDTH + 1))
    return tiled[top : top + HEIGHT, left : left + WIDTH].astype(np.float32)


def _plain(rng: np.random.Generator) -> Table:
    table = np.array(hsv_colour(rng, (0.0, 0.25), (0.7, 0.95)), dtype=np.float32)
    image = table * (0.97 + 0.06 * smooth_noise(rng, 6))[..., None] * np.ones((HEIGHT, WIDTH, 1), np.float32)
    return image, []


def _two_tone(rng: np.random.Generator, weight: np.ndarray, saturation=(0.1, 0.8), value=(0.2, 0.9)) -> np.ndarray:
    first = np.array(hsv_colour(rng, saturation, value), dtype=np.float32)
    second = np.array(hsv_colour(rng, saturation, value), dtype=np.float32)
    return first + weight[..., None].astype(np.float32) * (second - first)


def _along(rng: np.random.Generator) -> np.ndarray:
    """Pixel coordinates along a random direction."""
    direction = rng.uniform(0, np.pi)
    return COLS * np.cos(direction) + ROWS * np.sin(direction)


def _wood(rng: np.random.Generator) -> Table:
    warp = rng.uniform(2, 8) * smooth_noise(rng, int(rng.integers(3, 8)))
    grain = 0.5 + 0.5 * np.sin(_along(rng) / rng.uniform(3, 14) + warp)
    fibres = smooth_noise(rng, 60) * 0.3
    return _two_tone(rng, (grain * 0.8 + fibres).clip(0, 1), (0.3, 0.8), (0.25, 0.85)), []


def _fabric(rng: np.random.Generator) -> Table:
    octaves = sum(smooth_noise(rng, cells) * weight for cells, weight in ((6, 0.5), (24, 0.3), (90, 0.2)))
    period = rng.uniform(2.5, 6)
    weave = 0.5 + 0.25 * (np.sin(COLS * 2 * np.pi / period) + np.sin(ROWS * 2 * np.pi / period))
    return _two_tone(rng, (0.7 * octaves + 0.3 * weave).clip(0, 1)), []


def _tiles(rng: np.random.Generator) -> Table:
    angle = rng.uniform(0, np.pi / 2)
    u = COLS * np.cos(angle) + ROWS * np.sin(angle)
    v = -COLS * np.sin(angle) + ROWS * np.cos(angle)
    size = rng.uniform(25, 90, 2)
    cell_u, cell_v = np.floor(u / size[0]), np.floor(v / size[1])
    # Each tile its own shade; grout lines between them.
    shade = np.sin(cell_u * 12.9898 + cell_v * 78.233 + rng.uniform(0, 100)) * 43758.5453 % 1.0
    image = _two_tone(rng, 0.35 * shade, (0.0, 0.7), (0.3, 0.95))
    grout = rng.uniform(1, 4)
    lines = (u % size[0] < grout) | (v % size[1] < grout)
    image[lines] = hsv_colour(rng, (0.0, 0.4), (0.1, 0.9))
    return image, []


def _clutter(rng: np.random.Generator) -> Table:
    if rng.random() < 0.5:  # wood-like grain
        grain = 0.5 + 0.5 * np.sin(COLS / rng.uniform(5, 15) + 4 * smooth_noise(rng, 4))
    else:  # blotches
        grain = smooth_noise(rng, int(rng.integers(8, 20)))
    image = _two_tone(rng, grain, (0.2, 0.9), (0.3, 0.9))
    distractors = []
    for _ in range(int(rng.integers(4, 9))):
        # In a ring around the centre, clear of where the object stands but in view of a centre crop.
        angle, radius = rng.uniform(0, 2 * np.pi), rng.uniform(185, 260)
        x = np.clip(WIDTH / 2 + radius * np.cos(angle), 10, WIDTH - 10)
        y = np.clip(HEIGHT / 2 + radius * np.sin(angle), 10, HEIGHT - 10)
        parts = shape_parts(str(rng.choice(["box", "disc", "polygon"])), rng)
        placed = place(tuple(parts), rng.uniform(0, 360), np.array([x, y]), rng.uniform(0.4, 0.8))
        image[fill(placed)] = hsv_colour(rng, (0.3, 1.0), (0.2, 0.9))
        distractors.extend(placed)
    return image, distractors


def _photo(rng: np.random.Generator) -> Table:
    patch = _photo_patch(rng, _PHOTOS[int(rng.integers(len(_PHOTOS)))])
    hsv = rgb2hsv(patch / 255.0)  # scikit-image's float64 conversions: OpenCV's uint8 ones round by CPU
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(0, 1)) % 1
    hsv[..., 1] = (hsv[..., 1] * rng.uniform(0.3, 1.1)).clip(0, 1)
    recoloured = hsv2rgb(hsv) * 255
    # Lower contrast, towards a mid-grey: a table is rarely as busy as a photograph.
    return recoloured * rng.uniform(0.5, 1.0) + 128 * rng.uniform(0, 0.5), []


def _stone(rng: np.random.Generator) -> Table:
    grey = _photo_patch(rng, _STONES[int(rng.integers(len(_STONES)))])[..., 0] / 255.0
    contrast = rng.uniform(0.4, 1.0)
    return _two_tone(rng, 0.5 + (grey - grey.mean()) * contrast, (0.0, 0.5), (0.15, 0.95)), []


FAMILIES = {
    "plain": _plain,
    "wood": _wood,
    "fabric": _fabric,
    "tiles": _tiles,
    "clutter": _clutter,
    "photo": _photo,
    "stone": _stone,
}


def make_table(config: SyntheticConfig, family: str, table: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Empty table ``table`` of ``family``: the RGB image (uint8) and the polygons of the raised
    distractors it has (``clutter``'s; they also stand in the depth image). The same for every
    training set that draws from the family."""
    rng = stream(config, BACKGROUND, BACKGROUND_FAMILIES.index(family), table)
    image, distractors = FAMILIES[family](rng)
    return image.clip(0, 255).astype(np.uint8), distractors


def make_tables(config: SyntheticConfig) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    """Every table of ``config.tables``, in its order."""
    return [make_table(config, family, table) for family, table in config.tables]


# What a distractor does to the depth: the floor beyond the board's edge lies deeper, a box and a
# cable stand on the table, a wall rises (seen from above at a slant) by up to this per pixel.
FLOOR_DROP_M, BOX_HEIGHT_M, CABLE_HEIGHT_M, WALL_RISE_M_PER_PX = -0.15, 0.06, 0.008, 0.004


def place_distractors(
    rgb: np.ndarray, keep_clear: np.ndarray, rng: np.random.Generator, view: tuple[float, float, float, float]
) -> list[tuple[np.ndarray, float | np.ndarray]]:
    """Paint into ``rgb`` (float32, in place) what may lie in view beside the object -- the board's
    edge with the floor beyond, a wall at the back, a box's corner, a cable -- each with some chance
    and only where it misses ``keep_clear`` (the objects and their grasps). Returns each one's mask
    and its height above the table in metres (a map of the frame's shape where it varies), for the
    depth image."""
    x0, y0, x1, y1 = view
    placed = []
    if rng.random() < 0.2:  # the board's edge: a straight line through the view, the floor beyond it
        beyond, _ = _beyond_a_line(keep_clear, rng)
        visible = beyond[int(y0) : int(y1), int(x0) : int(x1)].mean()
        if 0.02 < visible < 0.4:
            floor = np.array(hsv_colour(rng, (0.0, 0.6), (0.1, 0.6)), dtype=np.float32)
            rgb[beyond] = floor * (0.85 + 0.3 * smooth_noise(rng, 30))[beyond][..., None]
            placed.append((beyond, FLOOR_DROP_M))
    if rng.random() < 0.2:  # a board standing at the back, of the table's own material, lit apart
        beyond, past = _beyond_a_line(keep_clear, rng)
        visible = beyond[int(y0) : int(y1), int(x0) : int(x1)].mean()
        if 0.02 < visible < 0.3:
            rgb[beyond] = (rgb[beyond] * rng.uniform(0.85, 1.15)).clip(0, 255)
            placed.append((beyond, rng.uniform(0.25, 1.0) * WALL_RISE_M_PER_PX * past))
    if rng.random() < 0.15:  # a box's corner, coming into view from outside it
        corner = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        side = rng.uniform(80, 200)
        box = place(
            (np.array([[0, 0], [side, 0], [side, side], [0, side]], dtype=np.float64),),
            rng.uniform(0, 360),
            corner,
            1.0,
        )
        mask = fill(box)
        if not (mask & keep_clear).any():
            rgb[mask] = np.array(hsv_colour(rng, (0.1, 0.7), (0.3, 0.9)), dtype=np.float32)
            placed.append((mask, BOX_HEIGHT_M))
    if rng.random() < 0.15:  # a cable: a smooth curve across part of the view
        start = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        heading, points = rng.uniform(0, 2 * np.pi), [start]
        for _ in range(30):
            heading += rng.normal(0, 0.25)
            points.append(points[-1] + 8 * np.array([np.cos(heading), np.sin(heading)]))
        mask = np.zeros(keep_clear.shape, np.uint8)
        cv2.polylines(
            mask, [np.round(np.array(points)).astype(np.int32)], False, 1, int(rng.integers(3, 8)), cv2.LINE_AA
        )
        mask = mask.astype(bool)
        if not (mask & keep_clear).any():
            rgb[mask] = np.array(hsv_colour(rng, (0.0, 0.9), (0.05, 0.9)), dtype=np.float32)
            placed.append((mask, CABLE_HEIGHT_M))
    return placed


def _beyond_a_line(keep_clear: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The side of a random straight line that ``keep_clear`` lies off, a few pixels clear of it, and
    each pixel's distance past the line (float32, 0 on the near side)."""
    angle = rng.uniform(0, 2 * np.pi)
    normal = np.array([np.cos(angle), np.sin(angle)])
    ys, xs = np.nonzero(keep_clear)
    reach = float(np.max(xs * normal[0] + ys * normal[1])) + rng.uniform(6, 30)
    past = COLS * normal[0] + ROWS * normal[1] - reach
    return past > 0, np.maximum(past, 0).astype(np.float32)
