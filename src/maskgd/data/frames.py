"""Your own frames: a folder of camera images with hand-drawn masks and grasps, to fine-tune on.

Per frame ``<name>`` (in any folders below the root):

* ``<name>.png`` (or ``.jpg``): the RGB image, any size;
* ``<name>_grasps.csv``: a header ``x,y,theta,w,h`` and one row per good grasp, in this project's
  convention (:mod:`maskgd.grasp`: theta in degrees of the closing direction, counter-clockwise on
  screen; w the opening, h the jaw), or ``<name>cpos.txt``: Cornell's four corner lines per rectangle;
* ``<name>.json``: a LabelMe drawing of the object; its label names the object, so frames of the
  same object share it (what object-wise splits hold out). Without one, the automatic labeller
  draws the mask (``masks: auto``) and the frame is its own object;
* ``<name>_depth.tiff``: float32 depth in metres, which the default segmenter (``inputs: rgbht``)
  reads; leave it out only with ``train_segmenter.model.inputs: rgb``.

A frame without a grasp file is skipped and recorded (an error with ``strict``); what is missing
elsewhere is counted in the dataset's notes (``maskgd inspect ROOT --format frames``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from maskgd.data.cornell import first_existing, load_sample, read_rectangles
from maskgd.data.sample import DatasetError, GraspDataset, SampleEntry
from maskgd.grasp import Grasp

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
GRASP_COLUMNS = ("x", "y", "theta", "w", "h")


def read_grasp_csv(path: Path) -> tuple[list[Grasp], int]:
    """The grasps of a ``_grasps.csv`` file, and how many rows were dropped (NaN or non-positive
    sizes); a missing column or a value that is not a number is an error naming the file and line."""
    path = Path(path)
    try:
        rows = list(csv.DictReader(path.read_text().splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise DatasetError(f"{path}: cannot read grasp file ({error})") from error
    if rows and not set(GRASP_COLUMNS) <= set(rows[0]):
        raise DatasetError(f"{path}: the header must name the columns {','.join(GRASP_COLUMNS)}")
    grasps, dropped = [], 0
    for line, row in enumerate(rows, 2):
        try:
            values = [float(row[column]) for column in GRASP_COLUMNS]
        except (TypeError, ValueError) as error:
            raise DatasetError(f"{path}: line {line} is not five numbers x,y,theta,w,h ({error})") from error
        try:
            grasps.append(Grasp(*values))
        except ValueError:
            dropped += 1
    return grasps, dropped


def _object_name(drawing: Path) -> str | None:
    try:
        labels = [shape.get("label") for shape in json.loads(drawing.read_text()).get("shapes", [])]
    except (OSError, ValueError, AttributeError) as error:
        raise DatasetError(f"{drawing}: not a LabelMe annotation ({error})") from error
    return next((label for label in labels if label), None)


def read_frames(root: Path, strict: bool = False) -> GraspDataset:
    """Index every frame under ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder")
    images = sorted(p for p in root.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not images:
        raise DatasetError(f"{root}: no frames (<name>.png or .jpg with <name>_grasps.csv) found")
    # The shared loader decodes what a frame has: a depth TIFF, a LabelMe drawing.
    dataset = GraspDataset(format="frames", root=root, entries=[], load=load_sample)
    unnamed, without_depth = 0, 0
    for image in images:
        stem = image.with_suffix("")
        csv_path, corners_path = Path(f"{stem}_grasps.csv"), Path(f"{stem}cpos.txt")
        drawing, depth = first_existing(stem.with_suffix(".json")), first_existing(Path(f"{stem}_depth.tiff"))
        try:
            if csv_path.exists():
                grasp_path, (grasps, dropped) = csv_path, read_grasp_csv(csv_path)
            elif corners_path.exists():
                grasp_path, (grasps, dropped) = corners_path, read_rectangles(corners_path)
            else:
                raise DatasetError(f"{image}: no grasp file ({csv_path.name} or {corners_path.name})")
            if not grasps:
                raise DatasetError(f"{grasp_path}: no usable grasp")
            object_name = _object_name(drawing) if drawing else None
        except DatasetError as error:
            dataset.skip(image, error, strict)
            continue
        frame_id = str(stem.relative_to(root)).replace("/", "_")
        unnamed += object_name is None
        without_depth += depth is None
        dataset.dropped_rectangles += dropped
        dataset.entries.append(
            SampleEntry(
                sample_id=frame_id,
                object_id=object_name or frame_id,
                rgb_path=image,
                grasps=grasps,
                depth_path=depth,
                mask_path=drawing,
            )
        )
    if unnamed:
        dataset.notes.append(f"{unnamed} frames without a LabelMe drawing naming their object: each is its own object")
    if without_depth:
        dataset.notes.append(
            f"{without_depth} frames without <name>_depth.tiff: the default segmenter (inputs: rgbht) needs depth"
        )
    return dataset
