"""The Cornell Grasping Dataset on disk: reading it, and writing the same layout (for the synthetic set).

Layout (flat, or in folders ``01`` .. ``10``), per image id ``XXXX``:

* ``pcdXXXXr.png``: 640x480 RGB image;
* ``pcdXXXXcpos.txt`` / ``pcdXXXXcneg.txt``: rectangles, 4 lines of ``x y`` each, Cornell order;
* ``pcdXXXXd.tiff``: float32 depth in metres (what GG-CNN's converter writes), or else
  ``pcdXXXX.txt``: the PCD v0.7 point cloud, whose last column is the pixel index;
* ``pcdb_YYYY.png`` backgrounds, mapped to images by ``backgroundMapping.txt``;
* ``z.txt``: ``image_id object_id object_name ...`` lines, for object-wise splits;
* ``pcdXXXXmask.png`` (synthetic data only) or ``pcdXXXXr.json`` (a LabelMe drawing): object masks.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from maskgd.data.images import check_same_size, read_depth, read_mask, read_rgb
from maskgd.data.labelme import read_labelme_mask
from maskgd.data.sample import DatasetError, GraspDataset, Sample, SampleEntry
from maskgd.grasp import Grasp, as_array, corners_from_array

IMAGE_SHAPE = (480, 640)
POINT_CLOUD_UNIT_M = 0.001
"""Cornell point clouds are in millimetres; depth images are in metres."""
KINECT_FOCAL_PX = 575.0
"""The focal length, in pixels of the 640x480 frame, of the Kinect that Cornell's frames were taken with."""

_IMAGE_NAME = re.compile(r"^pcd(\d{4})r\.png$")


def image_folder(image_id: int) -> str:
    """Cornell's folder for an image id: ``01`` for 0100-0199, ``10`` for 1000-1099."""
    return f"{image_id // 100:02d}"


def read_rectangles(path: Path) -> tuple[list[Grasp], int]:
    """The rectangles of a ``cpos``/``cneg`` file, and how many were dropped (NaN or zero size).

    An empty file has no rectangles; a line count that is not a multiple of 4, or a line that is
    not two numbers, is an error naming the file and line.
    """
    path = Path(path)
    try:
        lines = [line.split() for line in path.read_text().splitlines() if line.strip()]
    except (OSError, UnicodeDecodeError) as error:
        raise DatasetError(f"{path}: cannot read rectangle file ({error})") from error
    if len(lines) % 4:
        raise DatasetError(f"{path}: {len(lines)} coordinate lines, not a multiple of 4 (4 corners per rectangle)")
    try:
        points = np.array([[float(x), float(y)] for x, y in lines], dtype=np.float64)
    except ValueError as error:
        bad = next(i for i, fields in enumerate(lines, 1) if not _is_point(fields))
        raise DatasetError(f"{path}: line {bad} is not an 'x y' pair: {' '.join(lines[bad - 1])!r}") from error
    grasps, dropped = [], 0
    for rectangle in points.reshape(-1, 4, 2):
        try:
            grasps.append(Grasp.from_corners(rectangle))
        except ValueError:
            dropped += 1
    return grasps, dropped


def _is_point(fields: list[str]) -> bool:
    try:
        return len(fields) == 2 and bool([float(f) for f in fields])
    except ValueError:
        return False


def write_rectangles(path: Path, grasps: list[Grasp]) -> None:
    corners = corners_from_array(as_array(grasps)).reshape(-1, 2)
    Path(path).write_text("".join(f"{x:.4f} {y:.4f}\n" for x, y in corners))


def read_point_cloud_depth(
    path: Path, shape: tuple[int, int] = IMAGE_SHAPE, unit_m: float = POINT_CLOUD_UNIT_M
) -> np.ndarray:
    """A float32 depth image in metres from a Cornell PCD text file.

    Each point's depth is its Euclidean range ``sqrt(x^2 + y^2 + z^2)`` (as GG-CNN computes it);
    pixels with no point are filled by OpenCV inpainting.
    """
    path = Path(path)
    try:
        with path.open() as handle:
            fields, header_lines = None, 0
            for line in handle:
                header_lines += 1
                if line.startswith("FIELDS"):
                    fields = line.split()[1:]
                if line.startswith("DATA"):
                    if line.split()[1] != "ascii":
                        raise DatasetError(f"{path}: only ascii PCD files are supported, found {line.strip()!r}")
                    break
            else:
                raise DatasetError(f"{path}: no DATA line: not a PCD file")
            if fields is None or not {"x", "y", "z", "index"} <= set(fields):
                raise DatasetError(f"{path}: PCD fields {fields} lack x, y, z and index")
            values = np.loadtxt(handle, dtype=np.float64, ndmin=2)
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise DatasetError(f"{path}: cannot read point cloud ({error})") from error
    if values.shape[1] != len(fields):
        raise DatasetError(f"{path}: {values.shape[1]} columns for fields {fields}")
    column = {name: values[:, fields.index(name)] for name in ("x", "y", "z", "index")}
    index = column["index"].astype(np.int64)
    if index.size and (index.min() < 0 or index.max() >= shape[0] * shape[1]):
        raise DatasetError(f"{path}: pixel index outside a {shape[1]}x{shape[0]} image")
    depth = np.zeros(shape[0] * shape[1], dtype=np.float32)
    depth[index] = np.sqrt(column["x"] ** 2 + column["y"] ** 2 + column["z"] ** 2) * unit_m
    return inpaint_holes(depth.reshape(shape))


def inpaint_holes(depth: np.ndarray) -> np.ndarray:
    """``depth`` with its holes (NaN, zero or negative) filled by OpenCV's inpainting, as GG-CNN's
    converter fills the pixels a Kinect saw no point at."""
    holes = ~np.isfinite(depth) | (depth <= 0)
    if not holes.any() or holes.all():
        return depth
    scale = float(depth[~holes].max())
    filled = cv2.inpaint(
        np.where(holes, 0, depth / scale).astype(np.float32), holes.astype(np.uint8), 1, cv2.INPAINT_NS
    )
    return filled * scale


def viewing_rays(shape: tuple[int, int], focal_px: float = KINECT_FOCAL_PX, dtype=np.float32) -> np.ndarray:
    """The unit ray through each pixel of a pinhole camera of ``focal_px`` centred on the frame,
    ``(H, W, 3)`` in ``dtype``."""
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]].astype(dtype)
    rays = np.stack([(cols - shape[1] / 2) / focal_px, (rows - shape[0] / 2) / focal_px, np.ones_like(cols)], -1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def write_point_cloud(
    path: Path, depth: np.ndarray, focal_px: float = KINECT_FOCAL_PX, unit_m: float = POINT_CLOUD_UNIT_M
) -> None:
    """Write a depth image as a Cornell PCD text file (points along each pixel's viewing ray), so
    that :func:`read_point_cloud_depth` gives the same depth back."""
    height, width = depth.shape
    rows, cols = np.mgrid[0:height, 0:width]
    rays = viewing_rays(depth.shape, focal_px, np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    points = rays[valid] * (depth[valid, None] / unit_m)
    index = (rows * width + cols)[valid]
    header = (
        "# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\n"
        f"TYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH {len(index)}\nHEIGHT 1\nPOINTS {len(index)}\nDATA ascii\n"
    )
    table = np.column_stack([points, np.zeros(len(index)), index])
    with Path(path).open("w") as handle:
        handle.write(header)
        np.savetxt(handle, table, fmt=["%.4f", "%.4f", "%.4f", "%d", "%d"])


def read_background_mapping(path: Path) -> dict[str, str]:
    """``backgroundMapping.txt``: image id (``XXXX``) -> background file name."""
    mapping = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        fields = line.split()
        if not fields:
            continue
        match = re.match(r"^pcd(\d{4})r(\.png)?$", fields[0])
        if len(fields) < 2 or not match:
            raise DatasetError(f"{path}: line {number} is not 'pcdXXXXr.png pcdb_YYYY.png': {line!r}")
        background = fields[1] if fields[1].endswith(".png") else f"{fields[1]}.png"
        mapping[match.group(1)] = background
    return mapping


def read_object_ids(path: Path) -> tuple[dict[str, str], list[str]]:
    """``z.txt``: image id (``XXXX``) -> object id, and notes on lines that disagree."""
    mapping: dict[str, str] = {}
    notes: list[str] = []
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        fields = line.split()
        if not fields:
            continue
        try:
            image_id = f"{int(fields[0]):04d}"
            object_id = str(int(fields[1]))
        except (IndexError, ValueError) as error:
            raise DatasetError(f"{path}: line {number} is not 'image_id object_id ...': {line!r}") from error
        if mapping.setdefault(image_id, object_id) != object_id:
            notes.append(f"{path}: line {number} gives image {image_id} object {object_id}, kept {mapping[image_id]}")
    return mapping, notes


def write_object_ids(path: Path, object_of: dict[str, str]) -> None:
    """Write ``z.txt`` (``image_id object_id object_name`` lines) for image id -> object name: each
    name numbered in the order it first appears, as :func:`read_object_ids` reads it back."""
    numbers: dict[str, int] = {}
    lines = [f"{int(image_id)} {numbers.setdefault(name, len(numbers))} {name}" for image_id, name in object_of.items()]
    Path(path).write_text("\n".join(lines) + "\n")


def read_cornell(root: Path, strict: bool = False) -> GraspDataset:
    """Index a Cornell-layout folder.

    A sample whose label file is unusable (unreadable, malformed, or without a positive rectangle)
    is skipped and recorded in ``skipped``; with ``strict`` it raises instead. NaN rectangles are
    dropped and counted. Without ``z.txt`` every image is its own object (so an object-wise split
    is an image-wise one), and a note says so.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder")
    images = sorted(p for p in root.rglob("pcd*r.png") if _IMAGE_NAME.match(p.name))
    if not images:
        raise DatasetError(f"{root}: no Cornell images (pcdXXXXr.png) found")
    backgrounds = {p.name: p for p in root.rglob("pcdb_*.png")}
    mapping_files = sorted(root.rglob("backgroundMapping.txt"))
    background_of = read_background_mapping(mapping_files[0]) if mapping_files else {}
    z_files = sorted(root.rglob("z.txt"))
    dataset = GraspDataset(format="cornell", root=root, entries=[], load=load_sample)
    if z_files:
        object_of, notes = read_object_ids(z_files[0])
        dataset.notes.extend(notes)
    else:
        object_of = {}
        dataset.notes.append(
            "z.txt not found: each image is its own object, so object-wise splits equal image-wise splits"
        )
    if not mapping_files:
        dataset.notes.append("backgroundMapping.txt not found: samples have no background image")

    for rgb_path in images:
        image_id = _IMAGE_NAME.match(rgb_path.name).group(1)
        folder = rgb_path.parent
        try:
            grasps, dropped = read_rectangles(folder / f"pcd{image_id}cpos.txt")
            negatives_path = folder / f"pcd{image_id}cneg.txt"
            negatives, dropped_negatives = read_rectangles(negatives_path) if negatives_path.exists() else ([], 0)
            if not grasps:
                raise DatasetError(f"{folder / f'pcd{image_id}cpos.txt'}: no usable positive rectangle")
        except DatasetError as error:
            dataset.skip(rgb_path, error, strict)
            continue
        dataset.dropped_rectangles += dropped + dropped_negatives
        if z_files and image_id not in object_of:
            dataset.skip(rgb_path, DatasetError(f"{rgb_path}: image {image_id} is missing from {z_files[0]}"), strict)
            continue
        background_name = background_of.get(image_id)
        dataset.entries.append(
            SampleEntry(
                sample_id=image_id,
                object_id=object_of.get(image_id, image_id),
                rgb_path=rgb_path,
                grasps=grasps,
                negatives=negatives,
                depth_path=first_existing(folder / f"pcd{image_id}d.tiff", folder / f"pcd{image_id}.txt"),
                mask_path=first_existing(folder / f"pcd{image_id}r.json", folder / f"pcd{image_id}mask.png"),
                background_path=backgrounds.get(background_name) if background_name else None,
            )
        )
    return dataset


def first_existing(*paths: Path) -> Path | None:
    return next((path for path in paths if path.exists()), None)


def load_sample(entry: SampleEntry) -> Sample:
    """Decode one indexed sample, of this reader, of Jacquard's or of your own frames': the files its
    entry names, each by its suffix (depth: a PCD point cloud or a TIFF; mask: a LabelMe drawing or a
    PNG); errors name the offending file."""
    rgb = read_rgb(entry.rgb_path)
    shape = rgb.shape[:2]
    depth = mask = background = None
    if entry.depth_path is not None:
        if entry.depth_path.suffix == ".txt":
            depth = read_point_cloud_depth(entry.depth_path, shape)
        else:
            depth = read_depth(entry.depth_path)
        check_same_size(entry.depth_path, depth, shape)
    if entry.mask_path is not None:
        mask = (
            read_labelme_mask(entry.mask_path, shape)
            if entry.mask_path.suffix == ".json"
            else read_mask(entry.mask_path)
        )
        check_same_size(entry.mask_path, mask, shape)
    if entry.background_path is not None:
        background = read_rgb(entry.background_path)
        check_same_size(entry.background_path, background, shape)
    return Sample(
        rgb=rgb,
        depth=depth,
        mask=mask,
        grasps=entry.grasps,
        negatives=entry.negatives,
        object_id=entry.object_id,
        path=entry.rgb_path,
        sample_id=entry.sample_id,
        background=background,
    )
