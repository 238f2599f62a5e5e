"""What a parallel gripper's fingers meet on an object's mask, along a grasp's closing line.

The synthetic labeller (:mod:`maskgd.data.synthetic.labels`) keeps a grasp where these say the
fingers close on a stretch of object and come down in free space beyond it; Mask-GD's opening
check (:mod:`maskgd.models.opening`) asks of each detection how far its opening is from the one its
object's mask asks for. Angles are the grasp type's (:mod:`maskgd.grasp`), distances in pixels of
the mask.
"""

from __future__ import annotations

import numpy as np

from maskgd.grasp import Grasp, from_array


def _band_hits(mask: np.ndarray, start: np.ndarray, theta: float, jaw: float, steps: np.ndarray) -> np.ndarray:
    """``(len(steps), jaw)`` booleans: the jaw's band across the closing line ``theta`` from
    ``start``, at each offset in ``steps`` along it, sampled a pixel apart; True on the object
    (outside the frame is free)."""
    rad = np.deg2rad(theta)
    opening = np.array([np.cos(rad), -np.sin(rad)])
    across = np.array([np.sin(rad), np.cos(rad)])
    band = np.linspace(-jaw / 2, jaw / 2, max(2, int(np.ceil(jaw)) + 1))
    points = start + steps[:, None, None] * opening + band[None, :, None] * across
    cols, rows = np.round(points[..., 0]).astype(int), np.round(points[..., 1]).astype(int)
    inside = (cols >= 0) & (cols < mask.shape[1]) & (rows >= 0) & (rows < mask.shape[0])
    return mask[rows.clip(0, mask.shape[0] - 1), cols.clip(0, mask.shape[1] - 1)] & inside


def band_occupancy(mask: np.ndarray, start: np.ndarray, theta: float, jaw: float, steps: np.ndarray) -> np.ndarray:
    """Per offset in ``steps``: whether the jaw's band touches the object there."""
    return _band_hits(mask, start, theta, jaw, steps).any(axis=1)


def jaw_contact(mask: np.ndarray, centre: np.ndarray, theta: float, jaw: float) -> float:
    """The share of the jaw's width, across the closing line through ``centre``, that lies on the
    object: how much of the jaws would touch it."""
    return float(_band_hits(mask, centre, theta, jaw, np.zeros(1)).mean())


def closing_extent(
    mask: np.ndarray, start: np.ndarray, theta: float, jaw: float, reach: float, margin: float
) -> tuple[float, float] | None:
    """``(lo, hi)``, offsets from ``start`` along the closing direction ``theta``, of the stretch of
    object the fingers close on: the run of the jaw's band that holds ``start``, with ``margin``
    pixels free beyond each end for the fingers. ``None`` when ``start`` is off the object, the run
    is longer than ``reach`` either way, or a finger has no room."""
    room = int(np.ceil(margin))
    steps = np.arange(-np.ceil(reach) - room, np.ceil(reach) + room + 1)
    occupied = band_occupancy(mask, start, theta, jaw, steps)
    zero = len(steps) // 2
    if not occupied[zero]:
        return None
    free_before, free_after = np.nonzero(~occupied[:zero])[0], np.nonzero(~occupied[zero:])[0]
    if not len(free_before) or not len(free_after):
        return None
    first, last = free_before[-1] + 1, zero + free_after[0] - 1
    if first - room < 0 or last + room >= len(steps):
        return None
    if occupied[first - room : first].any() or occupied[last + 1 : last + 1 + room].any():
        return None
    return float(steps[first]), float(steps[last])


def required_opening(mask: np.ndarray, grasp: Grasp, finger_margin: float, jaw_share: float = 0.5) -> float | None:
    """The opening the fingers need to close on ``grasp``'s stretch of ``mask`` along its closing
    line, ``finger_margin`` free beyond each end, judged over the middle ``jaw_share`` of its jaw
    (a jaw that overhangs a corner does not widen the stretch); ``None`` where there is no such
    stretch within the mask's frame (the centre is off the object, or a finger would come down on
    it)."""
    reach = float(max(mask.shape))
    extent = closing_extent(mask, np.array([grasp.x, grasp.y]), grasp.theta, grasp.h * jaw_share, reach, finger_margin)
    if extent is None:
        return None
    lo, hi = extent
    return hi - lo + 2 * finger_margin


def opening_mismatch(mask: np.ndarray, grasps: np.ndarray, finger_margin: float, jaw_share: float = 0.5) -> np.ndarray:
    """Per grasp of an ``(N, 5)`` array: how far its opening is from :func:`required_opening`'s,
    ``|log(w / required)|`` capped at 1, and 1 where the mask gives it nothing to close on."""
    mismatch = np.ones(len(grasps))
    for i, grasp in enumerate(from_array(grasps)):
        required = required_opening(mask, grasp, finger_margin, jaw_share)
        if required is not None and grasp.w > 0:
            mismatch[i] = min(abs(float(np.log(grasp.w / required))), 1.0)
    return mismatch
