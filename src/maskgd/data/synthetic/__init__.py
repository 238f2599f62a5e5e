"""A synthetic grasp dataset written in the real Cornell layout, so that the real reader is what runs.

By concern: :mod:`.config` (what to generate, the random streams), :mod:`.objects` (shapes, colours,
textures), :mod:`.backgrounds` (table families, distractors in view), :mod:`.camera` (light and
sensor), :mod:`.labels` (the grasps a parallel gripper can
make on a rendered object) and :mod:`.scenes` (posing, painting and writing the frames).
"""

from maskgd.data.synthetic.backgrounds import FAMILIES, make_table, make_tables, read_photo
from maskgd.data.synthetic.config import BACKGROUND_FAMILIES, HEIGHT, WIDTH, SyntheticConfig
from maskgd.data.synthetic.drawing import fill
from maskgd.data.synthetic.labels import find_grasps
from maskgd.data.synthetic.objects import SHAPES, ObjectSpec, make_object
from maskgd.data.synthetic.scenes import (
    MULTI_OBJECT_REGION,
    MultiObjectScene,
    PlacedObject,
    Scene,
    generate,
    generate_multi_object,
    pick_table,
    read_image_families,
    read_scene_objects,
    render_multi_object_scene,
    render_scene,
    work_area_box,
)

__all__ = [
    "BACKGROUND_FAMILIES",
    "FAMILIES",
    "HEIGHT",
    "MULTI_OBJECT_REGION",
    "SHAPES",
    "WIDTH",
    "MultiObjectScene",
    "ObjectSpec",
    "PlacedObject",
    "Scene",
    "SyntheticConfig",
    "fill",
    "find_grasps",
    "generate",
    "generate_multi_object",
    "make_table",
    "make_tables",
    "pick_table",
    "read_image_families",
    "read_photo",
    "make_object",
    "read_scene_objects",
    "render_multi_object_scene",
    "render_scene",
    "work_area_box",
]
