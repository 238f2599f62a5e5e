"""The Jacquard dataset on disk.

Per scene ``<k>_<object_id>``: ``_RGB.png`` (1024x1024), ``_perfect_depth.tiff`` (or
``_stereo_depth.tiff``), ``_mask.png`` (0/255) and ``_grasps.txt`` with one ``x;y;theta;w;h`` line
per grasp (theta in degrees, w the opening, h the jaw size).

Jacquard's theta turns clockwise on screen, the opposite of :mod:`maskgd.grasp`, so the reader
negates it; ``tests/test_jacquard.py`` checks this against the real samples (the fingers land off
the object with the negation, on it without). A scene's files are decoded by the loader every
reader shares (:func:`maskgd.data.cornell.load_sample`).
"""

from __future__ import annotations

import re
from pathlib import Path

from maskgd.data.cornell import load_sample
from maskgd.data.sample import DatasetError, GraspDataset, SampleEntry
from maskgd.grasp import Grasp

_SCENE = re.compile(r"^(\d+)_(.+)_RGB\.png$")


def read_jacquard_grasps(path: Path) -> tuple[list[Grasp], int]:
    """Grasps of a ``_grasps.txt`` file in this project's convention, and how many were dropped
    (NaN or non-positive sizes)."""
    path = Path(path)
    grasps, dropped = [], 0
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise DatasetError(f"{path}: cannot read grasp file ({error})") from error
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            x, y, theta, w, h = (float(value) for value in line.split(";"))
        except ValueError as error:
            raise DatasetError(f"{path}: line {number} is not 'x;y;theta;w;h': {line!r}") from error
        try:
            grasps.append(Grasp(x, y, -theta, w, h))
        except ValueError:
            dropped += 1
    return grasps, dropped


def read_jacquard(root: Path, strict: bool = False) -> GraspDataset:
    """Index every Jacquard scene under ``root`` (any depth of folders).

    A scene without a usable grasp file is skipped and recorded (raises with ``strict``).
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder")
    scenes = sorted(p for p in root.rglob("*_RGB.png") if _SCENE.match(p.name))
    if not scenes:
        raise DatasetError(f"{root}: no Jacquard scenes (<k>_<object>_RGB.png) found")
    dataset = GraspDataset(format="jacquard", root=root, entries=[], load=load_sample)
    for rgb_path in scenes:
        match = _SCENE.match(rgb_path.name)
        scene_id = f"{match.group(1)}_{match.group(2)}"
        stem = rgb_path.parent / scene_id
        grasp_path = Path(f"{stem}_grasps.txt")
        try:
            if not grasp_path.exists():
                raise DatasetError(f"{grasp_path}: grasp file not found")
            grasps, dropped = read_jacquard_grasps(grasp_path)
            if not grasps:
                raise DatasetError(f"{grasp_path}: no usable grasp")
        except DatasetError as error:
            dataset.skip(rgb_path, error, strict)
            continue
        dataset.dropped_rectangles += dropped
        depth_path = next(
            (p for p in (Path(f"{stem}_perfect_depth.tiff"), Path(f"{stem}_stereo_depth.tiff")) if p.exists()), None
        )
        mask_path = Path(f"{stem}_mask.png")
        dataset.entries.append(
            SampleEntry(
                sample_id=scene_id,
                object_id=match.group(2),
                rgb_path=rgb_path,
                grasps=grasps,
                depth_path=depth_path,
                mask_path=mask_path if mask_path.exists() else None,
            )
        )
    return dataset
