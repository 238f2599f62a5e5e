"""What light and the camera add to every frame: cast shadows, uneven light, colour casts, exposure,
sensor noise and blur; and what the depth sensor makes of the scene's heights (:func:`sense_depth`).
Drawn per frame from its own stream, whatever the table family, so the same scene on another family
is lit and seen the same way."""

from __future__ import annotations

import cv2
import numpy as np

from maskgd.data.cornell import inpaint_holes, viewing_rays
from maskgd.data.synthetic.config import HEIGHT, WIDTH
from maskgd.data.synthetic.drawing import COLS, ROWS, smooth_noise


def cast_shadow(scene: np.ndarray, objects: np.ndarray, rng: np.random.Generator) -> None:
    """Darken ``scene`` (float32 RGB, in place) where the objects' shadow falls: the objects' mask
    moved away from a light above and to one side, softened."""
    if rng.random() < 0.5:
        return
    angle, length = rng.uniform(0, 2 * np.pi), rng.uniform(3, 16)
    shift = np.array([[1, 0, length * np.cos(angle)], [0, 1, length * np.sin(angle)]])
    shadow = cv2.warpAffine(objects.astype(np.float64), shift, (WIDTH, HEIGHT))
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


# Unit rays of the frame's pixels through a pinhole of the Kinect's focal length, (H, W, 3).
_RAYS = viewing_rays((HEIGHT, WIDTH))


def sense_depth(heights: np.ndarray, rng: np.random.Generator, dark: np.ndarray | None = None) -> np.ndarray:
    """The depth image (float32, metres) a Kinect-like sensor gives of a table whose every pixel
    stands ``heights`` above it (the floor below: negative), as Cornell's frames have it.

    The camera looks at the table from 0.6-0.9 m along its normal, tilted up to 35 degrees towards
    any side (more, and the frame's far corner grazes the table: a surface no cubic follows), so the
    table is no plane in the image; the image holds each point's range (its distance
    from the camera, what GG-CNN's converter writes into Cornell's ``d.tiff``) or, half the time, its
    depth along the optical axis. The sensor matches its pattern over a window of 5-15 px, so a part
    narrower than that (a pen, a spectacles' rim, a marker) keeps little of its height, as on Cornell's
    frames: the segmenter must find such objects by their colours. The sensor's noise and its steps
    grow with the square of the distance, as a structured-light sensor's do, over a slow error of a
    few millimetres; where the projector's light cannot reach (a band beside each raised edge), in a
    few dropouts and, half the time, on ``dark`` surfaces (a black object returns too little of the
    pattern) it sees nothing, and those holes are inpainted as the converter inpaints them: a black
    object in Cornell's depth is often the table.
    """
    # The window's grey opening: a part narrower than it takes the height around it.
    window = 2 * int(rng.integers(2, 8)) + 1
    heights = cv2.morphologyEx(heights, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (window, window)))
    tilt, azimuth = np.radians(rng.uniform(0, 35)), rng.uniform(0, 2 * np.pi)
    normal = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)], np.float32)
    distance_m = rng.uniform(0.6, 0.9)
    # Range along each ray to the raised surface; the dot product written out, since a BLAS kernel's
    # rounding is the CPU's.
    facing = _RAYS[..., 0] * normal[0] + _RAYS[..., 1] * normal[1] + _RAYS[..., 2] * normal[2]
    depth = (distance_m - heights) / facing
    if rng.random() < 0.5:
        depth = depth * _RAYS[..., 2]
    noise = rng.uniform(0.5, 1.5) * 0.001 * depth**2  # metres at a metre
    depth = depth + noise * rng.standard_normal(depth.shape, dtype=np.float32)
    depth = depth + rng.uniform(0, 0.003) * (smooth_noise(rng, 4) - 0.5)
    step = rng.uniform(1.0, 1.5) * 0.00285 * depth**2  # a disparity step at each distance
    depth = np.round(depth / step) * step
    unseen = _unseen(heights, rng) if rng.random() < 0.7 else np.zeros(heights.shape, dtype=bool)
    if dark is not None and rng.random() < 0.5:
        unseen |= dark
    if unseen.any():
        depth[unseen] = np.nan
        depth = inpaint_holes(depth)
    return depth.astype(np.float32)


def _unseen(heights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Pixels the sensor sees no point at: a band, on the side away from the projector, beside every
    edge where the surface steps up by more than 5 mm, and scattered dropouts."""
    raised = (heights > 0.005).astype(np.uint8)
    reach = int(rng.integers(2, 9))
    angle = rng.uniform(0, 2 * np.pi)
    shift = np.float32([[1, 0, reach * np.cos(angle)], [0, 1, reach * np.sin(angle)]])
    shadow = cv2.warpAffine(raised, shift, (WIDTH, HEIGHT), flags=cv2.INTER_NEAREST).astype(bool) & ~raised.astype(bool)
    return shadow | (rng.random(heights.shape) < rng.uniform(0, 0.005))
