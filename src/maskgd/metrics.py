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

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torchvision.ops import box_iou

from maskgd.grasp import Grasp, angle_difference, as_array, corners_from_array

MAX_ANGLE = 30.0
MIN_JACCARD = 0.25


def jaccard_matrix(predictions: Iterable[Grasp] | np.ndarray, truths: Iterable[Grasp] | np.ndarray) -> np.ndarray:
    """``(N, M)`` exact IoU of every prediction with every truth, as rotated polygons."""
    a, b = as_array(predictions), as_array(truths)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    # torchvision intersects the polygons exactly; corners keep our angle convention out of its way.
    boxes_a = torch.from_numpy(corners_from_array(a).reshape(-1, 8))
    boxes_b = torch.from_numpy(corners_from_array(b).reshape(-1, 8))
    return box_iou(boxes_a, boxes_b, fmt="xyxyxyxy").numpy()


def jaccard(a: Grasp, b: Grasp) -> float:
    """Exact IoU of two grasp rectangles."""
    return float(jaccard_matrix([a], [b])[0, 0])


def match_matrix(
    predictions: Iterable[Grasp] | np.ndarray,
    truths: Iterable[Grasp] | np.ndarray,
    max_angle: float = MAX_ANGLE,
    min_jaccard: float = MIN_JACCARD,
) -> np.ndarray:
    """``(N, M)`` booleans: prediction ``i`` matches truth ``j`` under the rectangle metric."""
    a, b = as_array(predictions), as_array(truths)
    angles_close = angle_difference(a[:, None, 2], b[None, :, 2]) < max_angle
    return angles_close & (jaccard_matrix(a, b) > min_jaccard)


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


def image_successes(
    predictions: Sequence[Grasp | None],
    truths: Sequence[Sequence[Grasp]],
    max_angle: float = MAX_ANGLE,
    min_jaccard: float = MIN_JACCARD,
) -> np.ndarray:
    """Per image, whether its top-1 prediction (``None``: no credible grasp) matches a truth."""
    if len(predictions) != len(truths):
        raise ValueError(f"{len(predictions)} predictions for {len(truths)} images")
    return np.array(
        [
            prediction is not None and rectangle_match(prediction, image_truths, max_angle, min_jaccard)
            for prediction, image_truths in zip(predictions, truths, strict=True)
        ],
        dtype=bool,
    )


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


def bootstrap_interval(
    successes: Sequence[bool] | np.ndarray,
    groups: Sequence | None = None,
    level: float = 0.95,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float]:
    """A seeded percentile-bootstrap interval of an accuracy, resampling images (or targets).

    ``groups`` (a label per image, its object): resample whole groups instead. A test of unseen
    objects asks how the model does on *other* objects, and the views of one object succeed or fail
    together, so resampling images would count five views of one object as five pieces of evidence."""
    values = np.asarray(successes, dtype=np.float64)
    if len(values) == 0:
        return 0.0, 0.0
    rng = np.random.default_rng(seed)
    if groups is None:
        means = values[rng.integers(0, len(values), (resamples, len(values)))].mean(axis=1)
    else:
        if len(groups) != len(values):
            raise ValueError(f"{len(groups)} group labels for {len(values)} successes")
        _, group_of = np.unique(np.asarray(groups, dtype=str), return_inverse=True)
        hits, counts = np.bincount(group_of, values), np.bincount(group_of)
        drawn = rng.integers(0, len(counts), (resamples, len(counts)))
        means = hits[drawn].sum(axis=1) / counts[drawn].sum(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(low), float(high)
