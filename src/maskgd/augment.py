"""Training views: the fixed crop and resize every image gets, the random augmentation that only
training images get, the RGB or RGD input, and the appearance changes both models train under.

The crop is a centre crop of the frame, a fixed geometry: it never looks at the labels, so test
images are placed exactly as a robot's camera images would be. Augmentation (albumentations) moves
image, depth, mask and the four corners of every grasp together; a grasp whose centre leaves the
view is dropped, one that stays keeps all four corners, and its angle and sizes are recomputed from
the moved corners.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, replace

import albumentations as A
import cv2
import numpy as np

from maskgd.grasp import Grasp, array_from_corners, as_array, corners_from_array, from_array

INPUTS = ("rgb", "rgd")


@dataclass
class View:
    """One training-ready sample: image (RGB or RGD uint8), depth (float32 or None), mask (bool, or
    None for a real frame that has no true mask)."""

    image: np.ndarray
    depth: np.ndarray | None
    mask: np.ndarray | None
    grasps: list[Grasp]


@dataclass(frozen=True)
class ViewConfig:
    """``crop``: side of the centre crop in source pixels (None: the largest centred square);
    ``size``: side of the square the crop is resized to; ``depth_range_m``: near and far limits
    that RGD scales to 0-255; ``largest_object``: the size (square root of the mask's area, view
    pixels) above which the training views show few objects (a quantile the augment stage measures),
    so that a larger target is framed again wider (:func:`wider_framing`; None: never)."""

    crop: int | None = 320
    size: int = 160
    input: str = "rgb"
    depth_range_m: tuple[float, float] = (0.5, 1.2)
    largest_object: float | None = None

    def __post_init__(self) -> None:
        if self.input not in INPUTS:
            raise ValueError(f"input must be one of {INPUTS}, got {self.input!r}")

    @classmethod
    def from_dict(cls, fields: dict) -> ViewConfig:
        """From ``asdict(config)`` read back from JSON or a checkpoint (lists become tuples again)."""
        return cls(**fields | {"depth_range_m": tuple(fields["depth_range_m"])})


@dataclass(frozen=True)
class AugmentConfig:
    """Random changes for training copies, in source pixels and degrees."""

    rotate: float = 180.0
    translate_px: int = 50
    scale: tuple[float, float] = (1.0, 1.0)
    brightness: float = 0.2
    contrast: float = 0.2
    flip: bool = False


@dataclass(frozen=True)
class AppearanceConfig:
    """Random changes of how a view looks, not of what is in it (masks and grasps stay as they are),
    for the models' training views: hue shift (degrees, either way), saturation and brightness / contrast
    (fractions, either way), gamma (a fraction around 1), and the chances of a blur, sensor noise,
    JPEG compression and a grey image. All zeros: no change."""

    hue: float = 0.0
    saturation: float = 0.0
    brightness: float = 0.0
    contrast: float = 0.0
    gamma: float = 0.0
    blur: float = 0.0
    noise: float = 0.0
    jpeg: float = 0.0
    grey: float = 0.0


def build_appearance_augmenter(config: AppearanceConfig) -> A.Compose:
    """The albumentations pipeline of ``config``; seed it per view with ``set_random_seed``."""
    return A.Compose(
        [
            # albumentations' saturation shift is in OpenCV's 0-255 units, hue in 0-180 (half degrees).
            A.HueSaturationValue(config.hue / 2, config.saturation * 255, 0, p=1.0),
            A.RandomBrightnessContrast(config.brightness, config.contrast, p=1.0),
            A.RandomGamma((100 * (1 - config.gamma), 100 * (1 + config.gamma)), p=1.0),
            A.GaussianBlur(sigma_limit=(0.4, 1.5), p=config.blur),
            A.GaussNoise(std_range=(0.01, 0.05), p=config.noise),
            A.ImageCompression(quality_range=(30, 90), p=config.jpeg),
            A.ToGray(p=config.grey),
        ]
    )


class AppearanceChanges:
    """``config``'s changes of look, drawn for each view anew each epoch: the change of view ``index``
    is seeded by ``(seed, epoch, index)``, so it depends on neither the order, the loader's workers
    nor a resumed run (the training module sets ``epoch``). All zeros: views pass unchanged."""

    def __init__(self, config: AppearanceConfig | None, seed: int = 0) -> None:
        changes = config is not None and config != AppearanceConfig()
        self.augmenter = build_appearance_augmenter(config) if changes else None
        self.seed, self.epoch = seed, 0

    def __bool__(self) -> bool:
        return self.augmenter is not None

    def __call__(self, image: np.ndarray, index: int) -> np.ndarray:
        """The uint8 HWC ``image`` of view ``index`` as this epoch changes it."""
        if self.augmenter is None:
            return image
        self.augmenter.set_random_seed(zlib.crc32(f"{self.seed}:{self.epoch}:{index}".encode()))
        return self.augmenter(image=np.ascontiguousarray(image))["image"]


def to_rgd(rgb: np.ndarray, depth: np.ndarray, depth_range_m: tuple[float, float]) -> np.ndarray:
    """RGD: the blue channel replaced by depth clipped to ``depth_range_m`` and scaled to 0-255
    (near is bright)."""
    near, far = depth_range_m
    scaled = (far - np.clip(depth, near, far)) / (far - near) * 255.0
    rgd = rgb.copy()
    rgd[..., 2] = np.round(scaled).astype(np.uint8)
    return rgd


# Where a view is cut from a frame: the side of a centred square, or a square ``(left, top, side)``.
Framing = int | tuple[int, int, int]


def crop_box(shape: tuple[int, int], crop: Framing | None) -> tuple[int, int, int]:
    """``(left, top, side)`` of the square a view is cut from, in a frame of ``shape`` (H, W):
    centred with side ``crop`` (None: the largest centred square; a side beyond the frame is cut to
    it), or the square ``crop = (left, top, side)``, which must lie inside the frame."""
    height, width = shape
    if crop is None or isinstance(crop, int | np.integer):
        side = min(height, width) if crop is None else min(int(crop), height, width)
        if side < 1:
            raise ValueError(f"crop side {crop}: must be positive")
        return (width - side) // 2, (height - side) // 2, side
    left, top, side = (int(v) for v in crop)
    if side < 1 or left < 0 or top < 0 or left + side > width or top + side > height:
        raise ValueError(f"crop (left {left}, top {top}, side {side}) does not lie inside the {width}x{height} frame")
    return left, top, side


def view_image(
    rgb: np.ndarray, depth: np.ndarray | None, config: ViewConfig, crop: Framing | None = None
) -> tuple[np.ndarray, np.ndarray | None, tuple[int, int, int]]:
    """The view of a frame the models see (RGB or RGD), its depth, and the crop ``(left, top, side)``
    it was cut from; the same for training views and for a user's camera images. ``crop`` frames a
    camera other than the training one (default: the training geometry, ``config.crop``)."""
    left, top, side = crop_box(rgb.shape[:2], config.crop if crop is None else crop)
    window = (slice(top, top + side), slice(left, left + side))
    size = (config.size, config.size)
    image = cv2.resize(rgb[window], size, interpolation=cv2.INTER_AREA)
    view_depth = None if depth is None else cv2.resize(depth[window], size, interpolation=cv2.INTER_NEAREST)
    if config.input == "rgd":
        if view_depth is None:
            raise ValueError("RGD input needs a depth image")
        image = to_rgd(image, view_depth, config.depth_range_m)
    return image, view_depth, (left, top, side)


def object_size(mask: np.ndarray) -> float:
    """An object's size in its view: the square root of its mask's area, in pixels."""
    return float(np.sqrt(np.count_nonzero(mask)))


def centre_in_frame(view_mask: np.ndarray, box: tuple[int, int, int], size: int) -> tuple[float, float]:
    """The centre of a view's mask (its pixels' mean), in the frame the view of ``size`` was cut from at ``box``."""
    left, top, side = box
    ys, xs = np.nonzero(view_mask)
    return left + (xs.mean() + 0.5) * side / size, top + (ys.mean() + 0.5) * side / size


def wider_framing(
    box: tuple[int, int, int], view_mask: np.ndarray, config: ViewConfig, shape: tuple[int, int]
) -> tuple[int, int, int] | None:
    """The square of a frame of ``shape`` (H, W) that shows the object of ``view_mask`` (in the view
    cut from ``box``) at ``config.largest_object``, centred on it as far as the frame allows, where the
    object is larger than that in its view; None where it is not, or the frame holds no wider square.
    Objects larger than the training views showed cost the detector most, smaller ones little
    (docs/benchmarks.md, the settings table)."""
    size = object_size(view_mask)
    if config.largest_object is None or size <= config.largest_object:
        return None
    left, top, side = box
    height, width = shape
    wider = min(round(side * size / config.largest_object), height, width)
    if wider <= side:
        return None
    centre_x, centre_y = centre_in_frame(view_mask, box, config.size)
    new_left = int(round(min(max(centre_x - wider / 2, 0), width - wider)))
    new_top = int(round(min(max(centre_y - wider / 2, 0), height - wider)))
    return new_left, new_top, wider


def grasp_in_frame(grasp: Grasp, box: tuple[float, float, float], size: int) -> Grasp:
    """A grasp found in a view of ``size`` pixels, in the pixels of the frame it was cut from at ``box``
    (a crop's whole pixels, or a wider view's square in a first view's pixels, fractional)."""
    left, top, side = box
    scale = side / size
    return replace(grasp, x=left + grasp.x * scale, y=top + grasp.y * scale, w=grasp.w * scale, h=grasp.h * scale)


def make_view(
    rgb: np.ndarray, depth: np.ndarray | None, mask: np.ndarray | None, grasps: list[Grasp], config: ViewConfig
) -> View:
    """Centre-crop and resize a sample (its mask too, where it has one); grasps follow, and those whose
    centre leaves the crop go."""
    image, view_depth, (left, top, side) = view_image(rgb, depth, config)
    scale = config.size / side
    window = (slice(top, top + side), slice(left, left + side))
    size = (config.size, config.size)
    view_mask = None
    if mask is not None:
        view_mask = cv2.resize(mask[window].astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    array = as_array(grasps)
    array = np.column_stack(
        [(array[:, 0] - left) * scale, (array[:, 1] - top) * scale, array[:, 2], array[:, 3:] * scale]
    )
    inside = (array[:, 0] >= 0) & (array[:, 0] < config.size) & (array[:, 1] >= 0) & (array[:, 1] < config.size)
    return View(image=image, depth=view_depth, mask=view_mask, grasps=from_array(array[inside]))


def build_augmenter(config: AugmentConfig, seed: int) -> A.Compose:
    transforms = [
        A.Affine(
            rotate=(-config.rotate, config.rotate),
            translate_px=(-config.translate_px, config.translate_px),
            scale=config.scale,
            border_mode=cv2.BORDER_REPLICATE,
            p=1.0,
        ),
        A.RandomBrightnessContrast(brightness_limit=config.brightness, contrast_limit=config.contrast, p=1.0),
    ]
    if config.flip:
        transforms.append(A.HorizontalFlip(p=0.5))
    # The grasps' corners are moved here, not as albumentations' keypoints: it moves those in float32,
    # whose last bits depend on the CPU's vector paths, so the views' grasps would too.
    return A.Compose(transforms, additional_targets={"depth": "mask"}, seed=seed, save_applied_params=True)


def _move_points(points: np.ndarray, applied: list[tuple[str, dict]], width: int) -> np.ndarray:
    """``(N, 2)`` pixel positions carried through the geometric transforms an augmenter applied, in
    float64 and elementwise (no BLAS kernel, whose rounding is the CPU's), as albumentations moves
    keypoints: the affine matrix, then the mirror ``x -> width - 1 - x``."""
    x, y = points[:, 0], points[:, 1]
    for name, params in applied:
        if name == "Affine":
            m = params["matrix"]
            x, y = m[0, 0] * x + m[0, 1] * y + m[0, 2], m[1, 0] * x + m[1, 1] * y + m[1, 2]
        elif name == "HorizontalFlip":
            x = (width - 1) - x
    return np.column_stack([x, y])


def augment(
    augmenter: A.Compose, rgb: np.ndarray, depth: np.ndarray | None, mask: np.ndarray, grasps: list[Grasp]
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, list[Grasp]]:
    """One random copy of a full-frame sample; grasps are rebuilt from their moved corners (every
    corner kept even where it leaves the frame: a grasp is kept or dropped whole, by its centre)."""
    inputs = {"image": rgb, "mask": mask.astype(np.uint8)}
    inputs["depth"] = depth if depth is not None else np.zeros(mask.shape, np.float32)
    out = augmenter(**inputs)
    corners = corners_from_array(as_array(grasps)).reshape(-1, 2)
    moved = array_from_corners(_move_points(corners, out["applied_transforms"], rgb.shape[1]).reshape(-1, 4, 2))
    return out["image"], out["depth"] if depth is not None else None, out["mask"].astype(bool), from_array(moved)
