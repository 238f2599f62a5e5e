"""Promotion compares like with like: the registry's champions scored on a run's own test views, as the
evaluate stage scores the versions it has just trained."""

from __future__ import annotations

import mlflow
import numpy as np
import torch
from torch import nn

from maskgd.baselines import principal_axis_grasp
from maskgd.evaluation import Methods, predicted_part, read_part, score_champions, score_pipeline, view_ious
from maskgd.grasp import as_array, to_detection_targets
from maskgd.metrics import image_successes
from maskgd.models.turns import QuarterTurnEnsemble
from maskgd.pipeline import Pipeline
from maskgd.registry import CHAMPION
from maskgd.serving import log_pipeline_model
from maskgd.tracking import (
    GRASP,
    GRASP_WHOLE_IMAGE,
    PIPELINE,
    PIPELINE_RGB_ONLY,
    SEGMENTER,
    register_pytorch_model,
    use_store,
)
from test_predict import VIEW, ForegroundSegmenter

BINS = 19
ALL = (SEGMENTER, GRASP, GRASP_WHOLE_IMAGE, PIPELINE, PIPELINE_RGB_ONLY)


class PrincipalAxisDetector(nn.Module):
    """A stand-in detector with a known answer, in torchvision's output format: the principal-axis
    grasp of what is not white in the view (the object, once whitened; the whole table, if not)."""

    def __init__(self, opening: float) -> None:
        super().__init__()
        self.opening = opening

    def forward(self, images: list[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
        detections = []
        for image in images:
            grasp = principal_axis_grasp((image < 0.98).any(0).numpy(), opening=self.opening)
            labels, boxes = to_detection_targets(as_array([grasp]), BINS)
            detections.append(
                {"boxes": torch.from_numpy(boxes).float(), "labels": torch.from_numpy(labels), "scores": torch.ones(1)}
            )
        return detections


def register_champions(root, segmenter, detector, whole_image) -> None:
    """Each model the evaluate stage promotes, registered once and made champion."""
    client = use_store(root)
    with mlflow.start_run() as run:
        log_pipeline_model(Pipeline(segmenter, detector, VIEW, BINS), PIPELINE)
        log_pipeline_model(Pipeline.whole_image(whole_image, VIEW, BINS), PIPELINE_RGB_ONLY)
    for model, name in ((segmenter, SEGMENTER), (detector, GRASP), (whole_image, GRASP_WHOLE_IMAGE)):
        register_pytorch_model(root, run.info.run_id, model, name)
    for name in ALL:
        client.set_registered_model_alias(name, CHAMPION, "1")


def test_each_champion_scores_on_this_split_as_a_trained_version_is_scored(prepared_root, mlflow_root):
    _, views = read_part(prepared_root / "val")
    segmenter, detector, whole_image = ForegroundSegmenter(), PrincipalAxisDetector(20.0), PrincipalAxisDetector(30.0)
    register_champions(mlflow_root, segmenter, detector, whole_image)
    # The stage models are scored with the stage's looks (two quarter turns here); the pipelines as registered.
    settings = Pipeline(segmenter, detector, VIEW, BINS, turns=2)

    scores = score_champions(ALL, settings, [views], mlflow_root)

    # What the evaluate stage's rows give the same models on the same views.
    part = predicted_part(views, segmenter)
    methods = Methods(BINS, settings.detect, QuarterTurnEnsemble(whole_image, 2, BINS))
    rows = {
        row: round(float(np.mean(image_successes(grasps, part["truths"]))), 4)
        for row, grasps in methods.predict_all(part, ["maskgd", "whole_image"]).items()
    }
    assert rows["maskgd"] != rows["whole_image"]  # the check below tells the detectors apart
    assert scores[SEGMENTER] == round(float(np.mean(view_ious(part))), 4) > 0.5
    assert (scores[GRASP], scores[GRASP_WHOLE_IMAGE]) == (rows["maskgd"], rows["whole_image"])
    assert scores[PIPELINE] == score_pipeline(Pipeline(segmenter, detector, VIEW, BINS), [views])["accuracy"]
    rgb_only = Pipeline.whole_image(whole_image, VIEW, BINS)
    assert scores[PIPELINE_RGB_ONLY] == score_pipeline(rgb_only, [views])["accuracy"]
