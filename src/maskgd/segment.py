"""Stage 1 at inference: the segmenter's input, its masks, and the whitened images stage 2 reads."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import torch

from maskgd.augment import ViewConfig, centre_in_frame, view_image, wider_framing
from maskgd.data.images import write_mask, write_rgb
from maskgd.data.prepared import INDEX, read_index, read_view
from maskgd.masks import (
    MIN_OBJECT_AREA,
    central_object_mask,
    central_square,
    distances_to,
    mask_iou,
    object_masks,
    table_colour_distance,
    target_mask,
    whiten,
)
from maskgd.models import to_tensor
from maskgd.models.segmenter import HEIGHT_INPUTS, TABLE_INPUTS, Segmenter
from maskgd.table import table_height

# Height above the table that the height channel's 1.0 stands for (taller is clipped).
HEIGHT_SCALE_M = 0.1


def height_channel(depth: np.ndarray) -> np.ndarray:
    """Height above the fitted table surface, ``depth`` in metres, scaled by :data:`HEIGHT_SCALE_M` and
    clipped to -1..1 (float32). Relative to the table, it does not depend on how far the camera is."""
    return np.clip(table_height(depth) / HEIGHT_SCALE_M, -1.0, 1.0).astype(np.float32)


# The table channel's 1.0: a colour this many times farther from the table's colours than their own reach.
TABLE_CONTRAST_CAP = 8.0
# Lab units below which the table's reach is not taken smaller (a flat, noiseless table has none).
MIN_TABLE_REACH = 1.0


def table_channel(image: np.ndarray) -> np.ndarray:
    """How far each pixel's colour is from the table's, the table being the view's outer band
    (:func:`maskgd.masks.table_colour_distance`), in units of the table's own reach and scaled so that
    :data:`TABLE_CONTRAST_CAP` of them is 1.0 (float32, 0-1): relative to the view's own table, so that
    it does not depend on what the table looks like."""
    distance, reach = table_colour_distance(image, ~central_square(image.shape[:2]))
    contrast = np.clip(distance / max(reach, MIN_TABLE_REACH), 0.0, TABLE_CONTRAST_CAP) / TABLE_CONTRAST_CAP
    return contrast.astype(np.float32)


def segmenter_inputs(model: torch.nn.Module) -> str:
    """What ``model`` reads: ``rgb``, ``rgbh`` or ``rgbht`` (a segmenter without a config reads RGB)."""
    return getattr(getattr(model, "config", None), "inputs", "rgb")


def reads_height(model: torch.nn.Module) -> bool:
    """Whether ``model`` takes the height channel."""
    return segmenter_inputs(model) in HEIGHT_INPUTS


def reads_without_depth(model: torch.nn.Module) -> bool:
    """Whether ``model`` was made to read a view without depth: a colour-only one, or a height-reading
    one trained on views with a blank height channel too (``height_dropout``)."""
    return not reads_height(model) or model.config.height_dropout > 0


def segmenter_input(model: torch.nn.Module, image: np.ndarray, depth: np.ndarray | None) -> torch.Tensor:
    """The ``(C, H, W)`` tensor ``model`` reads for a view: its colours, the height channel where the
    model takes it, from the view's depth, and the table channel where it takes that (``rgbht``).
    Without depth a height-reading model is refused, unless it was trained on blank height channels
    too (zeros: a flat table)."""
    colours = to_tensor(image)
    if not reads_height(model):
        return colours
    if depth is None:
        if not reads_without_depth(model):
            raise ValueError("this segmenter reads height above the table: it needs the depth image")
        height = torch.zeros((1, *colours.shape[1:]))
    else:
        height = torch.from_numpy(height_channel(depth))[None]
    channels = [colours, height]
    if segmenter_inputs(model) in TABLE_INPUTS:
        channels.append(torch.from_numpy(table_channel(image))[None])
    return torch.cat(channels)


@torch.no_grad()
def predict_masks(
    model: Segmenter,
    images: list[np.ndarray],
    depths: list[np.ndarray | None] | None = None,
    batch_size: int = 16,
    colour_only: bool = False,
) -> list[np.ndarray]:
    """Boolean masks for uint8 views of one size (with their depth, for a model that reads height),
    ``batch_size`` at a time. ``colour_only``: masks from the colours alone, a colour camera's (no
    depth read): a segmenter that needs the height channel gives way to GrabCut on the view's middle
    (:func:`maskgd.masks.central_object_mask`), which finds new objects far better than the segmenter
    given a blank height channel (``docs/predict.md``)."""
    if colour_only:
        if not reads_without_depth(model):
            return [central_object_mask(image) for image in images]
        depths = None
    model.eval()
    depths = depths if depths is not None else [None] * len(images)
    masks = []
    for start in range(0, len(images), batch_size):
        pairs = zip(images[start : start + batch_size], depths[start : start + batch_size], strict=True)
        batch = torch.stack([segmenter_input(model, image, depth) for image, depth in pairs])
        masks.extend(model.predict_masks(batch).numpy())
    return masks


def framed_again(
    model: Segmenter,
    rgb: np.ndarray,
    depth: np.ndarray | None,
    config: ViewConfig,
    box: tuple[int, int, int],
    view_mask: np.ndarray,
    colour_only: bool = False,
    min_area: int = MIN_OBJECT_AREA,
) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int]] | None:
    """A target larger than the training views' objects, seen again at their scale: where
    :func:`~maskgd.augment.wider_framing` frames the object of ``view_mask`` (in the view of the frame
    ``rgb`` cut from ``box``) wider, that view, the mask of the object the segmenter finds in it nearest
    the target's centre, and its square of the frame; None where the view stays (or the new view shows
    no object)."""
    framing = wider_framing(box, view_mask, config, rgb.shape[:2])
    if framing is None:
        return None
    image, view_depth, framing = view_image(rgb, depth, config, framing)
    objects = object_masks(predict_masks(model, [image], [view_depth], colour_only=colour_only)[0], min_area)
    if not objects:
        return None
    centre_x, centre_y = centre_in_frame(view_mask, box, config.size)
    new_left, new_top, new_side = framing
    x, y = ((c - start) * config.size / new_side - 0.5 for c, start in ((centre_x, new_left), (centre_y, new_top)))
    return image, objects[int(np.argmin(distances_to(objects, x, y)))], framing


def segment_part(model: Segmenter, part_dir: Path, out_dir: Path, batch_size: int = 16) -> dict:
    """Whiten every view of a prepared part as the deployed pipeline whitens a view of one object (the
    object its predicted mask finds nearest the view's middle, :func:`maskgd.masks.target_mask`); write the whitened
    images, the predicted masks and the part's index under ``out_dir``. Returns the masks' IoU against the
    part's own masks."""
    records = read_index(part_dir)
    ious = []
    for start in range(0, len(records), 256):  # bounded memory on large parts
        chunk = records[start : start + 256]
        views = [read_view(part_dir, record) for record in chunk]
        predicted = predict_masks(model, [view.image for view in views], [view.depth for view in views], batch_size)
        for record, view, mask in zip(chunk, views, predicted, strict=True):
            write_rgb(out_dir / "images" / f"{record.key}.png", whiten(view.image, target_mask(mask)))
            write_mask(out_dir / "masks" / f"{record.key}.png", mask)
            ious.append(mask_iou(mask, view.mask))
    out_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy2(Path(part_dir) / INDEX, out_dir / INDEX)
    return {"views": len(records), "mean_iou": round(float(np.mean(ious)), 4) if ious else None}
