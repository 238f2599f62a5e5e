"""Scoring top-1 predictions against a part's labelled grasps: each method's accuracy with its 95%
interval over the unit that is independent (objects, scenes), the paired differences the tables draw,
the stricter readings of the metric, a test taken apart by table family, the threshold sweeps and angle
confusion of the DVC plots, and the best and worst views.

Every accuracy here goes through :mod:`maskgd.metrics`, the implementation training validates with.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from maskgd.grasp import Grasp, angle_difference, as_array, encode_angle
from maskgd.metrics import accuracy_interval, image_successes, jaccard_matrix, paired_difference, top1_accuracy

JACCARD_THRESHOLDS = (0.20, 0.225, 0.25, 0.275, 0.30, 0.325, 0.35)
ANGLE_THRESHOLDS = (10, 15, 20, 25, 30)


# Stricter readings of the metric, beside the standard one (angle < 30, Jaccard > 0.25).
STRICT = {"angle15": {"max_angle": 15.0}, "jaccard40": {"min_jaccard": 0.40}}


# The comparisons the tables draw, each first minus second on the same images: Mask-GD against its
# baselines, with true masks against the heuristic on them, and without depth against with it and
# against the whole-image detector (the two ways a colour camera has).
DIFFERENCES = (
    ("maskgd", "whole_image"),
    ("maskgd", "heuristic"),
    ("maskgd", "whole_image_on_target"),
    ("maskgd_gt_mask", "heuristic_gt_mask"),
    ("maskgd", "maskgd_without_depth"),
    ("maskgd_without_depth", "whole_image"),
)


def summarise(
    successes: dict[str, Sequence[bool]], seed: int = 0, groups: Sequence | None = None, unit: str = "objects"
) -> dict:
    """Each method's accuracy with its 95% interval (:func:`maskgd.metrics.accuracy_interval`) and the
    :data:`DIFFERENCES` between them with paired intervals (``[difference, low, high]``, seeded), in
    one block of ``metrics/evaluate.json``. ``groups``: each image's ``unit`` (its object, or its
    scene), what the intervals count as independent; None: images (``interval_over`` says which)."""
    block: dict = {method: round(float(np.mean(s)) if len(s) else 0.0, 4) for method, s in successes.items()}
    block["ci95"] = {method: [round(v, 4) for v in accuracy_interval(s, groups)] for method, s in successes.items()}
    block["interval_over"] = "images" if groups is None else unit
    block["differences"] = {
        f"{first}-{second}": [
            round(v, 4) for v in paired_difference(successes[first], successes[second], groups, seed=seed)
        ]
        for first, second in DIFFERENCES
        if first in successes and second in successes
    }
    return block


def score_methods(
    predictions: dict[str, Sequence[Grasp | None]],
    truths: Sequence[Sequence[Grasp]],
    seed: int = 0,
    groups: Sequence | None = None,
) -> dict:
    """Each method's top-1 accuracy under the standard metric, with its interval (over ``groups``
    where given, see :func:`summarise`), and under the stricter readings; ``images``: how many were
    scored."""
    block = summarise({method: image_successes(p, truths) for method, p in predictions.items()}, seed, groups)
    block["strict"] = {
        name: {
            method: round(float(np.mean(image_successes(p, truths, **limits))), 4) for method, p in predictions.items()
        }
        for name, limits in STRICT.items()
    }
    block["images"] = len(truths)
    return block


def scores_by_family(
    families: Sequence[str | None],
    predictions: dict[str, Sequence[Grasp | None]],
    truths: Sequence[Sequence[Grasp]],
    ious: Sequence[float],
    seed: int = 0,
    groups: Sequence | None = None,
) -> dict[str, dict]:
    """A test taken apart by table family (``families``: each image's, None where unknown): per
    family its images, the segmenter's mean IoU (``ious``: each image's) and each method's accuracy
    with its interval over ``groups`` (each image's object; None: images), as :func:`summarise` gives
    them."""
    if not len(families) == len(truths) == len(ious):
        raise ValueError(f"{len(families)} families and {len(ious)} IoUs for {len(truths)} images")
    blocks = {}
    for family in sorted({f for f in families if f is not None}):
        chosen = [i for i, f in enumerate(families) if f == family]
        successes = {
            method: image_successes([p[i] for i in chosen], [truths[i] for i in chosen])
            for method, p in predictions.items()
        }
        chosen_groups = None if groups is None else [groups[i] for i in chosen]
        blocks[family] = summarise(successes, seed, chosen_groups) | {
            "images": len(chosen),
            "segmentation_iou": round(float(np.mean([ious[i] for i in chosen])), 4),
        }
    return blocks


def threshold_sweeps(predictions: list[Grasp | None], truths: list[list[Grasp]]) -> dict[str, list[dict]]:
    """Accuracy against the Jaccard threshold (angle fixed at 30) and the angle threshold (Jaccard
    fixed at 0.25): the curves of the DVC plots."""
    return {
        "jaccard": [
            {"threshold": t, "accuracy": top1_accuracy(predictions, truths, min_jaccard=t).accuracy}
            for t in JACCARD_THRESHOLDS
        ],
        "angle": [
            {"threshold": t, "accuracy": top1_accuracy(predictions, truths, max_angle=t).accuracy}
            for t in ANGLE_THRESHOLDS
        ],
    }


def angle_confusion(predictions: list[Grasp | None], truths: list[list[Grasp]], bins: int) -> list[dict]:
    """(actual, predicted) angle bins per image with a prediction: the actual bin is that of the
    truth the prediction overlaps most (the one it was meant to find)."""
    rows = []
    for prediction, image_truths in zip(predictions, truths, strict=True):
        if prediction is None or not image_truths:
            continue
        overlap = jaccard_matrix([prediction], image_truths)[0]
        nearest = image_truths[int(np.argmax(overlap))]
        rows.append(
            {"actual": int(encode_angle(nearest.theta, bins)), "predicted": int(encode_angle(prediction.theta, bins))}
        )
    return rows


def ranked_examples(
    predictions: list[Grasp | None], truths: list[list[Grasp]], count: int
) -> tuple[list[int], list[int]]:
    """Indices of the best and the worst images: by the best Jaccard index of the prediction with a
    truth whose angle is within 30 degrees (no prediction ranks lowest)."""
    scores = []
    for prediction, image_truths in zip(predictions, truths, strict=True):
        if prediction is None:
            scores.append(-1.0)
            continue
        overlap = jaccard_matrix([prediction], image_truths)[0]
        close = angle_difference(prediction.theta, as_array(image_truths)[:, 2]) < 30
        scores.append(float(overlap[close].max()) if close.any() else 0.0)
    order = list(np.argsort(scores))
    return order[::-1][:count], order[:count]
