"""Stage 1 at inference: masks from the trained segmenter, and the whitened images stage 2 reads."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import torch

from maskgd.data.images import write_mask, write_rgb
from maskgd.data.prepared import INDEX, read_index, read_view
from maskgd.masks import mask_iou, whiten
from maskgd.models.segmenter import Segmenter


@torch.no_grad()
def predict_masks(model: Segmenter, images: list[np.ndarray], batch_size: int = 16) -> list[np.ndarray]:
    """Boolean masks for uint8 images of one size, ``batch_size`` at a time."""
    model.eval()
    masks = []
    for start in range(0, len(images), batch_size):
        batch = torch.from_numpy(np.stack(images[start : start + batch_size])).permute(0, 3, 1, 2).float() / 255.0
        masks.extend(model.predict_masks(batch).numpy())
    return masks


def segment_part(model: Segmenter, part_dir: Path, out_dir: Path, batch_size: int = 16) -> dict:
    """Whiten every view of a prepared part with its predicted mask; write the whitened images,
    the predicted masks and the part's index under ``out_dir``. Returns the masks' IoU against the
    part's own masks."""
    records = read_index(part_dir)
    ious = []
    for start in range(0, len(records), 256):  # bounded memory on large parts
        chunk = records[start : start + 256]
        views = [read_view(part_dir, record) for record in chunk]
        predicted = predict_masks(model, [view.image for view in views], batch_size)
        for record, view, mask in zip(chunk, views, predicted, strict=True):
            write_rgb(out_dir / "images" / f"{record.key}.png", whiten(view.image, mask))
            write_mask(out_dir / "masks" / f"{record.key}.png", mask)
            ious.append(mask_iou(mask, view.mask))
    out_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy2(Path(part_dir) / INDEX, out_dir / INDEX)
    return {"views": len(records), "mean_iou": round(float(np.mean(ious)), 4) if ious else None}
