"""Scenes of the synthetic dataset, written in the real Cornell layout, so that the real reader is
what runs.

Each scene is one object on a table inside the work area, seen from above at 640x480 (its depth as
a tilted Kinect would see it, :func:`.camera.sense_depth`); each object appears in several images
in different poses (turned, moved anywhere in the work area, a little foreshortened), so an
object-wise split means something. Each scene stands on a table of one of
the configured families, with what else lies in view (:func:`.backgrounds.place_distractors`) and
what light and the camera add (:mod:`.camera`). The object, its pose, its grasps, the distractors
and the light are drawn from streams that do not depend on the family, so the same seed rendered
with another family gives the same scenes on new tables: the background-shift test set.

Same seed, same bytes: every image draws from its own ``numpy`` generator seeded by
``(seed, stream, index)``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from maskgd.data.cornell import image_folder, write_point_cloud, write_rectangles
from maskgd.data.images import write_depth, write_mask, write_rgb
from maskgd.data.synthetic.backgrounds import Table, make_tables, place_distractors
from maskgd.data.synthetic.camera import cast_shadow, expose, sense_depth
from maskgd.data.synthetic.config import (
    CAMERA,
    HEIGHT,
    MULTI_OBJECT,
    POSE_SCALE,
    SCENE,
    TABLE_CHOICE,
    WIDTH,
    SyntheticConfig,
    stream,
)
from maskgd.data.synthetic.drawing import fill, place, smooth_noise
from maskgd.data.synthetic.labels import find_grasps
from maskgd.data.synthetic.objects import ObjectSpec, make_object, texture
from maskgd.grasp import Grasp
from maskgd.parallel import map_in_processes

# The view a default 320-pixel centre crop sees: where distractors are put to be seen.
_CROP_VIEW = (WIDTH / 2 - 160, HEIGHT / 2 - 160, WIDTH / 2 + 160, HEIGHT / 2 + 160)


@dataclass(frozen=True)
class Scene:
    image_id: int
    object_id: int
    rgb: np.ndarray
    depth: np.ndarray  # what the sensor gives of ``heights`` (:func:`.camera.sense_depth`)
    heights: np.ndarray  # metres above the table, the truth the depth is made from
    mask: np.ndarray
    background_id: int  # the table, an index of config.tables
    family: str
    grasps: list[Grasp]
    negatives: list[Grasp]


def work_area_box(config: SyntheticConfig) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` of the centred square the objects and their grasps stay inside."""
    half = config.work_area / 2
    return WIDTH / 2 - half, HEIGHT / 2 - half, WIDTH / 2 + half, HEIGHT / 2 + half


def _pose(obj: ObjectSpec, config: SyntheticConfig, rng: np.random.Generator) -> list[np.ndarray] | None:
    """The object turned, a little foreshortened, and moved anywhere its grasps stay in the work area
    (None when this turn does not fit)."""
    turn, scale, tilt = rng.uniform(0, 360), rng.uniform(*POSE_SCALE), rng.uniform(-0.0012, 0.0012, 2)
    parts = place(obj.parts, turn, np.zeros(2), scale, tilt)
    points = np.concatenate(parts)
    x0, y0, x1, y1 = work_area_box(config)
    low = np.array([x0, y0]) + config.grasp_reach - points.min(axis=0)
    high = np.array([x1, y1]) - config.grasp_reach - points.max(axis=0)
    if (low > high).any():
        return None
    centre = rng.uniform(low, high)
    return [part + centre for part in parts]


def pick_table(config: SyntheticConfig, index: int) -> int:
    """The table (an index of ``config.tables``) scene ``index`` stands on."""
    return int(stream(config, TABLE_CHOICE, index).integers(len(config.tables)))


def render_scene(config: SyntheticConfig, index: int, tables: list[Table]) -> Scene:
    """Scene ``index`` on the tables ``make_tables(config)``: its object, pose, grasps and light
    come from streams independent of the families."""
    rng = stream(config, SCENE, index)
    obj = make_object(config, index % config.objects)
    x0, y0, x1, y1 = work_area_box(config)
    for _attempt in range(40):
        parts = _pose(obj, config, rng)
        if parts is None:
            continue
        grasps, negatives = find_grasps(parts, config, rng)
        inside = [((g.corners() >= [x0, y0]) & (g.corners() <= [x1, y1])).all() for g in grasps]
        grasps = [g for g, keep in zip(grasps, inside, strict=True) if keep]
        if len(grasps) >= 2:
            break
    else:
        raise RuntimeError(f"scene {index}: no pose of object {obj.object_id} ({obj.shape}) gave two grasps")
    background_id = pick_table(config, index)
    camera = stream(config, CAMERA, index)
    rgb, heights, instances = _paint(config, camera, [(obj, parts, grasps)], tables[background_id], rng)
    return Scene(
        image_id=config.first_image_id + index,
        object_id=obj.object_id,
        rgb=rgb,
        depth=sense_depth(heights, camera, _dark([obj], instances)),
        heights=heights,
        mask=instances > 0,
        background_id=background_id,
        family=config.tables[background_id][0],
        grasps=grasps,
        negatives=negatives,
    )


# Objects whose colour is this dark (its brightest channel, of 255) return too little of a depth
# sensor's pattern.
_DARK = 90


def _dark(objects: list[ObjectSpec], instances: np.ndarray) -> np.ndarray:
    """The pixels of ``objects`` (instances 1, 2, ... in their order) whose colour is dark."""
    return np.isin(instances, [number for number, obj in enumerate(objects, 1) if max(obj.colour) < _DARK])


def _paint(
    config: SyntheticConfig,
    camera: np.random.Generator,
    placed: list[tuple[ObjectSpec, list[np.ndarray], list[Grasp]]],
    table: Table,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB, heights above the table (metres) and instance labels (1, 2, ... in ``placed`` order) of
    objects on a table. The objects' surfaces draw from the scene's stream ``rng``; the table's tint,
    the distractors and the light from ``camera`` (then the depth sensor, from the same stream), so
    none depends on the table family."""
    instances = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    surfaces = []
    for number, (obj, parts, _) in enumerate(placed, 1):
        mask = fill(parts) & (instances == 0)
        instances[mask] = number
        ys, xs = np.nonzero(mask)
        window = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
        surface = texture(obj.texture, obj.colour, obj.second_colour, rng, window)
        surface *= (0.9 + 0.2 * smooth_noise(rng, 3))[window][..., None]
        surfaces.append((window, mask, surface))

    image, table_distractors = table
    scene = image.astype(np.float32)
    if placed and camera.random() < 0.1:
        # A table close in colour to the object: its pattern kept, its colour the object's.
        shade = scene.mean(axis=-1, keepdims=True) / max(float(scene.mean()), 1.0)
        tint = np.asarray(placed[0][0].colour, dtype=np.float32) * camera.uniform(0.8, 1.25)
        scene = scene * 0.3 + 0.7 * shade * tint
    objects = instances > 0
    cast_shadow(scene, objects, camera)
    keep_clear = objects | fill([g.corners() for _, _, grasps in placed for g in grasps])
    keep_clear = cv2.dilate(keep_clear.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    in_view = place_distractors(scene, keep_clear, camera, _CROP_VIEW)
    for window, mask, surface in surfaces:
        scene[window][mask[window]] = surface[mask[window]]
    rgb = expose(scene, camera)

    heights = np.zeros((HEIGHT, WIDTH), dtype=np.float32)
    for part in table_distractors:
        heights[fill([part])] += 0.01
    for mask, height_m in in_view:
        shown = mask & ~objects
        heights[shown] += np.broadcast_to(height_m, heights.shape)[shown]
    for number, (obj, _, _) in enumerate(placed, 1):
        heights[instances == number] += obj.height_m
    return rgb, heights, instances


# Where multi-object scenes put their objects: inside the default 320-pixel centre crop, with a margin.
MULTI_OBJECT_REGION = (170, 90, 470, 390)  # x0, y0, x1, y1


@dataclass(frozen=True)
class PlacedObject:
    """An object of a multi-object scene: its id, its label in the instance image, its grasps."""

    object_id: int
    instance: int
    grasps: list[Grasp]


@dataclass(frozen=True)
class MultiObjectScene:
    image_id: int
    rgb: np.ndarray
    depth: np.ndarray
    instances: np.ndarray
    background_id: int
    family: str
    objects: list[PlacedObject]


def render_multi_object_scene(
    config: SyntheticConfig,
    index: int,
    object_ids: Sequence[int],
    tables: list[Table],
) -> MultiObjectScene:
    """Scene ``index`` with the objects ``object_ids`` side by side (touching allowed, overlapping
    not) in :data:`MULTI_OBJECT_REGION`. An object's grasps are its own grasps that keep clear of
    the other objects (a finger landing on a neighbour is no grasp); an object with no room left, or
    no such grasp, is left out."""
    rng = stream(config, MULTI_OBJECT, index)
    x0, y0, x1, y1 = MULTI_OBJECT_REGION
    region = np.zeros((HEIGHT, WIDTH), dtype=bool)
    region[y0:y1, x0:x1] = True
    occupied = np.zeros((HEIGHT, WIDTH), dtype=bool)
    placed = []
    for object_id in object_ids:
        obj = make_object(config, object_id)
        for _attempt in range(40):
            parts = place(obj.parts, rng.uniform(0, 360), rng.uniform([x0, y0], [x1, y1]), rng.uniform(*POSE_SCALE))
            mask = fill(parts)
            if not (mask & ~region).any() and not (mask & occupied).any():
                occupied |= mask
                placed.append((obj, parts, mask))
                break
    kept = []
    for obj, parts, mask in placed:
        others = occupied & ~mask
        grasps = [g for g in find_grasps(parts, config, rng)[0] if not (fill([g.corners()]) & others).any()]
        if grasps:
            kept.append((obj, parts, grasps))
    background_id = pick_table(config, index)
    camera = stream(config, MULTI_OBJECT, index, 2)
    rgb, heights, instances = _paint(config, camera, kept, tables[background_id], rng)
    depth = sense_depth(heights, camera, _dark([obj for obj, _, _ in kept], instances))
    objects = [PlacedObject(o.object_id, number, g) for number, (o, _, g) in enumerate(kept, 1)]
    family = config.tables[background_id][0]
    return MultiObjectScene(config.first_image_id + index, rgb, depth, instances, background_id, family, objects)


def generate_multi_object(
    out_dir: Path,
    config: SyntheticConfig,
    scenes: int,
    object_ids: Sequence[int],
    objects_per_scene: tuple[int, int] = (2, 5),
) -> dict:
    """Write ``scenes`` multi-object scenes of objects drawn from ``object_ids`` in the Cornell
    layout (``cpos`` holds every object's grasps, ``mask`` their union), plus per scene
    ``pcdXXXXinstances.png`` (object ``k`` has grey value ``k``) and ``pcdXXXXobjects.json`` (each
    object's id, instance and grasps): a test set for choosing the target among several objects."""
    out_dir = Path(out_dir)
    _require_empty(out_dir)
    low, high = objects_per_scene
    if not 1 <= low <= high or high > len(object_ids):
        raise ValueError(f"objects_per_scene {objects_per_scene}: needs 1 <= low <= high <= {len(object_ids)} objects")
    jobs = []
    for index in range(scenes):
        pick = stream(config, MULTI_OBJECT, index, 1)
        chosen = pick.choice(np.asarray(object_ids), int(pick.integers(low, high + 1)), replace=False)
        jobs.append((index, [int(i) for i in chosen]))
    rows = _render_in_workers(_multi_object_chunk, out_dir, config, jobs)
    (out_dir / "backgroundMapping.txt").write_text(
        "".join(f"pcd{image_id:04d}r.png {_background_name(background_id)}\n" for image_id, background_id, _ in rows)
    )
    return {"scenes": scenes, "objects": sum(targets for _, _, targets in rows)}


def _multi_object_chunk(
    out_dir: Path, config: SyntheticConfig, tables: list[Table], jobs: list[tuple[int, list[int]]]
) -> list[tuple[int, int, int]]:
    """Render and write multi-object scenes ``(index, object_ids)``; per scene its image id, table and
    number of objects kept."""
    rows = []
    for index, object_ids in jobs:
        scene = render_multi_object_scene(config, index, object_ids, tables)
        grasps = [g for o in scene.objects for g in o.grasps]
        folder, stem = _write_frame(
            out_dir, config, scene.image_id, scene.rgb, scene.depth, scene.instances > 0, grasps, []
        )
        cv2.imwrite(str(folder / f"{stem}instances.png"), scene.instances)
        (folder / f"{stem}objects.json").write_text(
            json.dumps([{**asdict(o), "grasps": [_rounded(g) for g in o.grasps]} for o in scene.objects])
        )
        rows.append((scene.image_id, scene.background_id, len(scene.objects)))
    return rows


def read_image_families(dataset_dir: Path) -> dict[str, str]:
    """Each image's table family (image id, as the Cornell reader names samples, to family) from a
    generated dataset's ``synthetic.json``."""
    path = Path(dataset_dir) / "synthetic.json"
    try:
        return json.loads(path.read_text())["families"]
    except (OSError, ValueError, KeyError) as error:
        raise FileNotFoundError(f"{path}: no per-image table families here ({error})") from error


def read_scene_objects(rgb_path: Path) -> tuple[np.ndarray, list[PlacedObject]]:
    """The instance image and objects of a multi-object scene, from beside its ``pcdXXXXr.png``."""
    rgb_path = Path(rgb_path)
    stem = rgb_path.name.removesuffix("r.png")
    instances = cv2.imread(str(rgb_path.with_name(f"{stem}instances.png")), cv2.IMREAD_UNCHANGED)
    if instances is None:
        raise FileNotFoundError(f"{rgb_path.with_name(stem + 'instances.png')}: no instance image for this scene")
    rows = json.loads(rgb_path.with_name(f"{stem}objects.json").read_text())
    objects = [
        PlacedObject(row["object_id"], row["instance"], [Grasp(*grasp) for grasp in row["grasps"]]) for row in rows
    ]
    return instances, objects


def _write_frame(
    out_dir: Path,
    config: SyntheticConfig,
    image_id: int,
    rgb: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    grasps: list[Grasp],
    negatives: list[Grasp],
) -> tuple[Path, str]:
    """One frame's Cornell files; returns its folder and file stem (``pcdXXXX``)."""
    folder = out_dir / image_folder(image_id)
    stem = f"pcd{image_id:04d}"
    write_rgb(folder / f"{stem}r.png", rgb)
    write_mask(folder / f"{stem}mask.png", mask)
    write_rectangles(folder / f"{stem}cpos.txt", grasps)
    write_rectangles(folder / f"{stem}cneg.txt", negatives)
    if config.depth_format == "tiff":
        write_depth(folder / f"{stem}d.tiff", depth)
    else:
        write_point_cloud(folder / f"{stem}.txt", depth)
    return folder, stem


def _rounded(grasp: Grasp) -> list[float]:
    """A grasp for a JSON file, to a millionth of a pixel or degree: the last bits of a float64 sine
    or arctangent are the CPU's (numpy's vector paths), and full precision would write them."""
    return [round(value, 6) for value in grasp.as_tuple()]


def _require_empty(out_dir: Path) -> None:
    if out_dir.exists() and any(out_dir.iterdir()):
        raise FileExistsError(f"{out_dir}: not empty; generate into a new folder")


def _background_name(background_id: int) -> str:
    return f"pcdb_{background_id + 1:04d}.png"


def _write_tables(out_dir: Path, tables: list[Table]) -> None:
    """The empty tables, as Cornell's background images (without what each scene adds)."""
    for background_id, (table, _) in enumerate(tables):
        write_rgb(out_dir / _background_name(background_id), table)


def _scene_chunk(
    out_dir: Path, config: SyntheticConfig, tables: list[Table], indices: list[int]
) -> list[tuple[int, int, int, int, int]]:
    """Render and write scenes ``indices``; per scene its image id, object, table and label counts."""
    rows = []
    for index in indices:
        scene = render_scene(config, index, tables)
        _write_frame(out_dir, config, scene.image_id, scene.rgb, scene.depth, scene.mask, scene.grasps, scene.negatives)
        rows.append((scene.image_id, scene.object_id, scene.background_id, len(scene.grasps), len(scene.negatives)))
    return rows


def _render_in_workers(render_chunk: Callable, out_dir: Path, config: SyntheticConfig, jobs: list) -> list[tuple]:
    """Write the empty tables, then ``render_chunk(out_dir, config, tables, jobs)`` over
    ``config.workers`` processes; the rows it returns, sorted. Every scene draws from its own streams,
    so the bytes do not depend on the number of workers. The tables are made once here and sent to
    the workers: making them costs each process seconds."""
    out_dir.mkdir(parents=True, exist_ok=True)
    tables = make_tables(config)
    _write_tables(out_dir, tables)
    workers = max(1, min(config.workers, len(jobs)))
    chunks = [(out_dir, config, tables, jobs[start::workers]) for start in range(workers)]
    return sorted(row for chunk in map_in_processes(render_chunk, chunks, workers) for row in chunk)


def generate(out_dir: Path, config: SyntheticConfig, indices: Sequence[int] | None = None) -> dict:
    """Write the dataset under ``out_dir`` (which must not hold an earlier one) and return counts.

    ``indices`` renders only those scenes (scene ``i`` is image id ``first_image_id + i``): with
    another table family, that is how the background-shift test set is made. ``synthetic.json``
    records each image's table family (:func:`read_image_families`).
    """
    out_dir = Path(out_dir)
    _require_empty(out_dir)
    scenes = sorted(indices) if indices is not None else list(range(config.images))
    if any(not 0 <= i < config.images for i in scenes):
        raise ValueError(f"scene indices must lie in 0..{config.images - 1}")
    rows = _render_in_workers(_scene_chunk, out_dir, config, scenes)

    (out_dir / "backgroundMapping.txt").write_text(
        "".join(
            f"pcd{image_id:04d}r.png {_background_name(background_id)}\n" for image_id, _, background_id, _, _ in rows
        )
    )
    shapes = {object_id: make_object(config, object_id).shape for object_id in {row[1] for row in rows}}
    (out_dir / "z.txt").write_text(
        "".join(f"{image_id:04d} {object_id} synthetic_{shapes[object_id]}\n" for image_id, object_id, _, _, _ in rows)
    )
    summary = {
        "images": len(rows),
        "objects": len({row[1] for row in rows}),
        "positive_rectangles": sum(row[3] for row in rows),
        "negative_rectangles": sum(row[4] for row in rows),
        "config": {key: value for key, value in asdict(config).items() if key != "workers"},
        "families": {f"{row[0]:04d}": config.tables[row[2]][0] for row in rows},
    }
    (out_dir / "synthetic.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
