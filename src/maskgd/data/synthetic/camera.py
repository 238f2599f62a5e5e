"""What light and the camera add to every frame: cast shadows, uneven light, colour casts, exposure,
sensor noise and blur. Drawn per frame from its own stream, whatever the table family, so the same
scene on another family is lit and seen the same way."""

from __future__ import annotations

import cv2
import numpy as np

from maskgd.data.synthetic.config import HEIGHT, WIDTH
from maskgd.data.synthetic.drawing import COLS, ROWS, smooth_noise


def cast_shadow(scene: np.ndarray, objects: np.ndarray, rng: np.random.Generator) -> None:
    """Darken ``scene`` (float32 RGB, in place) where the objects' shadow falls: the objects' mask
    moved away from a light above and to one side, softened."""
    if rng.random() < 0.5:
        return
    angle, length = rng.uniform(0, 2 * np.pi), rng.uniform(3, 16)
    shift = np.float32([[1, 0, length * np.cos(angle)], [0, 1, length * np.sin(angle)]])
    shadow = cv2.warpAffine(objects.astype(np.float32), shift, (WIDTH, HEIGHT))
    shadow = cv2.GaussianBlur(shadow, (0, 0), rng.uniform(2, 6)) * ~objects
    scene *= 1 - rng.uniform(0.15, 0.35) * shadow[..., None]


def expose(scene: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The camera's image of ``scene`` (float32 RGB): uneven light (a ramp and a soft spot), a
    colour cast, exposure, sensor noise and lens blur, as uint8."""
    direction = rng.uniform(0, 2 * np.pi)
    ramp = ((COLS - WIDTH / 2) * np.cos(direction) + (ROWS - HEIGHT / 2) * np.sin(direction)) / WIDTH
    light = 1 + rng.uniform(0, 0.3) * ramp + rng.uniform(0, 0.15) * (smooth_noise(rng, 3) - 0.5)
    cast = rng.uniform(0.9, 1.1, 3).astype(np.float32)
    image = scene * light[..., None] * cast * rng.uniform(0.85, 1.1)
    image += rng.uniform(1, 4) * rng.standard_normal(image.shape, dtype=np.float32)
    image = image.clip(0, 255).astype(np.uint8)
    return cv2.GaussianBlur(image, (0, 0), rng.uniform(0.3, 0.8))
