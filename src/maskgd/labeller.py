"""Object masks where a dataset has none: an automatic labeller built on OpenCV's GrabCut.

Cornell ships no masks (the paper's authors drew them by hand). What it does ship is enough to
find the object: the empty-table background image, the depth, and the positive grasp rectangles,
which all close across the object. The labeller turns those into GrabCut's initial labels:

* the cue: pixels raised above the table's surface (depth, :mod:`maskgd.table`) or, without depth,
  pixels that differ from the background image, within a margin of the grasps' convex hull;
* certain object: the cue's interior; certain background: beyond a band around its edge, or
  anywhere far from the grasps;
* the band: probable object where the cue (or a weaker hint) says so, probable background elsewhere.

With neither depth nor background, the grasps' region is probable background seeded with the
opening lines as probable object. GrabCut settles the uncertain pixels by colour; morphology
cleans the result; only the connected components that the grasps' opening lines cross are kept.
The confidence is the fraction of grasp opening lines that cross the final mask times its
agreement (IoU) with the cue it started from, so a mask that drifted away from every cue scores
low and is flagged rather than used. A mask that covers more than ``max_area`` of the frame is no
object on a table but the table itself (a wrong surface model marks half the board): its
confidence is 0, however well it agrees with the cue that made it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from maskgd.data.images import write_mask
from maskgd.data.sample import DatasetError, GraspDataset, Sample, SampleEntry
from maskgd.grasp import Grasp, as_array, corners_from_array
from maskgd.masks import grabcut, mask_iou
from maskgd.parallel import map_in_processes
from maskgd.table import table_height

MASK_POLICIES = ("auto", "shipped")


@dataclass(frozen=True)
class LabellerConfig:
    """``height_m``: how far above the table's surface a pixel must be to be the object;
    ``region_margin``: pixels around the grasps' hull that may still be object;
    ``band``: pixels on each side of the cue's edge that GrabCut decides;
    ``work_size``: GrabCut runs on the region scaled so that its longer side is at most this;
    ``max_area``: the largest share of the frame a mask may cover and still be trusted."""

    height_m: float = 0.005
    region_margin: int = 40
    band: int = 4
    grabcut_iterations: int = 3
    work_size: int = 384
    smoothing: int = 5
    max_area: float = 1 / 3


@dataclass(frozen=True)
class MaskLabel:
    mask: np.ndarray
    confidence: float
    cues: tuple[str, ...]


def background_difference(rgb: np.ndarray, background: np.ndarray) -> np.ndarray:
    """A boolean map of pixels that differ from the empty-table image, after matching brightness
    (the background was taken at another moment) and Otsu's threshold."""
    scene = cv2.GaussianBlur(rgb, (5, 5), 0).astype(np.float32)
    empty = cv2.GaussianBlur(background, (5, 5), 0).astype(np.float32)
    gain = np.median(scene, axis=(0, 1)) / np.maximum(np.median(empty, axis=(0, 1)), 1.0)
    distance = np.linalg.norm(scene - empty * gain, axis=-1)
    scaled = np.clip(distance * (255.0 / max(float(distance.max()), 1e-6)), 0, 255).astype(np.uint8)
    threshold, _ = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    # Otsu on a frame that is mostly table can settle in the noise; never below a fixed floor.
    return distance > max(threshold * distance.max() / 255.0, 25.0)


def _opening_lines(grasps: np.ndarray, shape: tuple[int, int]) -> list[np.ndarray]:
    """Pixels (rows, cols) along each grasp's opening, finger to finger."""
    corners = corners_from_array(grasps)
    start, end = (corners[:, 0] + corners[:, 3]) / 2, (corners[:, 1] + corners[:, 2]) / 2
    lines = []
    for a, b in zip(start, end, strict=True):
        steps = int(np.ceil(np.hypot(*(b - a)))) + 1
        points = a + np.linspace(0, 1, steps)[:, None] * (b - a)
        cols = np.clip(np.round(points[:, 0]).astype(int), 0, shape[1] - 1)
        rows = np.clip(np.round(points[:, 1]).astype(int), 0, shape[0] - 1)
        lines.append((rows, cols))
    return lines


def _grasp_region(grasps: np.ndarray, shape: tuple[int, int], margin: int) -> np.ndarray:
    hull = cv2.convexHull(np.round(corners_from_array(grasps).reshape(-1, 2)).astype(np.int32))
    region = np.zeros(shape, dtype=np.uint8)
    cv2.fillPoly(region, [hull], 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
    return cv2.dilate(region, kernel).astype(bool)


def _crossed_components(cue: np.ndarray, grasps: np.ndarray, grow: int) -> np.ndarray:
    """The connected components of ``cue`` that the grasps' opening lines cross, grown by ``grow``."""
    _, components = cv2.connectedComponents(cue.astype(np.uint8))
    crossed = {int(c) for rows, cols in _opening_lines(grasps, cue.shape) for c in np.unique(components[rows, cols])}
    crossed.discard(0)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1))
    return cv2.dilate(np.isin(components, list(crossed)).astype(np.uint8), kernel).astype(bool)


def label_mask(
    rgb: np.ndarray,
    grasps: list[Grasp],
    depth: np.ndarray | None = None,
    background: np.ndarray | None = None,
    config: LabellerConfig = LabellerConfig(),
) -> MaskLabel:
    """An object mask for one image from its grasps and whichever of depth and background it has."""
    if not grasps:
        raise ValueError("the labeller needs at least one positive grasp")
    shape = rgb.shape[:2]
    array = as_array(grasps)
    region = _grasp_region(array, shape, config.region_margin)
    cues: list[str] = ["grasps"]
    cue = np.zeros(shape, dtype=bool)
    hint = np.zeros(shape, dtype=bool)
    if depth is not None:
        raised = table_height(depth)
        cue |= raised > config.height_m
        hint |= raised > config.height_m / 2
        cues.append("depth")
    if background is not None:
        differs = background_difference(rgb, background)
        # Depth, where there is some, is the better cue: background differences include shadows.
        (hint if depth is not None else cue).__ior__(differs)
        cues.append("background")
    if cue.any():
        # The object is all of the raised (or changed) region its grasps cross, however far it reaches
        # beyond them: a mug grasped only by its handle is still the whole mug.
        region |= _crossed_components(cue, array, 2 * config.band + 1)
    cue &= region
    hint &= region

    labels = np.full(shape, cv2.GC_BGD, dtype=np.uint8)
    if cue.any():
        # GrabCut only decides a band along the cue's edge, where depth and colour edges disagree.
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * config.band + 1, 2 * config.band + 1))
        inner = cv2.erode(cue.astype(np.uint8), kernel).astype(bool)
        outer = cv2.dilate(cue.astype(np.uint8), kernel).astype(bool) & region
        labels[outer] = cv2.GC_PR_BGD
        labels[outer & (cue | hint)] = cv2.GC_PR_FGD
        labels[inner] = cv2.GC_FGD
    else:
        # Neither depth nor background: the grasps' region, seeded along their opening lines.
        labels[region] = cv2.GC_PR_BGD
        for rows, cols in _opening_lines(array, shape):
            labels[rows, cols] = cv2.GC_PR_FGD
    mask = grabcut(rgb, labels, region, config.grabcut_iterations, config.work_size)
    mask = _keep_grasped_components(mask, array, config.smoothing)
    crossing = np.mean([mask[rows, cols].any() for rows, cols in _opening_lines(array, shape)])
    if crossing < 0.5 and depth is not None:
        # Most grasps close on nothing that stands out in depth: a black or shiny object the sensor
        # saw no point on (inpainted to the table). By colour, as without depth, where that does better.
        by_colour = label_mask(rgb, grasps, None, background, config)
        if by_colour.confidence > crossing:
            return by_colour
    agreement = mask_iou(mask, cue) if cue.any() else 1.0
    plausible = mask.mean() <= config.max_area
    return MaskLabel(mask=mask, confidence=float(crossing * agreement * plausible), cues=tuple(cues))


def _keep_grasped_components(mask: np.ndarray, grasps: np.ndarray, smoothing: int) -> np.ndarray:
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (smoothing, smoothing))
    cleaned = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel)
    cleaned = cv2.morphologyEx(cleaned, cv2.MORPH_CLOSE, kernel)
    count, components = cv2.connectedComponents(cleaned)
    grasped = set()
    for rows, cols in _opening_lines(grasps, mask.shape):
        grasped.update(int(c) for c in np.unique(components[rows, cols]) if c)
    return np.isin(components, list(grasped)) if grasped else cleaned.astype(bool)


@dataclass(frozen=True)
class SampleLabel:
    """What the labelling stage decided for one sample."""

    sample_id: str
    source: str  # "auto", "shipped" or "labelme"
    confidence: float
    flagged: bool
    iou: float | None  # the automatic mask against the shipped one, where the dataset has one
    cues: tuple[str, ...] = ()


def _label_one(
    load: Callable[[SampleEntry], Sample],
    entry: SampleEntry,
    policy: str,
    config: LabellerConfig,
    threshold: float,
    out_dir: Path,
) -> SampleLabel | str:
    """Label one sample and write its mask; a string is the reason it was skipped."""
    try:
        sample = load(entry)
    except DatasetError as error:
        return str(error)
    hand_drawn = entry.mask_path is not None and entry.mask_path.suffix == ".json"
    iou = cues = None
    if hand_drawn:
        mask, source, confidence = sample.mask, "labelme", 1.0
    else:
        auto = label_mask(sample.rgb, sample.grasps, sample.depth, sample.background, config)
        cues = auto.cues
        iou = mask_iou(auto.mask, sample.mask) if sample.mask is not None else None
        if policy == "shipped" and sample.mask is not None:
            mask, source, confidence = sample.mask, "shipped", 1.0
        else:
            mask, source, confidence = auto.mask, "auto", auto.confidence
    write_mask(out_dir / f"{entry.sample_id}.png", mask)
    return SampleLabel(
        entry.sample_id,
        source,
        round(confidence, 4),
        source == "auto" and confidence < threshold,
        None if iou is None else round(iou, 4),
        cues or (),
    )


def label_dataset(
    dataset: GraspDataset,
    out_dir: Path,
    policy: str = "auto",
    config: LabellerConfig = LabellerConfig(),
    confidence_threshold: float = 0.6,
    workers: int = 1,
) -> tuple[list[SampleLabel], dict[str, str]]:
    """A mask for every sample, written as ``out_dir/<sample_id>.png``.

    ``policy``: ``auto`` labels every sample with :func:`label_mask`; ``shipped`` uses the dataset's
    own masks where it has them (Jacquard) and labels the rest. A LabelMe drawing beside an image
    always wins. Wherever the dataset has masks, the automatic mask is also made and compared, so
    its quality is measured, not assumed. Returns the labels and, per skipped sample, the reason.
    """
    if policy not in MASK_POLICIES:
        raise ValueError(f"mask policy must be one of {MASK_POLICIES}, got {policy!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    arguments = [(dataset.load, entry, policy, config, confidence_threshold, out_dir) for entry in dataset.entries]
    results = map_in_processes(_label_one, arguments, workers, chunksize=8)
    labels = [r for r in results if isinstance(r, SampleLabel)]
    skipped = {e.sample_id: r for e, r in zip(dataset.entries, results, strict=True) if isinstance(r, str)}
    return labels, skipped


def label_quality(labels: list[SampleLabel], skipped: dict[str, str], worst: int = 10) -> dict:
    """The stage's metrics: IoU of automatic masks against shipped ones, sources, flags, worst cases."""
    measured = [label for label in labels if label.iou is not None]
    ious = np.array([label.iou for label in measured])
    summary = {
        "samples": len(labels),
        "skipped": len(skipped),
        "sources": {
            source: sum(label.source == source for label in labels) for source in ("auto", "shipped", "labelme")
        },
        "flagged": sum(label.flagged for label in labels),
        "measured": len(measured),
        "mean_iou": round(float(ious.mean()), 4) if len(ious) else None,
        "median_iou": round(float(np.median(ious)), 4) if len(ious) else None,
        "p5_iou": round(float(np.percentile(ious, 5)), 4) if len(ious) else None,
        "mean_confidence": round(float(np.mean([label.confidence for label in labels])), 4) if labels else None,
    }
    summary["worst"] = [
        {"sample_id": label.sample_id, "iou": label.iou, "confidence": label.confidence}
        for label in sorted(measured, key=lambda label: label.iou)[:worst]
    ]
    return summary


def labels_to_json(labels: list[SampleLabel], skipped: dict[str, str]) -> dict:
    return {"labels": [asdict(label) for label in labels], "skipped": skipped}
