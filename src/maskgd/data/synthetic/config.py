"""What the synthetic generator draws from: its configuration, the frame, and the random streams."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HEIGHT, WIDTH = 480, 640
# Table families (maskgd.data.synthetic.backgrounds): procedural ones, and photographs from
# scikit-image's wheel (``photo``: scenes and objects; ``stone``: brick, grass and gravel).
BACKGROUND_FAMILIES = ("plain", "wood", "fabric", "tiles", "clutter", "photo", "stone")

# An object's size in a scene against its own, either way (a camera a little nearer or farther).
POSE_SCALE = (0.9, 1.1)

# Random streams: one per purpose, so that changing one never shifts another.
OBJECT, SCENE, BACKGROUND, LIGHTING, MULTI_OBJECT, TABLE_CHOICE, CAMERA = 0, 1, 2, 3, 4, 5, 6


@dataclass(frozen=True)
class SyntheticConfig:
    """What to generate. ``backgrounds``: the table families scenes are drawn from (each scene picks
    one, and one of its ``tables_per_family`` tables); ``images_per_object`` poses of each object;
    ``max_opening`` and the jaw
    sizes are the gripper's, in pixels; ``max_grasps`` labels per object at most, found in
    ``label_tries`` tries (a few labels, as Cornell's 5 to 10, leave good grasps between two labels
    along a bar failing the metric; 40, not 20: a ring's rim holds more, and with 20 the labels missed
    rim grasps that the labeller's own rule accepts);
    ``work_area``: the side of the centred square that every object and its grasps stay inside
    (where the camera's crop looks); ``object_scale``: the range of object sizes; ``neutral_share``:
    the chance (0-1) that an object is black, grey or pale rather than coloured."""

    images: int = 500
    seed: int = 0
    backgrounds: tuple[str, ...] = ("plain",)
    images_per_object: int = 5
    tables_per_family: int = 8
    max_opening: float = 110.0
    jaw_size: tuple[float, float] = (18.0, 32.0)
    finger_margin: float = 6.0
    max_grasps: int = 40
    label_tries: int = 120
    max_negatives: int = 4
    work_area: int = 300
    object_scale: tuple[float, float] = (0.7, 1.35)
    neutral_share: float = 0.15
    depth_format: str = "tiff"
    first_image_id: int = 100
    workers: int = 1

    def __post_init__(self) -> None:
        # From params.yaml or JSON a list: made a tuple, so the config stays hashable and compares equal.
        object.__setattr__(self, "backgrounds", tuple(self.backgrounds))
        unknown = [family for family in self.backgrounds if family not in BACKGROUND_FAMILIES]
        if not self.backgrounds or unknown or len(set(self.backgrounds)) != len(self.backgrounds):
            raise ValueError(
                f"backgrounds must be distinct families of {BACKGROUND_FAMILIES}, got {list(self.backgrounds)}"
            )
        if self.tables_per_family < 1:
            raise ValueError("tables_per_family must be positive")
        if self.depth_format not in ("tiff", "pcd"):
            raise ValueError(f"depth_format must be 'tiff' or 'pcd', got {self.depth_format!r}")
        if self.max_grasps < 1 or self.label_tries < 1:
            raise ValueError("max_grasps and label_tries must be positive")
        if self.images < 1 or self.images_per_object < 1:
            raise ValueError("images and images_per_object must be positive")
        if self.first_image_id + self.images > 10_000:
            raise ValueError("Cornell ids have four digits: first_image_id + images must stay below 10000")
        if not 0 < self.work_area <= min(HEIGHT, WIDTH):
            raise ValueError(f"work_area must lie in 1..{min(HEIGHT, WIDTH)}, got {self.work_area}")
        if not 0 < self.object_scale[0] <= self.object_scale[1]:
            raise ValueError(f"object_scale must be an increasing positive range, got {self.object_scale}")
        if not 0 <= self.neutral_share <= 1:
            raise ValueError(f"neutral_share must lie in 0..1, got {self.neutral_share}")

    @property
    def objects(self) -> int:
        return -(-self.images // self.images_per_object)

    @property
    def tables(self) -> list[tuple[str, int]]:
        """Every table scenes may stand on, ``(family, number within the family)``, in file order."""
        return [(family, table) for family in self.backgrounds for table in range(self.tables_per_family)]

    @property
    def grasp_reach(self) -> float:
        """How far a grasp rectangle may reach beyond its object: the fingers' margin and half the
        widest jaw."""
        return self.finger_margin + max(self.jaw_size) / 2


def stream(config: SyntheticConfig, purpose: int, *keys: int) -> np.random.Generator:
    """The generator of one purpose and item: seeded by ``(seed, purpose, *keys)``."""
    return np.random.default_rng([config.seed, purpose, *keys])
