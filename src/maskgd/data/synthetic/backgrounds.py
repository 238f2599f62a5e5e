"""The generator's tables, in named families: ``plain`` tables and ``clutter`` (textures, distractor
shapes in a ring around the work area, cast shadows in the scenes)."""

from __future__ import annotations

import numpy as np

from maskgd.data.synthetic.config import BACKGROUND, BACKGROUND_FAMILIES, HEIGHT, WIDTH, SyntheticConfig, stream
from maskgd.data.synthetic.drawing import COLS, ROWS, fill, hsv_colour, place, smooth_noise
from maskgd.data.synthetic.objects import shape_parts


def make_background(config: SyntheticConfig, background_id: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """An empty table of the configured family: the RGB image and, for clutter, the distractors'
    polygons (they also stand in the depth image)."""
    rng = stream(config, BACKGROUND, BACKGROUND_FAMILIES.index(config.background), background_id)
    rows, cols = ROWS, COLS
    if config.background == "plain":
        table = np.array(hsv_colour(rng, (0.0, 0.25), (0.7, 0.95)), dtype=np.float32)
        gradient = 1.0 + 0.08 * ((cols / WIDTH - 0.5) * rng.uniform(-1, 1) + (rows / HEIGHT - 0.5) * rng.uniform(-1, 1))
        image = table * gradient[..., None] * (0.97 + 0.06 * smooth_noise(rng, 6))[..., None]
        return image.clip(0, 255).astype(np.uint8), []
    first = np.array(hsv_colour(rng, (0.2, 0.9), (0.3, 0.9)), dtype=np.float32)
    second = np.array(hsv_colour(rng, (0.2, 0.9), (0.3, 0.9)), dtype=np.float32)
    if rng.random() < 0.5:  # wood-like grain
        grain = 0.5 + 0.5 * np.sin(cols / rng.uniform(5, 15) + 4 * smooth_noise(rng, 4))
    else:  # blotches
        grain = smooth_noise(rng, int(rng.integers(8, 20)))
    image = first + grain[..., None] * (second - first)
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
    image += 4 * rng.standard_normal(image.shape, dtype=np.float32)
    return image.clip(0, 255).astype(np.uint8), distractors
