"""A segmenter scored by what its masks are for: the grasps Mask-GD's detector finds on the views they
whiten (a callback for the segmenter's training, apart from it so that what loads a segmenter needs no
detector)."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback

from maskgd.data.prepared import read_index, read_view
from maskgd.masks import target_mask, whiten
from maskgd.metrics import image_successes
from maskgd.models.detector import top1_predictions
from maskgd.segment import predict_masks

#: The validation figure a segmenter training monitors with this callback.
GRASP_MONITOR = "val/grasp_accuracy"


class GraspAccuracyOfMasks(Callback):
    """After each validation, logs :data:`GRASP_MONITOR`: ``detector``'s top-1 accuracy on the views
    of ``part_dir`` whitened by the segmenter's masks (each view's largest object, the one the
    pipeline grasps), against the views' grasps. A fine-tuning on a few real frames learns masks an
    automatic labeller drew; where those serve the detector worse than the parent's masks do, the IoU
    against them prefers the worse segmenter, and this figure, what the masks are for, does not."""

    def __init__(self, detector: torch.nn.Module, part_dir: Path, angle_bins: int) -> None:
        self.detector = detector.eval()
        views = [read_view(part_dir, record) for record in read_index(part_dir)]
        self.images, self.depths = [v.image for v in views], [v.depth for v in views]
        self.truths = [v.grasps for v in views]
        self.angle_bins = angle_bins

    @torch.no_grad()
    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        masks = predict_masks(pl_module.model, self.images, self.depths)
        whitened = [whiten(image, target_mask(mask)) for image, mask in zip(self.images, masks, strict=True)]
        hits = image_successes(top1_predictions(self.detector, whitened, self.angle_bins), self.truths)
        pl_module.log(GRASP_MONITOR, float(np.mean(hits)), prog_bar=True)
