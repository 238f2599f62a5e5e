"""Object masks as both stages use them: a predicted mask's objects, the whitening that hands a view
from the segmenter to the detector, mask IoU, and OpenCV's GrabCut, seeded (the automatic labeller's
colour step, :mod:`maskgd.labeller`, and a colour camera's object, :func:`central_object_mask`)."""

from __future__ import annotations

import cv2
import numpy as np

GRABCUT_SEED = 0
# GrabCut passes for a colour camera's object, as measured on the other world (docs/benchmarks.md).
CENTRAL_GRABCUT_ITERATIONS = 3

# Mask components smaller than this (view pixels) are noise, not objects: the deployed pipeline finds
# no object in them, and the evaluation whitens its views as the pipeline does.
MIN_OBJECT_AREA = 30


def object_masks(mask: np.ndarray, min_area: int = MIN_OBJECT_AREA) -> list[np.ndarray]:
    """The objects of a predicted mask, largest first: its 8-connected components of at least
    ``min_area`` pixels."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    areas = stats[:, cv2.CC_STAT_AREA]
    return [labels == i for i in sorted((i for i in range(1, count) if areas[i] >= min_area), key=lambda i: -areas[i])]


def distances_to(objects: list[np.ndarray], x: float, y: float) -> list[float]:
    """Each object's distance, in pixels, from the point ``(x, y)`` to its nearest pixel."""
    distances = []
    for obj in objects:
        ys, xs = np.nonzero(obj)
        distances.append(float(np.min(np.hypot(xs - x, ys - y))))
    return distances


def nearest_to_centre(objects: list[np.ndarray]) -> int:
    """The index of the object nearest the middle of the view: the one on the centre pixel, or else the one
    whose nearest pixel is closest to it (the first, so the larger, of equals)."""
    height, width = objects[0].shape
    return int(np.argmin(distances_to(objects, (width - 1) / 2, (height - 1) / 2)))


def target_mask(mask: np.ndarray, min_area: int = MIN_OBJECT_AREA) -> np.ndarray:
    """The object the deployed pipeline grasps in a view of one object (its target ``central``): of
    :func:`object_masks`, the one nearest the middle of the view, or no pixel at all. The views frame
    the work area with the object in the middle (as :func:`central_object_mask` takes them); the
    largest object in view can be something at its edge that stands above the table, such as the
    board at the back of Cornell's frames once a wider crop shows it (docs/benchmarks.md)."""
    objects = object_masks(mask, min_area)
    return objects[nearest_to_centre(objects)] if objects else np.zeros(mask.shape, dtype=bool)


def whiten(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mask-GD's hand-over between its stages: pixels off the object become pure white, pixels on
    it keep their values."""
    return np.where(mask[..., None], image, np.uint8(255)).astype(np.uint8)


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two boolean masks (1.0 when both are empty)."""
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def mean_mask_iou(predicted: list[np.ndarray], true: list[np.ndarray]) -> float | None:
    """The mean IoU of paired masks, to 4 decimals (None for no pairs)."""
    ious = [mask_iou(a, b) for a, b in zip(predicted, true, strict=True)]
    return round(float(np.mean(ious)), 4) if ious else None


def grabcut(rgb: np.ndarray, labels: np.ndarray, region: np.ndarray, iterations: int, work_size: int) -> np.ndarray:
    """OpenCV's GrabCut from ``labels`` (its ``GC_*`` classes) on ``region`` only, scaled so that its longer
    side is at most ``work_size``: the rest is background."""
    ys, xs = np.nonzero(region)
    top, bottom, left, right = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    crop_labels = labels[top:bottom, left:right]
    scale = min(1.0, work_size / max(crop_labels.shape))
    size = (max(1, round(crop_labels.shape[1] * scale)), max(1, round(crop_labels.shape[0] * scale)))
    small_image = cv2.resize(
        cv2.cvtColor(rgb[top:bottom, left:right], cv2.COLOR_RGB2BGR), size, interpolation=cv2.INTER_AREA
    )
    small_labels = cv2.resize(crop_labels, size, interpolation=cv2.INTER_NEAREST)
    foreground = np.isin(small_labels, (cv2.GC_FGD, cv2.GC_PR_FGD))
    background = np.isin(small_labels, (cv2.GC_BGD, cv2.GC_PR_BGD))
    if foreground.any() and background.any():
        # GrabCut starts its colour models with k-means on OpenCV's random generator (per thread, and
        # shared with whatever ran before): seeded here, the mask depends on its inputs alone.
        cv2.setRNGSeed(GRABCUT_SEED)
        cv2.grabCut(
            small_image,
            small_labels,
            None,
            np.zeros((1, 65)),
            np.zeros((1, 65)),
            iterations,
            cv2.GC_INIT_WITH_MASK,
        )
    small_mask = np.isin(small_labels, (cv2.GC_FGD, cv2.GC_PR_FGD)).astype(np.uint8)
    mask = np.zeros(labels.shape, dtype=bool)
    mask[top:bottom, left:right] = cv2.resize(small_mask, crop_labels.shape[::-1], interpolation=cv2.INTER_LINEAR) > 0
    # Certain labels stay certain whatever the round trip through the small image did.
    mask[labels == cv2.GC_FGD] = True
    mask[labels == cv2.GC_BGD] = False
    return mask


def central_square(shape: tuple[int, int], margin: float = 0.1) -> np.ndarray:
    """The middle of a view of ``shape``: all but a band of ``margin`` of its shorter side all round,
    the band taken as table (the views frame the work area with its objects in the middle)."""
    height, width = shape
    band = round(margin * min(height, width))
    square = np.zeros((height, width), dtype=bool)
    square[band : height - band, band : width - band] = True
    return square


def central_object_mask(image: np.ndarray, margin: float = 0.1, work_size: int = 96) -> np.ndarray:
    """The object in the middle of a view, by colour alone: GrabCut started from the view's
    :func:`central_square`, the band around it taken as table, run on the view scaled to ``work_size``
    (a quarter of the time at full size, for as good a grasp). Inside the square only the pixels whose
    colour the band does not explain start as probable object (:func:`table_colour_distance`), the rest
    as probable table, so that GrabCut's object model does not begin with the table's colours (the
    square as a whole where the band explains every pixel). What a colour camera's view gets in place
    of a segmenter that reads height: the views frame the work area with the objects in its middle, as
    the training views, Cornell's and Jacquard's frames do (a distractor inside the square is found
    too; the one nearest the middle is the target)."""
    square = central_square(image.shape[:2], margin)
    labels = np.full(square.shape, cv2.GC_BGD, dtype=np.uint8)
    labels[square] = cv2.GC_PR_FGD
    distance, reach = table_colour_distance(image, ~square)
    table = distance <= reach
    if (square & ~table).any():
        labels[square & table] = cv2.GC_PR_BGD
    return grabcut(image, labels, np.ones(square.shape, dtype=bool), CENTRAL_GRABCUT_ITERATIONS, work_size)


# The table's colours as k-means centres in Lab, and the share of the table's own pixels that a colour
# within their reach must cover (measured on the other world: docs/benchmarks.md).
TABLE_COLOURS = 8
TABLE_SHARE = 0.95


def table_colour_distance(image: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, float]:
    """How far each pixel's colour is from the ``table`` pixels' colours: its Lab distance from the
    nearest of :data:`TABLE_COLOURS` k-means centres of them (seeded, so the answer depends on the image
    alone), and the reach of the table's own colours, the distance within which :data:`TABLE_SHARE` of
    its pixels lie: a pixel no farther is explained by the table."""
    lab = cv2.cvtColor(image, cv2.COLOR_RGB2LAB).astype(np.float32)
    cv2.setRNGSeed(GRABCUT_SEED)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
    _, _, centres = cv2.kmeans(lab[table], TABLE_COLOURS, None, criteria, 3, cv2.KMEANS_PP_CENTERS)
    # One centre at a time, the square root of the nearest only: a quarter of the time of broadcasting
    # every centre at once, for the same bits.
    offsets = (lab - centre for centre in centres)
    distance = np.sqrt(np.minimum.reduce([np.einsum("ijk,ijk->ij", offset, offset) for offset in offsets]))
    return distance, float(np.quantile(distance[table], TABLE_SHARE))
