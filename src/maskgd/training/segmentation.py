"""Stage 1's training: the segmentation DataModule and the U-Net++ LightningModule."""

from __future__ import annotations

import zlib
from pathlib import Path

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, Dataset

from maskgd.augment import AppearanceChanges, AppearanceConfig
from maskgd.data.prepared import read_index, read_view
from maskgd.models.segmenter import HEIGHT_INPUTS, TABLE_INPUTS, Segmenter, SegmenterConfig
from maskgd.overlays import mask_overlay
from maskgd.segment import height_channel, table_channel
from maskgd.training.run import adamw, log_epoch_overlay, set_appearance_epoch, to_uint8_image


class MaskDataset(Dataset):
    """A prepared part's images and masks, decoded once and held in memory (they are small views).

    With ``appearance``, every image is changed in look (not in geometry) as it is read
    (:class:`~maskgd.augment.AppearanceChanges`, its epoch set by the module). ``inputs="rgbh"`` adds
    the height channel, computed once from each view's depth; with ``height_dropout`` that share of
    the views, drawn anew each epoch, reads a blank height channel (zeros: what the segmenter is given
    for a view without depth), so that one segmenter also serves a camera without depth. ``rgbht`` adds
    the table channel too, computed once from each view as it was prepared (a change of look moves the
    table's colours and the object's alike).
    """

    def __init__(
        self,
        part_dir: Path,
        appearance: AppearanceConfig | None = None,
        seed: int = 0,
        inputs: str = "rgb",
        height_dropout: float = 0.0,
    ) -> None:
        records = read_index(part_dir)
        views = [read_view(part_dir, record) for record in records]
        self.keys = [record.key for record in records]
        self.images = torch.from_numpy(np.stack([v.image for v in views])).permute(0, 3, 1, 2).contiguous()
        self.masks = torch.from_numpy(np.stack([v.mask for v in views]))[:, None]
        self.heights = self.tables = None
        if inputs in HEIGHT_INPUTS:
            missing = [record.key for record, view in zip(records, views, strict=True) if view.depth is None]
            if missing:
                raise ValueError(f"{part_dir}: views without depth ({', '.join(missing[:3])}, ...) for {inputs} input")
            self.heights = torch.from_numpy(np.stack([height_channel(v.depth) for v in views]))[:, None]
        if inputs in TABLE_INPUTS:
            self.tables = torch.from_numpy(np.stack([table_channel(v.image) for v in views]))[:, None]
        self.appearance = AppearanceChanges(appearance, seed)
        if not 0.0 <= height_dropout <= 1.0:
            raise ValueError(f"height_dropout is a share of the views, 0-1: got {height_dropout}")
        self.height_dropout = height_dropout

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        image = self.images[index]
        if self.appearance:
            image = torch.from_numpy(self.appearance(image.permute(1, 2, 0).numpy(), index)).permute(2, 0, 1)
        image = image.float() / 255.0
        if self.heights is not None:
            height = torch.zeros_like(self.heights[index]) if self._height_dropped(index) else self.heights[index]
            image = torch.cat([image, height])
        if self.tables is not None:
            image = torch.cat([image, self.tables[index]])
        return image, self.masks[index].float()

    def _height_dropped(self, index: int) -> bool:
        """Whether view ``index`` reads a blank height channel this epoch, seeded by ``(seed, epoch,
        index)`` as the appearance changes are (their seed and epoch)."""
        if not self.height_dropout:
            return False
        seed, epoch = self.appearance.seed, self.appearance.epoch
        draw = zlib.crc32(f"{seed}:{epoch}:{index}:height".encode()) / 2**32
        return draw < self.height_dropout


class SegmentationDataModule(L.LightningDataModule):
    """Training views (changed in appearance by ``appearance``) and validation views as they are."""

    def __init__(
        self,
        prepared_dir: Path,
        batch_size: int = 16,
        num_workers: int = 0,
        appearance: AppearanceConfig | None = None,
        seed: int = 0,
        inputs: str = "rgb",
        height_dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.prepared_dir = Path(prepared_dir)
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.appearance, self.seed, self.inputs, self.height_dropout = appearance, seed, inputs, height_dropout

    def setup(self, stage: str | None = None) -> None:
        self.train_set = MaskDataset(
            self.prepared_dir / "train", self.appearance, self.seed, self.inputs, self.height_dropout
        )
        self.val_set = MaskDataset(self.prepared_dir / "val", inputs=self.inputs)

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.train_set, self.batch_size, shuffle=True, num_workers=self.num_workers, drop_last=True)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_set, self.batch_size, num_workers=self.num_workers)


def dice_loss(logits: torch.Tensor, targets: torch.Tensor, eps: float = 1.0) -> torch.Tensor:
    probabilities = torch.sigmoid(logits)
    intersection = (probabilities * targets).sum(dim=(1, 2, 3))
    total = probabilities.sum(dim=(1, 2, 3)) + targets.sum(dim=(1, 2, 3))
    return (1 - (2 * intersection + eps) / (total + eps)).mean()


def iou_and_dice(predicted: torch.Tensor, targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-image IoU and Dice of boolean masks ``(B, 1, H, W)`` (1 where both are empty)."""
    predicted, targets = predicted.flatten(1), targets.flatten(1).bool()
    intersection = (predicted & targets).sum(1).float()
    union = (predicted | targets).sum(1).float()
    total = predicted.sum(1).float() + targets.sum(1).float()
    empty = union == 0
    return torch.where(empty, 1.0, intersection / union.clamp(min=1)), torch.where(
        empty, 1.0, 2 * intersection / total.clamp(min=1)
    )


#: The validation figure that chooses the epoch a training keeps: the mean mask IoU.
MONITOR = "val/iou"


class SegmenterLitModule(L.LightningModule):
    """BCE + Dice on every head; IoU and Dice of the thresholded mask on validation.
    ``initial_weights=False`` skips the pretrained weights (``load_from_checkpoint(...,
    initial_weights=False)`` on a machine without them)."""

    def __init__(
        self,
        model: dict,
        lr: float = 3e-3,
        weight_decay: float = 1e-4,
        dice_weight: float = 1.0,
        overlay_samples: int = 8,
        initial_weights: bool = True,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["initial_weights"])
        self.model = Segmenter(SegmenterConfig(**model), initial_weights)
        self._val_scores: list[tuple[torch.Tensor, torch.Tensor]] = []

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.model(images)

    def _loss(self, logits_per_head: list[torch.Tensor], masks: torch.Tensor) -> torch.Tensor:
        losses = [
            F.binary_cross_entropy_with_logits(logits, masks) + self.hparams.dice_weight * dice_loss(logits, masks)
            for logits in logits_per_head
        ]
        return torch.stack(losses).mean()

    def on_train_epoch_start(self) -> None:
        set_appearance_epoch(self)

    def training_step(self, batch, batch_index: int) -> torch.Tensor:
        images, masks = batch
        loss = self._loss(self.model.forward_all(images), masks)
        self.log("train/loss", loss, prog_bar=True, on_step=True, on_epoch=True, batch_size=len(images))
        return loss

    def validation_step(self, batch, batch_index: int) -> None:
        images, masks = batch
        logits_per_head = self.model.forward_all(images)
        self.log("val/loss", self._loss(logits_per_head, masks), on_epoch=True, batch_size=len(images), sync_dist=True)
        self._val_scores.append(iou_and_dice(logits_per_head[-1] > 0, masks))
        if batch_index == 0:
            self._overlay_batch = (
                images[: self.hparams.overlay_samples],
                masks[: self.hparams.overlay_samples],
                logits_per_head[-1][: self.hparams.overlay_samples] > 0,
            )

    def on_validation_epoch_end(self) -> None:
        iou = torch.cat([s[0] for s in self._val_scores]).mean()
        dice = torch.cat([s[1] for s in self._val_scores]).mean()
        self._val_scores.clear()
        self.log_dict({MONITOR: iou, "val/dice": dice}, prog_bar=True, sync_dist=True)
        images, masks, predicted = self._overlay_batch
        log_epoch_overlay(
            self,
            lambda: np.concatenate(
                [
                    mask_overlay(to_uint8_image(image[:3]), true[0].cpu().numpy() > 0, pred[0].cpu().numpy())
                    for image, true, pred in zip(images, masks, predicted, strict=True)
                ],
                axis=1,
            ),
        )

    def configure_optimizers(self):
        optimizer = adamw(self.parameters(), self.hparams.lr, self.hparams.weight_decay)
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=max(1, self.trainer.max_epochs))
        return {"optimizer": optimizer, "lr_scheduler": scheduler}
