"""Drawing primitives the generator's objects, backgrounds and scenes share.

The same seed should write the same bytes on any x86 CPU: what a CPU's vector width can change (a
float32 sine, a float32 blur or colour conversion, a BLAS kernel) is computed in float64 or exact
arithmetic here and in the modules that draw with these, where a last-bit difference moves a stored
value only at a rounding boundary; ``tests/test_synthetic_bytes.py`` renders scenes with numpy's,
OpenCV's and OpenBLAS's paths held to SSE and compares the files.
"""

from __future__ import annotations

import colorsys

import cv2
import numpy as np

from maskgd.data.synthetic.config import HEIGHT, WIDTH

ROWS, COLS = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)


def fill(parts: list[np.ndarray], shape: tuple[int, int] = (HEIGHT, WIDTH)) -> np.ndarray:
    """The union of polygons as a boolean image (sub-pixel vertices)."""
    mask = np.zeros(shape, dtype=np.uint8)
    for part in parts:
        cv2.fillPoly(mask, [np.round(part * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def hsv_colour(
    rng: np.random.Generator, saturation: tuple[float, float], value: tuple[float, float]
) -> tuple[int, int, int]:
    """A colour of random hue with saturation and value (0-1) drawn from the ranges, as RGB 0-255."""
    hue, sat, val = rng.uniform(0, 1), rng.uniform(*saturation), rng.uniform(*value)
    return tuple(round(255 * c) for c in colorsys.hsv_to_rgb(hue, sat, val))


def smooth_noise(rng: np.random.Generator, cells: int, shape=(HEIGHT, WIDTH)) -> np.ndarray:
    """Low-frequency noise in [0, 1]: random cells resized up."""
    small = rng.random((cells, int(cells * shape[1] / shape[0]) + 1))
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
