"""Grasp rectangles: one type and one set of conversions, used by every stage.

A grasp is ``{x, y, theta, w, h}``:

* ``x, y``: the rectangle's centre in pixels (x to the right, y down the image);
* ``theta``: the angle in degrees, in ``[-90, 90)``, of the gripper's closing direction, positive
  counter-clockwise *as seen on screen* (from +x toward the top of the image);
* ``w``: the opening, measured along ``theta``; ``h``: the jaw (plate) size, across it.

A grasp and its 180-degree turn are the same grasp, which is why ``theta`` lives in a half turn.

Three representations, each with a single pair of conversions:

* 5-D: ``Grasp`` or an ``(N, 5)`` array of ``x, y, theta, w, h``;
* corners: ``(4, 2)`` points in Cornell order, ``p0 -> p1`` the opening and ``|p1 - p2|`` the jaw;
* detection targets: an angle label ``1..bins`` (0 is the detector's background) plus the
  axis-aligned box ``(xmin, ymin, xmax, ymax)`` of the un-rotated rectangle.

The array functions are the implementation; ``Grasp``'s methods call them, so the scalar and the
batch paths cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_ANGLE_BINS = 19
"""The paper's R: equal angle bins over [-90, 90)."""

BACKGROUND_LABEL = 0
"""Detection label of "no grasp"; angle bin ``k`` is detection label ``k + 1``."""


def wrap_angle(theta):
    """Map angles in degrees onto the half turn ``[-90, 90)``."""
    wrapped = np.mod(np.asarray(theta, dtype=np.float64) + 90.0, 180.0) - 90.0
    # np.mod can round a tiny negative up to exactly 180, which would land on +90.
    wrapped = np.where(wrapped >= 90.0, wrapped - 180.0, wrapped)
    return wrapped if wrapped.ndim else float(wrapped)


def angle_difference(a, b):
    """Smallest difference in degrees between two grasp angles, modulo 180: in ``[0, 90]``."""
    return np.abs(wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)))


def encode_angle(theta, bins: int = DEFAULT_ANGLE_BINS):
    """Angle bin index in ``0..bins-1`` of each angle: bin ``k`` covers
    ``[-90 + k * 180 / bins, -90 + (k + 1) * 180 / bins)``."""
    width = 180.0 / bins
    index = np.floor((wrap_angle(theta) + 90.0) / width).astype(np.int64)
    # Guards the float edge just below +90.
    return np.clip(index, 0, bins - 1)


def decode_angle(index, bins: int = DEFAULT_ANGLE_BINS):
    """The centre angle of each angle bin index: the inverse of :func:`encode_angle` within a bin."""
    index = np.asarray(index)
    if np.any((index < 0) | (index >= bins)):
        raise ValueError(f"angle bin index out of range 0..{bins - 1}: {index}")
    return -90.0 + (index.astype(np.float64) + 0.5) * (180.0 / bins)


def as_array(grasps: Iterable[Grasp] | np.ndarray) -> np.ndarray:
    """An ``(N, 5)`` float64 array from grasps or from anything array-like of that shape."""
    if isinstance(grasps, np.ndarray):
        array = grasps.astype(np.float64, copy=False)
    else:
        array = np.array([g.as_tuple() for g in grasps], dtype=np.float64)
    return array.reshape(-1, 5)


def from_array(array: np.ndarray) -> list[Grasp]:
    """Grasps from an ``(N, 5)`` array of ``x, y, theta, w, h``."""
    return [Grasp(*row) for row in np.asarray(array, dtype=np.float64).reshape(-1, 5)]


def corners_from_array(array: np.ndarray) -> np.ndarray:
    """``(N, 4, 2)`` corners, in Cornell order, of an ``(N, 5)`` grasp array."""
    array = as_array(array)
    x, y, theta, w, h = array.T
    rad = np.deg2rad(theta)
    # Opening direction: counter-clockwise on screen, so its y component is negated (y points down).
    opening = np.stack([np.cos(rad), -np.sin(rad)], axis=-1) * (w / 2)[:, None]
    jaw = np.stack([np.sin(rad), np.cos(rad)], axis=-1) * (h / 2)[:, None]
    centre = np.stack([x, y], axis=-1)
    return np.stack(
        [centre - opening - jaw, centre + opening - jaw, centre + opening + jaw, centre - opening + jaw],
        axis=1,
    )


def array_from_corners(points: np.ndarray) -> np.ndarray:
    """``(N, 5)`` grasps from ``(N, 4, 2)`` Cornell-order corners (or one ``(4, 2)`` rectangle).

    As every Cornell reader does: the angle and the opening come from the edge ``p0 -> p1``, the
    jaw size from ``|p1 - p2|`` and the centre is the mean of the four corners, so hand-drawn
    rectangles that are not quite rectangular still convert.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 4, 2)
    if not np.all(np.isfinite(points)):
        raise ValueError("grasp corners must be finite numbers")
    centre = points.mean(axis=1)
    opening = points[:, 1] - points[:, 0]
    jaw = points[:, 2] - points[:, 1]
    theta = wrap_angle(np.degrees(np.arctan2(-opening[:, 1], opening[:, 0])))
    return np.column_stack([centre[:, 0], centre[:, 1], np.atleast_1d(theta), np.hypot(*opening.T), np.hypot(*jaw.T)])


def turn_quarters(array: np.ndarray, turns: int, width: float, height: float) -> np.ndarray:
    """``(N, 5)`` grasps of a ``width`` x ``height`` image as they lie in that image turned ``turns``
    quarter turns counter-clockwise on screen (``np.rot90(image, turns)``, ``torch.rot90(image,
    turns, (-2, -1))``); a negative count turns back (give the turned image's size then)."""
    array = as_array(array).copy()
    for _ in range(turns % 4):
        x, y = array[:, 0].copy(), array[:, 1].copy()
        array[:, 0], array[:, 1] = y, width - x
        array[:, 2] = wrap_angle(array[:, 2] + 90.0)
        width, height = height, width
    return array


def to_detection_targets(array: np.ndarray, bins: int = DEFAULT_ANGLE_BINS) -> tuple[np.ndarray, np.ndarray]:
    """Detection labels ``1..bins`` and ``(N, 4)`` un-rotated boxes ``xmin, ymin, xmax, ymax``."""
    array = as_array(array)
    x, y, theta, w, h = array.T
    labels = encode_angle(theta, bins) + 1
    boxes = np.column_stack([x - w / 2, y - h / 2, x + w / 2, y + h / 2])
    return np.atleast_1d(labels), boxes


def from_detections(labels, boxes, bins: int = DEFAULT_ANGLE_BINS) -> np.ndarray:
    """``(N, 5)`` grasps from detection labels ``1..bins`` and un-rotated boxes: box centre and
    sizes, and the angle of the label's bin centre."""
    labels = np.atleast_1d(np.asarray(labels))
    if np.any(labels == BACKGROUND_LABEL):
        raise ValueError("the background label is not a grasp")
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    xmin, ymin, xmax, ymax = boxes.T
    theta = np.atleast_1d(decode_angle(labels - 1, bins))
    return np.column_stack([(xmin + xmax) / 2, (ymin + ymax) / 2, theta, xmax - xmin, ymax - ymin])


@dataclass(frozen=True)
class Grasp:
    """One grasp rectangle; see the module docstring for the convention."""

    x: float
    y: float
    theta: float
    w: float
    h: float

    def __post_init__(self) -> None:
        values = (self.x, self.y, self.theta, self.w, self.h)
        if not all(np.isfinite(values)):
            raise ValueError(f"grasp values must be finite numbers, got {values}")
        if self.w <= 0 or self.h <= 0:
            raise ValueError(f"grasp sizes must be positive, got w={self.w}, h={self.h}")
        for name, value in zip(("x", "y", "w", "h"), (self.x, self.y, self.w, self.h), strict=True):
            object.__setattr__(self, name, float(value))
        object.__setattr__(self, "theta", wrap_angle(self.theta))

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.x, self.y, self.theta, self.w, self.h)

    def corners(self) -> np.ndarray:
        """``(4, 2)`` corners ``(x, y)`` in Cornell order."""
        return corners_from_array(as_array([self]))[0]

    @classmethod
    def from_corners(cls, points: Sequence[Sequence[float]] | np.ndarray) -> Grasp:
        return cls(*array_from_corners(points)[0])

    def angle_bin(self, bins: int = DEFAULT_ANGLE_BINS) -> int:
        return int(encode_angle(self.theta, bins))

    def box(self) -> tuple[float, float, float, float]:
        """The axis-aligned box ``xmin, ymin, xmax, ymax`` of the un-rotated rectangle."""
        return tuple(float(v) for v in to_detection_targets(as_array([self]))[1][0])

    def to_detection(self, bins: int = DEFAULT_ANGLE_BINS) -> tuple[int, tuple[float, float, float, float]]:
        labels, boxes = to_detection_targets(as_array([self]), bins)
        return int(labels[0]), tuple(float(v) for v in boxes[0])

    @classmethod
    def from_detection(cls, label: int, box: Sequence[float], bins: int = DEFAULT_ANGLE_BINS) -> Grasp:
        return cls(*from_detections([label], [box], bins)[0])
