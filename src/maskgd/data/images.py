"""Image files in and out, with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from maskgd.data.sample import DatasetError


def _read(path: Path, flags: int) -> np.ndarray:
    # cv2.imread returns None, rather than raising, for missing, truncated or non-image files.
    image = cv2.imread(str(path), flags)
    if image is None or image.size == 0:
        reason = "file not found" if not Path(path).exists() else "not a readable image (corrupt or truncated?)"
        raise DatasetError(f"{path}: {reason}")
    return image


def read_rgb(path: Path) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB."""
    return cv2.cvtColor(_read(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def write_rgb(path: Path, rgb: np.ndarray) -> None:
    _write(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def read_mask(path: Path) -> np.ndarray:
    """``(H, W)`` bool, True where the stored grey value is non-zero."""
    return _read(path, cv2.IMREAD_GRAYSCALE) > 0


def write_mask(path: Path, mask: np.ndarray) -> None:
    _write(path, np.where(mask, 255, 0).astype(np.uint8))


def read_depth(path: Path, metres_per_unit: float | None = None) -> np.ndarray:
    """``(H, W)`` float32 depth in metres from a single-channel image: a floating-point TIFF in metres,
    or a camera's integer depth image (a 16-bit PNG or TIFF) with ``metres_per_unit`` (0.001 for
    millimetres). An integer image without it is refused: read as metres, millimetres would make every
    height a thousand times too large."""
    depth = _read(path, cv2.IMREAD_UNCHANGED)
    if depth.ndim != 2:
        raise DatasetError(f"{path}: a depth image must have one channel, found shape {depth.shape}")
    if np.issubdtype(depth.dtype, np.floating):
        return depth.astype(np.float32, copy=False)
    if metres_per_unit is None:
        raise DatasetError(
            f"{path}: {depth.dtype} depth, in the camera's units; say them in metres per unit "
            "(maskgd predict --depth-scale 0.001 for millimetres)"
        )
    return (depth.astype(np.float64) * metres_per_unit).astype(np.float32)


def write_depth(path: Path, depth: np.ndarray) -> None:
    # LZW: lossless, and a third of the raw size for a sensor-like depth image.
    _write(path, depth.astype(np.float32, copy=False), [cv2.IMWRITE_TIFF_COMPRESSION, 5])


def _write(path: Path, image: np.ndarray, params: list[int] | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image, params or []):
        raise OSError(f"{path}: could not write image")


def check_same_size(path: Path, image: np.ndarray, shape: tuple[int, int]) -> None:
    """Raise naming ``path`` when ``image`` is not ``shape`` (H, W) pixels."""
    if image.shape[:2] != tuple(shape):
        raise DatasetError(
            f"{path}: size {image.shape[1]}x{image.shape[0]} does not match the image's {shape[1]}x{shape[0]}"
        )
