"""Drawing primitives the generator's objects, backgrounds and scenes share."""

from __future__ import annotations

import cv2
import numpy as np

from maskgd.data.synthetic.config import HEIGHT, WIDTH

ROWS, COLS = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)


def fill(parts: list[np.ndarray], shape: tuple[int, int] = (HEIGHT, WIDTH)) -> np.ndarray:
    """The union of polygons as a boolean image (sub-pixel vertices)."""
    mask = np.zeros(shape, dtype=np.uint8)
    for part in parts:
        cv2.fillPoly(mask, [np.round(part * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def hsv_colour(
    rng: np.random.Generator, saturation: tuple[float, float], value: tuple[float, float]
) -> tuple[int, int, int]:
    hsv = np.array([[[rng.uniform(0, 180), rng.uniform(*saturation) * 255, rng.uniform(*value) * 255]]], dtype=np.uint8)
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def smooth_noise(rng: np.random.Generator, cells: int, shape=(HEIGHT, WIDTH)) -> np.ndarray:
    """Low-frequency noise in [0, 1]: random cells resized up."""
    small = rng.random((cells, int(cells * shape[1] / shape[0]) + 1)).astype(np.float32)
    return cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def place(
    parts: tuple[np.ndarray, ...],
    angle_deg: float,
    centre: np.ndarray,
    scale: float,
    tilt: tuple[float, float] = (0, 0),
) -> list[np.ndarray]:
    """Polygons turned by ``angle_deg``, scaled and moved to ``centre``; ``tilt`` (per pixel) adds a
    perspective foreshortening, as a camera not quite square to the table sees the object."""
    rad = np.deg2rad(angle_deg)
    rotation = np.array([[np.cos(rad), -np.sin(rad)], [np.sin(rad), np.cos(rad)]])
    placed = []
    for part in parts:
        turned = part @ rotation.T * scale
        depth = 1.0 + turned @ np.asarray(tilt, dtype=np.float64)
        placed.append(turned / depth[:, None] + centre)
    return placed
