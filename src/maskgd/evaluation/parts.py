"""The parts the methods are scored on, each a dict of per-view lists: ``truths`` (each view's labelled
grasps), ``images``, ``depths``, ``true_masks`` and ``true_whitened`` (the views whitened with them),
and, where the segmenter's masks are known, ``predicted_masks`` and ``whitened``. A prepared test part
adds its ``records``, the real frames their ``object_ids`` and ``sample_ids``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from maskgd.augment import View, ViewConfig, make_view
from maskgd.data import read_dataset
from maskgd.data.images import read_mask, read_rgb
from maskgd.data.prepared import PreparedRecord, read_index, read_view
from maskgd.masks import mask_iou, whiten
from maskgd.models.segmenter import Segmenter
from maskgd.segment import predict_masks


def read_part(part_dir: Path) -> tuple[list[PreparedRecord], list[View]]:
    """A prepared part's records and their views."""
    records = read_index(part_dir)
    return records, [read_view(part_dir, record) for record in records]


def view_part(
    views: Sequence[View],
    predicted_masks: Sequence[np.ndarray] | None = None,
    whitened: Sequence[np.ndarray] | None = None,
) -> dict[str, list]:
    """A part of ``views``; given the segmenter's ``predicted_masks``, the views whitened with them too
    (``whitened``: as the segment stage wrote them; else whitened here)."""
    part = {
        "truths": [v.grasps for v in views],
        "images": [v.image for v in views],
        "depths": [v.depth for v in views],
        "true_masks": [v.mask for v in views],
        "true_whitened": [whiten(v.image, v.mask) for v in views],
    }
    if predicted_masks is not None:
        if whitened is None:
            whitened = [whiten(v.image, mask) for v, mask in zip(views, predicted_masks, strict=True)]
        part |= {"predicted_masks": list(predicted_masks), "whitened": list(whitened)}
    return part


def predicted_part(views: Sequence[View], segmenter: Segmenter) -> dict[str, list]:
    """A part of ``views`` with the segmenter's masks predicted here."""
    return view_part(views, predict_masks(segmenter, [v.image for v in views], [v.depth for v in views]))


def load_part(prepared: Path, segmented: Path, part: str) -> dict[str, list]:
    """The prepared part ``part`` with the masks and whitened views the segment stage wrote for it."""
    records, views = read_part(prepared / part)
    masks = [read_mask(segmented / part / "masks" / f"{r.key}.png") for r in records]
    whitened = [read_rgb(segmented / part / "images" / f"{r.key}.png") for r in records]
    return view_part(views, masks, whitened) | {"records": records}


def load_real_frames(
    path: Path, dataset_format: str, crop: int | None, view: ViewConfig, segmenter: Segmenter
) -> dict[str, list]:
    """Real frames (a dataset at ``path`` with true masks) as a test part: each frame framed by its
    centred ``crop`` square (the side that shows what the training crop showed), its true mask and
    grasps carried into the view, the segmenter's mask predicted here."""
    dataset = read_dataset(path, dataset_format)
    framing = replace(view, crop=crop)
    samples = [s for s in dataset if s.mask is not None]
    views = [make_view(s.rgb, s.depth, s.mask, s.grasps, framing) for s in samples]
    return predicted_part(views, segmenter) | {
        "object_ids": [s.object_id for s in samples],
        "sample_ids": [s.sample_id for s in samples],
    }


def view_ious(part: dict[str, list]) -> list[float]:
    """Each view's IoU of the segmenter's mask with the true one."""
    return [mask_iou(a, b) for a, b in zip(part["predicted_masks"], part["true_masks"], strict=True)]
