"""Stage 2's training: the grasp DataModule and the detector LightningModule.

What the detector sees is chosen by ``whitening``: ``labels`` (views whitened with their labelled
masks), ``predicted`` (whitened by the trained segmenter, what Mask-GD sees at test time) or
``none`` (the original image: the whole-image baseline).
"""

from __future__ import annotations

import math
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from maskgd.augment import AppearanceChanges, AppearanceConfig
from maskgd.data.images import read_mask, read_rgb
from maskgd.data.prepared import read_index
from maskgd.grasp import Grasp, as_array, to_detection_targets
from maskgd.masks import target_mask, whiten
from maskgd.metrics import top1_jaccards, top1_successes
from maskgd.models.detector import DetectorConfig, build_detector, top1
from maskgd.overlays import draw_grasps
from maskgd.training.run import adamw, log_epoch_overlay, set_appearance_epoch, to_uint8_image

WHITENING = ("labels", "predicted", "none")


def variant_whitening(variant: str, whiten_training_with: str) -> tuple[str, str]:
    """The whitening of the views each detector the stages train learns on and is validated on:
    Mask-GD's (``maskgd``) trains on ``whiten_training_with`` and is validated on the segmenter's
    whitening, as it runs at test time; the whole-image baseline (``whole_image``) sees both as they are."""
    return {"maskgd": (whiten_training_with, "predicted"), "whole_image": ("none", "none")}[variant]


TRAINABLE = ("all", "heads", "none")


def training_epochs(trainable: str, max_epochs: int, freeze_epochs: int, fine_tuning: bool) -> tuple[int, int]:
    """The epochs a detector trains and, of them, those its backbone stays frozen, for what is
    ``trainable``: ``all`` (the backbone thaws after ``freeze_epochs``), ``heads`` (the backbone frozen
    throughout) or ``none`` (no epoch: a fine-tuning's parent as it is, still validated and registered)."""
    if trainable not in TRAINABLE:
        raise ValueError(f"trainable must be one of {TRAINABLE}, got {trainable!r}")
    if trainable == "none":
        if not fine_tuning:
            raise ValueError("trainable: none keeps a parent's weights, so it needs init_from (not none)")
        return 0, 0
    return max_epochs, max_epochs if trainable == "heads" else freeze_epochs


class GraspViews(Dataset):
    """A part's views as detector inputs (0-1 float tensors) and targets (angle labels, boxes).

    ``images`` holds the views as the detector sees them: whitened by ``whitening``'s mask (the
    labelled one, or the segment stage's as Mask-GD whitens at test time), or as they are. With
    ``appearance`` (training views), each view is changed in look as it is read, before it is
    whitened, so that what lies off the object stays pure white as the segmenter leaves it."""

    def __init__(
        self,
        prepared_part: Path,
        segmented_part: Path | None,
        whitening: str,
        bins: int,
        appearance: AppearanceConfig | None = None,
        seed: int = 0,
    ) -> None:
        if whitening not in WHITENING:
            raise ValueError(f"whitening must be one of {WHITENING}, got {whitening!r}")
        if whitening == "predicted" and segmented_part is None:
            raise ValueError("predicted whitening needs the segment stage's output")
        self.records = read_index(prepared_part)
        sources = [read_rgb(prepared_part / "images" / f"{record.key}.png") for record in self.records]
        if whitening == "labels":
            keeps = [read_mask(prepared_part / "masks" / f"{record.key}.png") for record in self.records]
        elif whitening == "predicted":  # the object the segment stage whitened: its mask's central one
            keeps = [target_mask(read_mask(segmented_part / "masks" / f"{r.key}.png")) for r in self.records]
        else:
            keeps = [None] * len(sources)
        self.appearance = AppearanceChanges(appearance, seed)
        self.sources, self.keeps = (sources, keeps) if self.appearance else (None, None)
        images = [image if keep is None else whiten(image, keep) for image, keep in zip(sources, keeps, strict=True)]
        self.images = torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).contiguous()
        self.grasps = [record.grasp_list for record in self.records]
        self.bins = bins

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, dict[str, torch.Tensor], int]:
        labels, boxes = to_detection_targets(as_array(self.grasps[index]), self.bins)
        target = {"boxes": torch.from_numpy(boxes).float(), "labels": torch.from_numpy(labels)}
        image = self.images[index]
        if self.appearance:
            changed, keep = self.appearance(self.sources[index], index), self.keeps[index]
            image = torch.from_numpy(changed if keep is None else whiten(changed, keep)).permute(2, 0, 1)
        return image.float() / 255.0, target, index


def collate(batch):
    images, targets, indices = zip(*batch, strict=True)
    return list(images), list(targets), list(indices)


class GraspDataModule(L.LightningDataModule):
    def __init__(
        self,
        prepared_dir: Path,
        segmented_dir: Path | None,
        train_whitening: str,
        val_whitening: str,
        bins: int,
        batch_size: int = 4,
        num_workers: int = 0,
        appearance: AppearanceConfig | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.prepared_dir, self.segmented_dir = Path(prepared_dir), segmented_dir and Path(segmented_dir)
        self.train_whitening, self.val_whitening = train_whitening, val_whitening
        self.bins, self.batch_size, self.num_workers = bins, batch_size, num_workers
        self.appearance, self.seed = appearance, seed

    def _part(self, name: str, whitening: str, appearance: AppearanceConfig | None = None) -> GraspViews:
        segmented = self.segmented_dir / name if self.segmented_dir is not None else None
        return GraspViews(self.prepared_dir / name, segmented, whitening, self.bins, appearance, self.seed)

    def setup(self, stage: str | None = None) -> None:
        self.train_set = self._part("train", self.train_whitening, self.appearance)
        self.val_set = self._part("val", self.val_whitening)

    def train_dataloader(self) -> DataLoader:
        return DataLoader(
            self.train_set,
            self.batch_size,
            shuffle=True,
            num_workers=self.num_workers,
            collate_fn=collate,
            drop_last=True,
        )

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_set, self.batch_size, num_workers=self.num_workers, collate_fn=collate)


#: The validation figure that chooses the epoch a training keeps (:func:`validation_figures`).
MONITOR = "val/accuracy_then_jaccard"


def validation_figures(jaccards: np.ndarray) -> dict[str, float]:
    """A detector's validation figures from each view's top-1 Jaccard (:func:`maskgd.metrics.top1_jaccards`):
    ``val/accuracy``, ``val/top1_jaccard`` (their mean) and :data:`MONITOR`, the accuracy with its ties
    broken by that mean. On a few validation views epochs tie (one view is 1/n of the accuracy) and which
    of them was kept moved held-out frames by several; the Jaccard term, under 1/n, never outweighs a view."""
    accuracy = float(np.mean(top1_successes(jaccards))) if len(jaccards) else 0.0
    nearness = float(np.mean(jaccards)) if len(jaccards) else 0.0
    return {"val/accuracy": accuracy, "val/top1_jaccard": nearness, MONITOR: accuracy + nearness / (len(jaccards) + 1)}


class GraspLitModule(L.LightningModule):
    """Loss: torchvision's RPN and box losses (the paper's L_gpn + L_gcr), weighted; validation:
    top-1 rectangle-metric accuracy, and :data:`MONITOR`, the figure that chooses the epoch kept.
    ``view``: the fields of the :class:`~maskgd.augment.ViewConfig` the training views were made with,
    kept in the checkpoint for :class:`maskgd.Pipeline`; ``initial_weights=False`` skips the pretrained
    weights when a checkpoint's follow."""

    def __init__(
        self,
        model: dict,
        view: dict | None = None,
        lr: float = 3e-4,
        weight_decay: float = 1e-4,
        optimizer: str = "adamw",
        warmup_steps: int = 50,
        loss_weights: dict[str, float] | None = None,
        overlay_samples: int = 8,
        initial_weights: bool = True,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["initial_weights"])
        self.config = DetectorConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in model.items()})
        self.model = build_detector(self.config, initial_weights)
        self.loss_weights = {
            "loss_objectness": 1.0,
            "loss_rpn_box_reg": 1.0,
            "loss_classifier": 1.0,
            "loss_box_reg": 1.0,
        } | (loss_weights or {})
        self._jaccards: list[float] = []

    @classmethod
    def from_settings(cls, settings: dict, view: dict | None = None) -> GraspLitModule:
        """A module from one mapping of training settings, which must hold ``model``, ``lr``,
        ``weight_decay``, ``optimizer``, ``warmup_steps`` and ``loss_weights`` (other keys, such as the
        trainer's, are not its own): how the train_grasp stage and the benchmarks build it from their
        parameters."""
        own = ("model", "lr", "weight_decay", "optimizer", "warmup_steps", "loss_weights")
        return cls(view=view, **{key: settings[key] for key in own})

    def forward(self, images: list[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
        return self.model(images)

    def on_train_epoch_start(self) -> None:
        set_appearance_epoch(self)

    def training_step(self, batch, batch_index: int) -> torch.Tensor:
        images, targets, _ = batch
        losses = self.model(images, targets)
        loss = sum(self.loss_weights[name] * value for name, value in losses.items())
        if not torch.isfinite(loss):
            raise FloatingPointError(f"non-finite training loss {loss.item()} at step {self.global_step}: {losses}")
        self.log_dict({f"train/{name}": value for name, value in losses.items()}, batch_size=len(images))
        self.log("train/loss", loss, prog_bar=True, on_step=True, on_epoch=True, batch_size=len(images))
        return loss

    def predict_top1(self, images: list[torch.Tensor]) -> list[Grasp | None]:
        return top1(self.model(images), self.config.angle_bins)

    def validation_step(self, batch, batch_index: int) -> None:
        images, _, indices = batch
        predictions = self.predict_top1(images)
        truths = [self.trainer.datamodule.val_set.grasps[i] for i in indices]
        self._jaccards.extend(top1_jaccards(predictions, truths).tolist())
        if batch_index == 0:
            self._overlay = (images[: self.hparams.overlay_samples], predictions, truths)

    def on_validation_epoch_end(self) -> None:
        # Every rank's views (under DDP; one device's as they are), so that the figures and the tie-break
        # within them are the whole validation set's, not a mean over ranks of each one's.
        jaccards = self.all_gather(torch.tensor(self._jaccards, dtype=torch.float64)).flatten()
        self._jaccards.clear()
        figures = validation_figures(jaccards.cpu().numpy())
        # Equal on every rank already, yet synced: Lightning warns of an epoch figure logged unsynced under
        # DDP, and the reduce is of three numbers an epoch.
        self.log("val/accuracy", figures.pop("val/accuracy"), prog_bar=True, sync_dist=True)
        self.log_dict(figures, sync_dist=True)
        images, predictions, truths = self._overlay
        log_epoch_overlay(
            self,
            lambda: np.concatenate(
                [
                    draw_grasps(
                        draw_grasps(to_uint8_image(image), truth, dim=True), [prediction] if prediction else [], 2
                    )
                    for image, prediction, truth in zip(images, predictions, truths, strict=False)
                ],
                axis=1,
            ),
        )

    def configure_optimizers(self):
        # Every parameter, frozen ones too: a part frozen for the first epochs (FreezeFirstEpochs)
        # follows the schedule when it thaws.
        parameters = list(self.parameters())
        if self.hparams.optimizer == "sgd":
            optimizer = torch.optim.SGD(
                parameters, lr=self.hparams.lr, momentum=0.9, weight_decay=self.hparams.weight_decay
            )
        else:
            optimizer = adamw(parameters, self.hparams.lr, self.hparams.weight_decay)
        total = max(1, int(self.trainer.estimated_stepping_batches))
        warmup = min(self.hparams.warmup_steps, total // 2)

        def factor(step: int) -> float:  # linear warm-up, then cosine decay to zero
            if step < warmup:
                return (step + 1) / warmup
            return 0.5 * (1 + math.cos(math.pi * (step - warmup) / max(1, total - warmup)))

        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
