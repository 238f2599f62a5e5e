import colorsys
import hashlib
from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from maskgd.baselines import principal_axis_grasp
from maskgd.cli import main as cli
from maskgd.data import read_cornell
from maskgd.data.synthetic import (
    BACKGROUND_FAMILIES,
    FAMILIES,
    MULTI_OBJECT_REGION,
    SHAPES,
    SyntheticConfig,
    fill,
    generate,
    generate_multi_object,
    make_object,
    make_table,
    make_tables,
    read_image_families,
    read_scene_objects,
    render_scene,
    work_area_box,
)
from maskgd.data.synthetic.camera import sense_depth
from maskgd.data.synthetic.config import POSE_SCALE
from maskgd.data.synthetic.objects import graspable, narrowest_width, rectangle
from maskgd.masks import mask_iou
from maskgd.metrics import image_successes, rectangle_match
from maskgd.table import table_height

from conftest import SMALL_SYNTHETIC
from test_jacquard import fingers_on_mask


def digest(root):
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_same_seed_same_bytes_for_any_worker_count(synthetic_root, tmp_path):
    generate(tmp_path / "again", SyntheticConfig(**{**SMALL_SYNTHETIC.__dict__, "workers": 2}))
    assert digest(tmp_path / "again") == digest(synthetic_root)
    generate(tmp_path / "other", SyntheticConfig(**{**SMALL_SYNTHETIC.__dict__, "seed": SMALL_SYNTHETIC.seed + 1}))
    assert digest(tmp_path / "other")["01/pcd0100r.png"] != digest(synthetic_root)["01/pcd0100r.png"]


def test_multi_object_scenes_are_the_same_bytes_for_any_worker_count(tmp_path):
    for workers in (1, 2):
        config = replace(SMALL_SYNTHETIC, workers=workers)
        generate_multi_object(tmp_path / f"{workers}", config, scenes=3, object_ids=range(4), objects_per_scene=(2, 4))
    assert digest(tmp_path / "2") == digest(tmp_path / "1")


def test_other_background_family_keeps_objects_poses_and_grasps(synthetic_root, tmp_path):
    generate(tmp_path / "stone", replace(SMALL_SYNTHETIC, backgrounds=("stone",)))
    plain, stone = read_cornell(synthetic_root), read_cornell(tmp_path / "stone")
    assert plain.sample_ids == stone.sample_ids
    assert set(read_image_families(tmp_path / "stone").values()) == {"stone"}
    for a, b in zip(plain, stone, strict=True):
        assert a.object_id == b.object_id
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.grasps == b.grasps and a.negatives == b.negatives
        background = ~a.mask
        assert (np.abs(a.rgb[background].astype(int) - b.rgb[background]).sum(axis=-1) > 15).mean() > 0.5


def test_every_family_renders_the_same_bytes_again_and_differs_from_the_others():
    assert tuple(FAMILIES) == BACKGROUND_FAMILIES
    config = SyntheticConfig(backgrounds=BACKGROUND_FAMILIES)
    tables = {}
    for family in BACKGROUND_FAMILIES:
        first, again = make_table(config, family, 0)[0], make_table(config, family, 0)[0]
        np.testing.assert_array_equal(first, again)
        assert not np.array_equal(first, make_table(config, family, 1)[0])  # a family has many tables
        tables[family] = first

    # Families differ in kind, not only in colour: compare their textures (grey-level gradients and
    # their spread), which a colour change leaves alone.
    def signature(image):
        grey = image.mean(axis=-1)
        gradient = np.abs(np.diff(grey, axis=1)).mean() + np.abs(np.diff(grey, axis=0)).mean()
        return np.array([gradient, grey.std()])

    for one in BACKGROUND_FAMILIES:
        for other in BACKGROUND_FAMILIES:
            if one < other:
                assert not np.array_equal(tables[one], tables[other])
    texture = {family: signature(table) for family, table in tables.items()}
    assert texture["plain"][0] < min(texture[f][0] for f in ("wood", "fabric", "tiles", "stone"))


def test_scenes_are_drawn_from_the_configured_families_only(tmp_path):
    config = SyntheticConfig(
        images=24, images_per_object=3, backgrounds=("wood", "tiles", "photo"), tables_per_family=2
    )
    summary = generate(tmp_path / "mixed", config)
    families = read_image_families(tmp_path / "mixed")
    assert set(families.values()) == {"wood", "tiles", "photo"} and len(families) == summary["images"]
    mapping = dict(line.split() for line in (tmp_path / "mixed/backgroundMapping.txt").read_text().splitlines())
    tables = {f"pcdb_{i + 1:04d}.png": family for i, (family, _) in enumerate(config.tables)}
    assert all(tables[mapping[f"pcd{image_id}r.png"]] == family for image_id, family in families.items())


def test_distractors_in_view_keep_clear_of_the_object_and_its_grasps():
    config = SyntheticConfig(images=80, backgrounds=("plain",))
    tables = make_tables(config)
    seen = 0
    for index in range(config.images):
        scene = render_scene(config, index, tables)
        off_table = (scene.heights != 0) & ~scene.mask  # boxes, cables, the floor, a wall
        seen += off_table[80:400, 160:480].sum() > 200
        grasps = fill([g.corners() for g in scene.grasps])
        assert not (off_table & grasps).any(), f"scene {index}: a distractor under a grasp"
    assert seen >= 12  # about a third of the scenes have a board edge, a box or a cable in view


def test_grasps_are_geometrically_valid(synthetic_root):
    config = SMALL_SYNTHETIC
    for sample in read_cornell(synthetic_root):
        assert 2 <= len(sample.grasps) <= config.max_grasps
        for grasp in sample.grasps:
            assert sample.mask[int(grasp.y), int(grasp.x)], "grasp centre off the object"
            assert grasp.w <= config.max_opening + 1e-3  # the cpos files keep corners to a few decimals
            assert config.jaw_size[0] <= grasp.h <= config.jaw_size[1]
        assert fingers_on_mask(sample.mask, sample.grasps) == 0.0, "a finger lands on the object"
        for negative in sample.negatives:
            assert not rectangle_match(negative, sample.grasps)


def test_objects_recur_in_several_poses_anywhere_in_the_work_area(tmp_path):
    config = SyntheticConfig(images=44, images_per_object=4)
    generate(tmp_path / "raw", config)
    dataset = read_cornell(tmp_path / "raw")
    x0, y0, x1, y1 = work_area_box(config)
    by_object, centres = {}, []
    for sample in dataset:
        by_object.setdefault(sample.object_id, []).append(sample.mask)
        ys, xs = np.nonzero(sample.mask)
        assert xs.min() >= x0 and xs.max() <= x1 and ys.min() >= y0 and ys.max() <= y1
        corners = np.concatenate([g.corners() for g in sample.grasps])
        assert (corners >= [x0, y0]).all() and (corners <= [x1, y1]).all(), "a grasp leaves the work area"
        centres.append((xs.mean(), ys.mean()))
    assert sorted(len(poses) for poses in by_object.values()) == [4] * 11
    for poses in by_object.values():
        areas = [pose.sum() for pose in poses]
        assert max(areas) < 1.6 * min(areas)  # one object, foreshortened a little, not another object
        assert max(mask_iou(poses[0], other) for other in poses[1:]) < 0.8  # turned and moved, not copied
    # Not only near the centre: objects reach well into the work area's corners.
    spread = np.abs(np.array(centres) - [(x0 + x1) / 2, (y0 + y1) / 2]).max(axis=0)
    assert (spread > 0.25 * config.work_area).all()


def drawn_shapes(objects: int = 2000) -> Counter:
    """How often the default world draws each shape (past the first objects, which take each in turn)."""
    config = SyntheticConfig(images=objects, images_per_object=1)
    return Counter(make_object(config, i).shape for i in range(len(SHAPES), config.objects))


def test_shapes_are_drawn_with_the_hard_ones_twice_as_often():
    counts = drawn_shapes()
    assert set(counts) == set(SHAPES) and min(counts.values()) > 0
    assert counts["ring"] + counts["mug"] + counts["U"] > 2.5 * (counts["box"] + counts["disc"] + counts["bar"]) / 2


def test_pens_are_thin_and_barely_raised_and_the_rest_stand_taller():
    """Fails if pens lose what they are there to teach (a segmenter that finds a thin object lying
    1-2 cm high, as Cornell's markers): a pen drawn 1-8 cm high as the others, or as wide as a bar."""
    config = SyntheticConfig(images=600, images_per_object=1)
    objects = [make_object(config, i) for i in range(config.objects)]
    pens = [o for o in objects if o.shape == "pen"]
    assert len(pens) > 0.08 * len(objects)
    assert all(0.007 <= pen.height_m <= 0.016 for pen in pens)
    assert all(o.height_m >= 0.01 for o in objects if o.shape != "pen")
    # The shaft lies along x in the object's own frame: its width is its extent in y.
    widths = [np.ptp(pen.parts[0][:, 1]) for pen in pens]
    assert max(widths) <= 14 * config.object_scale[1] / 0.83 and np.median(widths) < 14


@pytest.mark.slow  # 13-15 s: 66 default frames generated; the small worlds of the default lane test the labels
def test_the_principal_axis_heuristic_cannot_solve_the_default_data(tmp_path):
    # Grasps off the centroid or off the principal axis: with the true mask, the heuristic (in the
    # frame's pixels, twice the views') fails most rings, mugs and U shapes, where every label is one
    # the gripper can close (no finger on the object): fails on labels that put a finger down on it.
    # Its rate is read per shape and weighted by how often the default world draws each: 22 objects
    # draw too few of each shape for their own mix to stand for the default's.
    config = SyntheticConfig(images=66, images_per_object=3)
    generate(tmp_path / "raw", config)
    dataset = read_cornell(tmp_path / "raw")
    truths = [s.grasps for s in dataset]
    heuristic = image_successes([principal_axis_grasp(s.mask, 50, 24) for s in dataset], truths)
    assert [fingers_on_mask(s.mask, s.grasps) for s in dataset] == [0.0] * len(dataset)
    shapes = [make_object(config, int(s.object_id)).shape for s in dataset]
    mix = drawn_shapes()
    rate = {shape: heuristic[np.array(shapes) == shape].mean() for shape in set(shapes)}
    assert sum(mix[shape] * rate[shape] for shape in rate) / sum(mix[shape] for shape in rate) < 0.7
    hard = [ok for ok, shape in zip(heuristic, shapes, strict=True) if shape in ("ring", "mug", "U")]
    assert len(hard) >= 9 and np.mean(hard) < 0.35
    for sample, shape in zip(dataset, shapes, strict=True):
        if shape == "mug":  # the body is wider than the gripper: no grasp is centred near its middle
            ys, xs = np.nonzero(sample.mask)
            middle = np.median(xs), np.median(ys)  # the body outweighs the handle
            assert all(np.hypot(g.x - middle[0], g.y - middle[1]) > 30 for g in sample.grasps)


def test_scene_content_is_plausible(synthetic_root):
    sample = read_cornell(synthetic_root)[0]
    # Objects stand 1-8 cm above the table; the table is tilted, so heights are read off its surface.
    assert 0.01 <= np.median(table_height(sample.depth)[sample.mask]) <= 0.08
    assert sample.rgb[sample.mask].mean(axis=0).max() < 250  # never pure white: that means background
    # The empty-table image matches the scene away from the object, once its light is matched as a
    # real background shot at another moment would have to be (and most of it: a cable, a box or the
    # floor may lie in view).
    away = ~sample.mask
    scene, empty = sample.rgb[away].astype(float), sample.background[away].astype(float)
    gain = np.median(scene, axis=0) / np.median(empty, axis=0)
    assert np.median(np.abs(scene - empty * gain).sum(axis=-1)) < 30


def test_cli_synthesize_and_inspect(tmp_path, capsys):
    assert cli(["synthesize", str(tmp_path / "out"), "--images", "3", "--images-per-object", "1", "--seed", "5"]) == 0
    assert "3 images of 3 objects" in capsys.readouterr().out
    assert cli(["inspect", str(tmp_path / "out"), "--verify"]) == 0
    assert '"samples": 3' in capsys.readouterr().out
    assert cli(["synthesize", str(tmp_path / "out"), "--images", "3"]) == 1
    assert "not empty" in capsys.readouterr().err


@pytest.mark.parametrize(
    "bad",
    [
        {"backgrounds": ("beach",)},
        {"backgrounds": ()},
        {"backgrounds": ("plain", "plain")},
        {"tables_per_family": 0},
        {"images": 0},
        {"depth_format": "png"},
        {"first_image_id": 9999},
        {"max_grasps": 0},
        {"label_tries": 0},
        {"neutral_share": 1.5},
    ],
)
def test_bad_configs_are_refused(bad):
    with pytest.raises(ValueError):
        SyntheticConfig(**bad)


def test_the_neutral_share_recolours_objects_and_leaves_their_shapes_alone():
    def objects(share):
        return [make_object(SyntheticConfig(neutral_share=share), i) for i in range(400)]

    def neutral(spec):  # neutral colours are drawn at saturation <= 0.12, the others at >= 0.35
        return colorsys.rgb_to_hsv(*(c / 255 for c in spec.colour))[1] < 0.2

    few, many = objects(0.15), objects(0.5)
    assert all(
        a.shape == b.shape and all(map(np.array_equal, a.parts, b.parts)) for a, b in zip(few, many, strict=True)
    )
    assert all(
        a.colour == b.colour for a, b in zip(few, many, strict=True) if neutral(a)
    )  # the same draws, more of them neutral
    assert np.mean([neutral(o) for o in few]) == pytest.approx(0.15, abs=0.05)
    assert np.mean([neutral(o) for o in many]) == pytest.approx(0.5, abs=0.06)


def scenes_of(shape: str, images: int = 70) -> list:
    """The default generator's scenes of ``shape`` among its first ``images`` (at least five)."""
    config = SyntheticConfig(images=images)
    tables = make_tables(config)
    indices = [i for i in range(config.images) if make_object(config, i % config.objects).shape == shape]
    assert len(indices) >= 5
    return [render_scene(config, index, tables) for index in indices]


def test_every_part_of_an_object_gets_labels():
    # A handle's grip is as graspable as its round head; drawing labels over the whole object left
    # it unlabelled, so that a detector's good grasps on it scored as failures.
    for scene in scenes_of("handle"):
        head_diameter = max(g.w for g in scene.grasps)
        assert any(g.w < 0.6 * head_diameter for g in scene.grasps), f"image {scene.image_id}: no grasp on the grip"


def test_a_rings_labels_go_all_round_its_rim():
    # A rim holds more good grasps than 20 labels could hold: with that cap, gaps of 60 degrees were
    # left where a detector's rim grasp, valid by the labeller's own rule, scored as a failure.
    for scene in scenes_of("ring"):
        ys, xs = np.nonzero(scene.mask)
        around = np.sort(
            np.degrees(np.arctan2([g.y - ys.mean() for g in scene.grasps], [g.x - xs.mean() for g in scene.grasps]))
        )
        gaps = np.diff(np.concatenate([around, around[:1] + 360]))
        assert gaps.max() < 45, f"image {scene.image_id}: no label over {gaps.max():.0f} degrees of the rim"


def test_an_object_no_pose_could_grasp_is_made_graspable_and_the_others_are_left_as_they_are():
    # Seed 3 drew a disc 110.6 px wide, more than the gripper opens in any pose: generating that world
    # stopped at its scene 35 ("no pose of object 35 (disc) gave two grasps").
    config = SyntheticConfig(seed=3)
    room = config.max_opening - 2 * config.finger_margin
    disc = make_object(config, 35)
    assert disc.shape == "disc" and narrowest_width(disc.parts[0]) * POSE_SCALE[1] <= room + 1e-9
    assert len(render_scene(config, 35, make_tables(config)).grasps) >= 2
    assert narrowest_width(rectangle(120, 100)) == pytest.approx(100)
    # Graspable in its smallest pose: unchanged, so that the worlds generated before keep their bytes.
    fits = rectangle(150, room / POSE_SCALE[0] - 1)
    assert np.array_equal(graspable(fits, config), fits)
    assert narrowest_width(graspable(rectangle(150, 120), config)) == pytest.approx(room / POSE_SCALE[1])


def test_multi_object_scenes_keep_objects_apart_and_grasps_clear_of_neighbours(tmp_path):
    config = SyntheticConfig(images=100)
    summary = generate_multi_object(tmp_path / "multi", config, scenes=6, object_ids=range(80, 100))
    dataset = read_cornell(tmp_path / "multi")
    assert len(dataset.entries) == 6 and summary["objects"] >= 12
    x0, y0, x1, y1 = MULTI_OBJECT_REGION
    for entry in dataset.entries:
        sample = dataset.load(entry)
        instances, objects = read_scene_objects(entry.rgb_path)
        assert 2 <= len(objects) <= 5 and len({o.object_id for o in objects}) == len(objects)
        assert all(80 <= o.object_id < 100 for o in objects)
        np.testing.assert_array_equal(sample.mask, instances > 0)
        ys, xs = np.nonzero(instances)
        assert xs.min() >= x0 and xs.max() < x1 and ys.min() >= y0 and ys.max() < y1
        np.testing.assert_allclose(
            sorted(g.as_tuple() for g in sample.grasps),
            sorted(g.as_tuple() for o in objects for g in o.grasps),
            atol=1e-3,
        )
        for placed in objects:
            own, others = instances == placed.instance, (instances > 0) & (instances != placed.instance)
            assert placed.grasps
            for grasp in placed.grasps:
                assert own[int(grasp.y), int(grasp.x)], "a grasp centre off its object"
                assert fingers_on_mask(own, [grasp]) == 0.0
                assert not (fill([grasp.corners()]) & others).any(), "a grasp reaches a neighbour"
    again = generate_multi_object(tmp_path / "again", config, scenes=6, object_ids=range(80, 100))
    assert again == summary and digest(tmp_path / "again") == digest(tmp_path / "multi")
    with pytest.raises(ValueError, match="objects_per_scene"):
        generate_multi_object(tmp_path / "too_many", config, scenes=1, object_ids=[1, 2], objects_per_scene=(2, 5))


def test_the_depth_is_a_tilted_sensors_and_the_table_model_recovers_the_heights():
    """The depth is range or depth of a camera tilted up to 35 degrees, noisy, with inpainted holes:
    fitted by :mod:`maskgd.table`, the table comes out flat and each object raised by its height along
    the ray (about 1 / cos 35 = 1.22 times it at most, more at the frame's edge). A sign slip in the
    sensor model, or a plane for the table, fails here."""
    config = SyntheticConfig(images=12, backgrounds=("plain",))
    tables = make_tables(config)
    for index in range(config.images):
        scene = render_scene(config, index, tables)
        raised = table_height(scene.depth)
        table = scene.heights == 0
        assert np.mean(np.abs(raised[table]) < 0.005) > 0.8, f"scene {index}: the table is not flat"
        ratio = np.median(raised[scene.mask]) / np.median(scene.heights[scene.mask])
        assert 0.9 < ratio < 1.5, f"scene {index}: the object raised {ratio:.2f} times its height"


def test_the_sensor_loses_the_height_of_parts_narrower_than_its_window():
    """A structured-light sensor matches its pattern over a window of 5-15 px: a bar 3 px wide (a pen,
    a spectacles' rim) reads as the table, as Cornell's glasses do, while a box keeps its height."""
    heights = np.zeros((480, 640), dtype=np.float32)
    box, bar = np.zeros(heights.shape, dtype=bool), np.zeros(heights.shape, dtype=bool)
    box[200:260, 120:200] = True
    bar[150:350, 400:403] = True
    heights[box | bar] = 0.02
    for seed in range(6):
        raised = table_height(sense_depth(heights, np.random.default_rng(seed)))
        assert np.median(raised[box]) > 0.015
        assert np.median(raised[bar]) < 0.005


def test_the_sensor_often_misses_a_dark_object_and_never_a_bright_one():
    """A black object returns too little of a structured-light pattern: its pixels become holes that
    the inpainting fills with the table around it, as in Cornell's depth of its black flashlight."""
    heights = np.zeros((480, 640), dtype=np.float32)
    box = np.zeros(heights.shape, dtype=bool)
    box[200:260, 280:360] = True
    heights[box] = 0.03
    seen_dark, seen_bright = [], []
    for seed in range(8):
        dark = table_height(sense_depth(heights, np.random.default_rng(seed), dark=box))
        bright = table_height(sense_depth(heights, np.random.default_rng(seed)))
        seen_dark.append(np.median(dark[box]) > 0.02)
        seen_bright.append(np.median(bright[box]) > 0.02)
    assert all(seen_bright)
    assert 1 <= sum(seen_dark) <= 7
