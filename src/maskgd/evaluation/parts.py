"""The parts the methods are scored on, each a dict of per-view lists: ``truths`` (each view's labelled
grasps), ``images``, ``depths``, where the views have true masks ``true_masks`` and ``true_whitened``
(the views whitened with them), and, where the segmenter's masks are known, ``predicted_masks``,
``target_masks`` (the object each finds nearest the view's middle, the one the deployed pipeline grasps:
:func:`maskgd.masks.target_mask`) and ``whitened`` (the views whitened with those). A prepared test
part adds its ``records``, a set of real frames its ``object_ids``, ``sample_ids`` and the frames it
``skipped``; given a height-reading segmenter, ``whitened_without_depth``: the views whitened as they
would be for a colour camera (GrabCut on the view's middle in the segmenter's place). In a set of
real frames a target larger than the training views' objects is whitened in a wider view of its
frame, as the deployed pipeline sees it, and ``whitened_squares`` (``whitened_without_depth_squares``)
say which square of the view each whitened view shows (:func:`framed_again_part`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from maskgd.augment import View, ViewConfig, crop_box, make_view
from maskgd.data import DatasetError, read_dataset
from maskgd.data.grouping import group_objects
from maskgd.data.images import read_mask, read_rgb
from maskgd.data.prepared import PreparedRecord, read_index, read_view
from maskgd.masks import mask_iou, target_mask, whiten
from maskgd.models.segmenter import Segmenter
from maskgd.segment import framed_again, predict_masks, reads_height


def read_part(part_dir: Path) -> tuple[list[PreparedRecord], list[View]]:
    """A prepared part's records and their views."""
    records = read_index(part_dir)
    return records, [read_view(part_dir, record) for record in records]


def view_part(
    views: Sequence[View],
    predicted_masks: Sequence[np.ndarray] | None = None,
    whitened: Sequence[np.ndarray] | None = None,
) -> dict[str, list]:
    """A part of ``views`` (with their true masks where every view has one); given the segmenter's
    ``predicted_masks``, the objects the pipeline would grasp in them and the views whitened with
    those (``whitened``: as the segment stage wrote them; else whitened here)."""
    part = {
        "truths": [v.grasps for v in views],
        "images": [v.image for v in views],
        "depths": [v.depth for v in views],
    }
    if all(v.mask is not None for v in views):
        part |= {"true_masks": [v.mask for v in views], "true_whitened": [whiten(v.image, v.mask) for v in views]}
    if predicted_masks is not None:
        targets = [target_mask(mask) for mask in predicted_masks]
        if whitened is None:
            whitened = [whiten(v.image, target) for v, target in zip(views, targets, strict=True)]
        part |= {"predicted_masks": list(predicted_masks), "target_masks": targets, "whitened": list(whitened)}
    return part


def predicted_part(views: Sequence[View], segmenter: Segmenter) -> dict[str, list]:
    """A part of ``views`` with the segmenter's masks predicted here."""
    return view_part(views, predict_masks(segmenter, [v.image for v in views], [v.depth for v in views]))


def without_depth(segmenter: Segmenter, images: Sequence[np.ndarray]) -> dict[str, list]:
    """For a height-reading segmenter, ``whitened_without_depth``: ``images`` whitened as for a colour
    camera (:func:`maskgd.segment.predict_masks` with ``colour_only``), with the objects it took
    (``target_masks_without_depth``); nothing for a colour-only segmenter, whose ``whitened`` views are
    these already."""
    if not reads_height(segmenter):
        return {}
    targets = [target_mask(m) for m in predict_masks(segmenter, list(images), colour_only=True)]
    return {
        "target_masks_without_depth": targets,
        "whitened_without_depth": [whiten(i, t) for i, t in zip(images, targets, strict=True)],
    }


def load_part(prepared: Path, segmented: Path, part: str, segmenter: Segmenter | None = None) -> dict[str, list]:
    """The prepared part ``part`` with the masks and whitened views the segment stage wrote for it (and,
    given the stage's ``segmenter``, :func:`without_depth`)."""
    records, views = read_part(prepared / part)
    masks = [read_mask(segmented / part / "masks" / f"{r.key}.png") for r in records]
    whitened = [read_rgb(segmented / part / "images" / f"{r.key}.png") for r in records]
    colour_camera = without_depth(segmenter, [v.image for v in views]) if segmenter is not None else {}
    return view_part(views, masks, whitened) | colour_camera | {"records": records}


@dataclass(frozen=True)
class RealFrameSet:
    """A set of real frames of the zero-shot check, an entry of ``evaluate.real_frames``: its ``name``,
    its folder (``path``) and that folder's reader (``format``), the side of each frame's centred square
    that shows what the training crop showed (``crop``), and for a folder that does not say which object
    a frame shows, a grouping file (``objects``, :mod:`maskgd.data.grouping`) and the ``role`` whose
    frames the set reports (None: every frame)."""

    name: str
    path: Path
    format: str
    crop: int | None
    objects: Path | None = None
    role: str | None = None


def real_frame_sets(entries: Sequence[dict] | None, root: Path = Path()) -> list[RealFrameSet]:
    """The sets ``evaluate.real_frames`` names (None: none), their relative paths taken from ``root``
    (the project the stage runs in); names must differ, each names a block of the metrics, and a
    ``role`` comes with the grouping file that gives it."""
    sets = [
        RealFrameSet(
            name=entry["name"],
            path=root / Path(entry["path"]).expanduser(),
            format=entry["format"],
            crop=entry["crop"],
            objects=None if entry.get("objects") is None else root / Path(entry["objects"]).expanduser(),
            role=entry.get("role"),
        )
        for entry in entries or []
    ]
    names = [frames.name for frames in sets]
    if len(set(names)) != len(names):
        raise ValueError(f"evaluate.real_frames: the sets' names must differ, got {names}")
    for frames in sets:
        if frames.role is not None and frames.objects is None:
            raise ValueError(
                f"evaluate.real_frames: {frames.name}: a role needs the grouping file (objects) that gives it"
            )
    return sets


def load_real_frames(frames: RealFrameSet, view: ViewConfig, segmenter: Segmenter) -> dict[str, list]:
    """A set of real frames as a test part: each frame framed by the set's centred crop, its grasps
    (and true mask) carried into the view, the segmenter's mask predicted here, its object id from the
    reader or the set's grouping file. A set whose reader finds masks is scored with them; one without
    (Cornell's official frames) has no ``true_masks``. A frame that cannot be used (its reader's skips,
    a file that does not decode, no mask in a set with masks, no depth where the models read it) is
    in ``skipped``, with the reason."""
    dataset = read_dataset(frames.path, frames.format)
    if frames.objects is not None:
        dataset = group_objects(dataset, frames.objects, frames.role)
    with_masks = any(entry.mask_path is not None for entry in dataset.entries)
    needs_depth = view.input == "rgd" or reads_height(segmenter)
    framing = replace(view, crop=frames.crop)
    samples, views = [], []
    for entry in dataset.entries:
        try:
            sample = dataset.load(entry)
            if with_masks and sample.mask is None:
                raise DatasetError(f"{entry.rgb_path}: no mask, in a set scored with its true masks")
            if needs_depth and sample.depth is None:
                raise DatasetError(f"{entry.rgb_path}: no depth image, which the models read")
        except DatasetError as error:
            dataset.skip(entry.rgb_path, error, strict=False)
            continue
        samples.append(sample)
        views.append(make_view(sample.rgb, sample.depth, sample.mask, sample.grasps, framing))
    part = predicted_part(views, segmenter) | without_depth(segmenter, [v.image for v in views])
    for inputs, targets, colour_only in (
        ("whitened", "target_masks", False),
        ("whitened_without_depth", "target_masks_without_depth", True),
    ):
        if inputs in part:
            part |= framed_again_part(segmenter, samples, framing, part[targets], part[inputs], inputs, colour_only)
    return part | {
        "object_ids": [s.object_id for s in samples],
        "sample_ids": [s.sample_id for s in samples],
        "skipped": list(dataset.skipped),
    }


def framed_again_part(
    segmenter: Segmenter,
    samples: Sequence,
    framing: ViewConfig,
    targets: Sequence[np.ndarray],
    whitened: Sequence[np.ndarray],
    inputs: str,
    colour_only: bool = False,
) -> dict[str, list]:
    """``inputs`` (views whitened with ``targets``, each the view of a sample's frame as ``framing``
    cuts it) as the deployed pipeline whitens them: a target larger than the training views' objects
    in a wider view of its frame (:func:`maskgd.segment.framed_again`), with ``<inputs>_squares``, the
    square of the view (in its pixels) each whitened view shows (None: the view itself)."""
    views, squares = [], []
    for sample, target, view in zip(samples, targets, whitened, strict=True):
        box = crop_box(sample.rgb.shape[:2], framing.crop)
        again = framed_again(segmenter, sample.rgb, sample.depth, framing, box, target, colour_only)
        if again is None:
            views.append(view)
            squares.append(None)
            continue
        image, mask, (left, top, side) = again
        scale = framing.size / box[2]
        views.append(whiten(image, mask))
        squares.append(((left - box[0]) * scale, (top - box[1]) * scale, side * scale))
    return {inputs: views, f"{inputs}_squares": squares}


def view_ious(part: dict[str, list]) -> list[float]:
    """Each view's IoU of the segmenter's mask with the true one."""
    return [mask_iou(a, b) for a, b in zip(part["predicted_masks"], part["true_masks"], strict=True)]


def mask_area_fraction(masks: Sequence[np.ndarray]) -> float | None:
    """The mean share of its view a mask covers, to 4 decimals (None for no masks): a mask that
    swallows the table shows here where there is no true mask to compare with."""
    return round(float(np.mean([mask.mean() for mask in masks])), 4) if len(masks) else None
