"""The registry's champions scored on a run's own primary test part, for a promotion that compares like
with like: a champion measured on another split (the synthetic test, when a user fine-tunes it to their
own frames) is scored on this run's test views before a new version may replace it.

Each registered model is scored as a pipeline, as the evaluate stage scores the version just trained:
the stage models' champions together (``maskgd-segmenter`` by its mask IoU, ``maskgd-grasp`` by
Mask-GD's accuracy on the views whitened by that segmenter), the whole-image detector's in a pipeline
that whitens nothing, and the registered pipelines as they were registered.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import mlflow
import numpy as np

from maskgd.augment import View
from maskgd.evaluation.methods import Methods
from maskgd.evaluation.parts import predicted_part
from maskgd.masks import mean_mask_iou
from maskgd.metrics import image_successes
from maskgd.pipeline import Pipeline
from maskgd.registry import CHAMPION
from maskgd.tracking import GRASP, GRASP_WHOLE_IMAGE, PIPELINE, PIPELINE_RGB_ONLY, SEGMENTER, use_store

STAGE_MODELS = (SEGMENTER, GRASP)


def champion_pipeline(name: str, settings: Pipeline, root: Path) -> Pipeline:
    """The pipeline that scores ``name``'s champion in the registry of the project at ``root``:
    ``settings`` gives the view, angle bins, looks and opening check a stage model's champion is
    scored with (the evaluate stage's own pipeline)."""
    use_store(root)
    if name in (PIPELINE, PIPELINE_RGB_ONLY):
        return Pipeline.from_registry(f"models:/{name}@{CHAMPION}", root)
    if name == GRASP_WHOLE_IMAGE:
        detector = mlflow.pytorch.load_model(f"models:/{name}@{CHAMPION}", map_location="cpu")
        return Pipeline.whole_image(detector, settings.view, settings.angle_bins, settings.turns)
    segmenter, detector = (
        mlflow.pytorch.load_model(f"models:/{model}@{CHAMPION}", map_location="cpu") for model in STAGE_MODELS
    )
    return Pipeline(
        segmenter, detector, settings.view, settings.angle_bins, turns=settings.turns, opening=settings.opening
    )


def score_pipeline(pipeline: Pipeline, tests: Sequence[Sequence[View]]) -> dict[str, float]:
    """``pipeline``'s figures as the evaluate stage's metrics give a trained version's, to 4 decimals:
    its top-1 ``accuracy`` on the first (primary) of the ``tests``' views, whitened by its own
    segmenter's masks, and, where every view has a true mask, its segmenter's ``iou`` over all of them."""
    parts = [predicted_part(views, pipeline.segmenter) for views in tests]
    predictions = Methods(pipeline.angle_bins, maskgd=pipeline.detect).predict("maskgd", parts[0])
    scores = {"accuracy": round(float(np.mean(image_successes(predictions, parts[0]["truths"]))), 4)}
    if all("true_masks" in part for part in parts):
        masks, true = ([mask for part in parts for mask in part[key]] for key in ("predicted_masks", "true_masks"))
        scores["iou"] = mean_mask_iou(masks, true)
    return scores


def score_champions(
    names: Sequence[str], settings: Pipeline, tests: Sequence[Sequence[View]], root: Path
) -> dict[str, float]:
    """Each of ``names``' champion (in the registry at ``root``) scored on the ``tests``' views, the figure
    :func:`maskgd.registry.promote_evaluated` compares: the segmenter's mask IoU, every other model's
    top-1 accuracy on the primary test. The two stage models are scored together, once."""
    scored: dict[str, dict[str, float]] = {}
    scores: dict[str, float] = {}
    for name in names:
        key = "stage models" if name in STAGE_MODELS else name
        if key not in scored:
            scored[key] = score_pipeline(champion_pipeline(name, settings, root), tests)
        scores[name] = scored[key]["iou" if name == SEGMENTER else "accuracy"]
    return scores
