"""The rectangle metric: the one implementation used by training, evaluation and benchmarks.

A predicted grasp matches a ground-truth grasp when both hold:

* their angles differ by less than ``max_angle`` degrees, modulo 180 (a grasp and its half turn
  are the same grasp);
* the Jaccard index (IoU) of the two rotated rectangles, as exact polygons, is strictly greater
  than ``min_jaccard``.

An image is a success when its single top-1 prediction matches *any* of its ground-truth grasps;
an image without a credible prediction is a failure.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
import torch
from torchvision.ops import box_iou

from maskgd.grasp import Grasp, angle_difference, as_array

MAX_ANGLE = 30.0
MIN_JACCARD = 0.25

# Columns of a grasp array in torchvision's ``cxcywhr`` order.
_ROTATED_BOX = [0, 1, 3, 4, 2]


def jaccard_matrix(predictions: Iterable[Grasp] | np.ndarray, truths: Iterable[Grasp] | np.ndarray) -> np.ndarray:
    """``(N, M)`` exact IoU of every prediction with every truth, as rotated polygons."""
    a, b = as_array(predictions), as_array(truths)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    # torchvision intersects the polygons exactly. Its rotated boxes (centre, the width along the angle,
    # the height, degrees counter-clockwise on screen) are a grasp's x, y, w, h, theta: passed as they
    # are, not as corners it would convert back at several times the cost of the intersection.
    boxes_a = torch.from_numpy(np.ascontiguousarray(a[:, _ROTATED_BOX]))
    boxes_b = torch.from_numpy(np.ascontiguousarray(b[:, _ROTATED_BOX]))
    return box_iou(boxes_a, boxes_b, fmt="cxcywhr").numpy()


def jaccard(a: Grasp, b: Grasp) -> float:
    """Exact IoU of two grasp rectangles."""
    return float(jaccard_matrix([a], [b])[0, 0])


def jaccards_within_angle(
    predictions: Iterable[Grasp] | np.ndarray, truths: Iterable[Grasp] | np.ndarray, max_angle: float = MAX_ANGLE
) -> np.ndarray:
    """``(N, M)``: the Jaccard index of prediction ``i`` with truth ``j`` where their angles differ by less
    than ``max_angle``, 0 where they do not (the rectangle metric's two tests in one figure)."""
    a, b = as_array(predictions), as_array(truths)
    angles_close = angle_difference(a[:, None, 2], b[None, :, 2]) < max_angle
    return np.where(angles_close, jaccard_matrix(a, b), 0.0)


def match_matrix(
    predictions: Iterable[Grasp] | np.ndarray,
    truths: Iterable[Grasp] | np.ndarray,
    max_angle: float = MAX_ANGLE,
    min_jaccard: float = MIN_JACCARD,
) -> np.ndarray:
    """``(N, M)`` booleans: prediction ``i`` matches truth ``j`` under the rectangle metric."""
    return jaccards_within_angle(predictions, truths, max_angle) > min_jaccard


def rectangle_match(
    prediction: Grasp, truths: Sequence[Grasp], max_angle: float = MAX_ANGLE, min_jaccard: float = MIN_JACCARD
) -> bool:
    """True when ``prediction`` matches any of ``truths``."""
    return bool(match_matrix([prediction], truths, max_angle, min_jaccard).any())


@dataclass(frozen=True)
class RectangleAccuracy:
    """Top-1 rectangle-metric result over a set of images."""

    correct: int
    total: int
    without_prediction: int

    @property
    def accuracy(self) -> float:
        return self.correct / self.total if self.total else 0.0


def top1_jaccards(
    predictions: Sequence[Grasp | None], truths: Sequence[Sequence[Grasp]], max_angle: float = MAX_ANGLE
) -> np.ndarray:
    """Per image, the largest Jaccard index of its top-1 prediction (``None``: no credible grasp) with a
    truth whose angle is within ``max_angle``, 0 where there is none: how near the image came to a
    success, which it is above ``min_jaccard``."""
    if len(predictions) != len(truths):
        raise ValueError(f"{len(predictions)} predictions for {len(truths)} images")
    nearest = np.zeros(len(predictions))
    for i, (prediction, image_truths) in enumerate(zip(predictions, truths, strict=True)):
        if prediction is None or len(image_truths) == 0:
            continue
        nearest[i] = float(jaccards_within_angle([prediction], image_truths, max_angle).max())
    return nearest


def top1_successes(jaccards: np.ndarray, min_jaccard: float = MIN_JACCARD) -> np.ndarray:
    """Which images' top-1 Jaccards (:func:`top1_jaccards`) make a success: those above ``min_jaccard``."""
    return np.asarray(jaccards) > min_jaccard


def image_successes(
    predictions: Sequence[Grasp | None],
    truths: Sequence[Sequence[Grasp]],
    max_angle: float = MAX_ANGLE,
    min_jaccard: float = MIN_JACCARD,
) -> np.ndarray:
    """Per image, whether its top-1 prediction (``None``: no credible grasp) matches a truth."""
    return top1_successes(top1_jaccards(predictions, truths, max_angle), min_jaccard)


def top1_accuracy(
    predictions: Sequence[Grasp | None],
    truths: Sequence[Sequence[Grasp]],
    max_angle: float = MAX_ANGLE,
    min_jaccard: float = MIN_JACCARD,
) -> RectangleAccuracy:
    """Dataset accuracy of top-1 predictions, one per image, against each image's truths."""
    successes = image_successes(predictions, truths, max_angle, min_jaccard)
    return RectangleAccuracy(
        correct=int(successes.sum()),
        total=len(successes),
        without_prediction=sum(prediction is None for prediction in predictions),
    )


def _grouped(values: np.ndarray, groups: Sequence | None) -> tuple[np.ndarray, np.ndarray]:
    """Per group (each image its own where ``groups`` is None) the sum of ``values`` and the count."""
    if groups is None:
        return values, np.ones(len(values))
    if len(groups) != len(values):
        raise ValueError(f"{len(groups)} group labels for {len(values)} successes")
    _, group_of = np.unique(np.asarray(groups, dtype=str), return_inverse=True)
    return np.bincount(group_of, values), np.bincount(group_of).astype(np.float64)


def accuracy_interval(
    successes: Sequence[bool] | np.ndarray, groups: Sequence | None = None, level: float = 0.95
) -> tuple[float, float]:
    """Wilson's score interval of an accuracy on its effective number of independent observations,
    honest at 0% and 100% (where a bootstrap collapses to a point).

    ``groups`` (a label per image: its object, or its scene): the views of one object succeed or fail
    together, so ``n`` views count as ``n / deff``, the design effect ``deff`` being the cluster-robust
    variance of the accuracy over the binomial one, kept between 1 and the mean group size. At 0% or
    100% there is no spread to measure it on, and it takes that upper bound: one observation a group."""
    values = np.asarray(successes, dtype=np.float64)
    if len(values) == 0:
        return 0.0, 1.0  # nothing measured: anything is possible
    hits, counts = _grouped(values, groups)
    n, p = len(values), float(values.mean())
    mean_size = n / len(counts)
    if 0 < p < 1 and len(counts) > 1:
        robust = len(counts) / (len(counts) - 1) * float(np.sum((hits - p * counts) ** 2)) / n**2
        deff = float(np.clip(robust / (p * (1 - p) / n), 1.0, mean_size))
    else:
        deff = mean_size
    effective = n / deff
    z = NormalDist().inv_cdf((1 + level) / 2)
    centre = (p + z**2 / (2 * effective)) / (1 + z**2 / effective)
    half = z * math.sqrt(p * (1 - p) / effective + z**2 / (4 * effective**2)) / (1 + z**2 / effective)
    return (0.0 if p == 0 else max(0.0, centre - half)), (1.0 if p == 1 else min(1.0, centre + half))


def paired_difference(
    first: Sequence[bool] | np.ndarray,
    second: Sequence[bool] | np.ndarray,
    groups: Sequence | None = None,
    level: float = 0.95,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``first``'s accuracy minus ``second``'s on the same images, with a seeded percentile-bootstrap
    interval that resamples whole groups (or images) and takes both methods' successes from the same
    draw, so that what the two share (an easy object, a hard scene) cancels instead of adding up."""
    a, b = np.asarray(first, dtype=np.float64), np.asarray(second, dtype=np.float64)
    if len(a) != len(b):
        raise ValueError(f"{len(a)} successes against {len(b)}: a paired difference needs the same images")
    if len(a) == 0:
        return 0.0, -1.0, 1.0
    differences, counts = _grouped(a - b, groups)
    drawn = np.random.default_rng(seed).integers(0, len(counts), (resamples, len(counts)))
    means = differences[drawn].sum(axis=1) / counts[drawn].sum(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(a.mean() - b.mean()), float(low), float(high)
