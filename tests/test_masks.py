import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from maskgd.augment import ViewConfig, make_view
from maskgd.data import read_cornell, read_jacquard
from maskgd.data.labelme import read_labelme_mask
from maskgd.data.synthetic import SHAPES, SyntheticConfig, make_tables, render_scene
from maskgd.grasp import Grasp
from maskgd.labeller import LabellerConfig, label_dataset, label_mask, label_quality
from maskgd.masks import central_object_mask, central_square, mask_iou, table_colour_distance, target_mask


def test_labeller_on_synthetic_scenes(synthetic_root):
    dataset = read_cornell(synthetic_root)
    for cues in ({"depth", "background"}, {"depth"}, {"background"}):
        ious, by_colour = [], 0
        for sample in dataset:
            label = label_mask(
                sample.rgb,
                sample.grasps,
                depth=sample.depth if "depth" in cues else None,
                background=sample.background if "background" in cues else None,
            )
            # Where the sensor lost most of the object's height (parts narrower than its window), the
            # labeller labels by colour instead, and says so.
            assert set(label.cues) in (cues | {"grasps"}, cues - {"depth"} | {"grasps"})
            by_colour += "depth" in cues and "depth" not in label.cues
            ious.append(mask_iou(label.mask, sample.mask))
        assert by_colour <= len(dataset) // 6, cues
        # The empty-table image lacks the scene's light, cable, box and floor: alone it is the weaker cue.
        assert np.mean(ious) >= (0.95 if "depth" in cues else 0.85), cues


def test_labeller_on_real_jacquard_scenes(jacquard_root):
    ious = [mask_iou(label_mask(s.rgb, s.grasps, depth=s.depth).mask, s.mask) for s in read_jacquard(jacquard_root)]
    assert np.mean(ious) >= 0.90
    assert np.percentile(ious, 5) >= 0.8


def test_labeller_with_grasps_alone_finds_the_object(synthetic_root):
    sample = read_cornell(synthetic_root)[0]
    label = label_mask(sample.rgb, sample.grasps)
    assert label.cues == ("grasps",)
    assert mask_iou(label.mask, sample.mask) > 0.6


def test_label_dataset_measures_flags_and_prefers_hand_drawn_masks(synthetic_root, tmp_path):
    root = tmp_path / "raw"
    shutil.copytree(synthetic_root, root)
    polygon = [[300, 200], [340, 200], [340, 260], [300, 260]]
    (root / "01" / "pcd0100r.json").write_text(
        json.dumps({"imageHeight": 480, "imageWidth": 640, "shapes": [{"label": "o", "points": polygon}]})
    )
    broken = root / "01" / "pcd0101r.png"
    broken.write_bytes(broken.read_bytes()[:2000])
    labels, skipped = label_dataset(read_cornell(root), tmp_path / "masks", confidence_threshold=0.999)
    by_id = {label.sample_id: label for label in labels}
    assert by_id["0100"].source == "labelme" and not by_id["0100"].flagged
    assert list(skipped) == ["0101"] and "pcd0101r.png" in skipped["0101"]
    assert (tmp_path / "masks" / "0102.png").exists() and not (tmp_path / "masks" / "0101.png").exists()
    quality = label_quality(labels, skipped)
    assert quality["measured"] == len(labels) - 1 and quality["mean_iou"] >= 0.95
    assert quality["sources"] == {"auto": len(labels) - 1, "shipped": 0, "labelme": 1}
    assert quality["flagged"] == sum(label.flagged for label in labels) > 0  # an impossible threshold flags
    assert quality["worst"][0]["iou"] == min(label.iou for label in labels if label.iou is not None)


def test_shipped_policy_uses_the_dataset_masks_and_still_measures(jacquard_root, tmp_path):
    dataset = read_jacquard(jacquard_root)
    dataset.entries = dataset.entries[:3]
    labels, _ = label_dataset(dataset, tmp_path, policy="shipped")
    assert all(label.source == "shipped" and label.iou is not None for label in labels)
    with pytest.raises(ValueError, match="mask policy"):
        label_dataset(dataset, tmp_path, policy="guess")


def test_an_object_grasped_by_one_part_is_labelled_whole():
    # A mug's body is wider than the gripper: its grasps are all on the handle, far from most of it.
    config = SyntheticConfig(images=len(SHAPES), images_per_object=1)
    tables = make_tables(config)
    mug = render_scene(config, SHAPES.index("mug"), tables)
    label = label_mask(mug.rgb, mug.grasps, mug.depth, tables[mug.background_id][0])
    assert mask_iou(label.mask, mug.mask) > 0.95


OUTLINES = Path(__file__).parent / "data" / "cornell_outlines"


def test_automatic_masks_match_outlines_drawn_by_hand_on_official_cornell_frames(cornell_official):
    """Four official frames outlined by hand in LabelMe's format (tests/data/cornell_outlines: a remote,
    a mouse, a raisin box, a black flashlight the depth sensor did not see). With a plane for the table
    the labeller marked half the board (IoU near 0.02); with no fallback to colour where the grasps
    cross little of the depth-led mask, the flashlight's mask was empty."""
    dataset = read_cornell(cornell_official)
    outlined = {path.name.removesuffix("r.json").removeprefix("pcd"): path for path in OUTLINES.glob("*.json")}
    assert len(outlined) == 4
    ious = {}
    for entry in dataset.entries:
        if entry.sample_id in outlined:
            sample = dataset.load(entry)
            label = label_mask(sample.rgb, sample.grasps, sample.depth, sample.background)
            ious[entry.sample_id] = mask_iou(label.mask, read_labelme_mask(outlined[entry.sample_id]))
    assert set(ious) == set(outlined)
    assert min(ious.values()) > 0.8 and np.mean(list(ious.values())) > 0.88, ious


def test_a_mask_that_covers_more_of_the_frame_than_max_area_has_no_confidence():
    """The rule that flags what a plane fitted to an oblique board gave (half the board as the
    object, confidence 0.986): however well mask and cue agree, a mask beyond ``max_area`` is no object."""
    rgb = np.full((120, 160, 3), 200, dtype=np.uint8)
    rgb[40:80, 50:110] = 40  # an eighth of the frame
    depth = np.full((120, 160), 0.7, dtype=np.float32)
    depth[40:80, 50:110] = 0.68
    grasp = Grasp(80.0, 60.0, 0.0, 80.0, 20.0)  # across the object, fingers outside it
    label = label_mask(rgb, [grasp], depth)
    assert 0.11 < label.mask.mean() < 0.14 and label.confidence > 0.9
    assert label_mask(rgb, [grasp], depth, config=LabellerConfig(max_area=0.1)).confidence == 0.0


def test_a_colour_cameras_object_is_found_by_colour_in_the_middle_of_its_view(synthetic_root):
    """Without depth, GrabCut from the view's central square finds the object the frames centre on,
    and nothing of the band around it; the same view gives the same mask again (GrabCut is seeded)."""
    views = [make_view(s.rgb, None, s.mask, s.grasps, ViewConfig()) for s in read_cornell(synthetic_root)]
    masks = [central_object_mask(view.image) for view in views]
    assert np.mean([mask_iou(target_mask(m), view.mask) for m, view in zip(masks, views, strict=True)]) > 0.7
    band = round(0.1 * ViewConfig().size)
    inner = np.zeros(masks[0].shape, dtype=bool)
    inner[band:-band, band:-band] = True
    assert not any((mask & ~inner).any() for mask in masks)
    np.testing.assert_array_equal(central_object_mask(views[0].image), masks[0])


def test_the_tables_colours_start_as_table_inside_the_central_square():
    """A table of two colours (stripes) under a red box: the stripes inside the square are the band's
    colours, so they start as table and the box alone is found; with no colour of its own in the square,
    the square as a whole is GrabCut's probable object, as before the seeding."""
    rng = np.random.default_rng(0)
    image = np.zeros((160, 160, 3), dtype=np.uint8)
    image[:, :] = (200, 190, 170)
    image[::8] = image[1::8] = image[2::8] = (90, 60, 40)  # dark stripes across the whole view
    image = np.clip(image + rng.normal(0, 4, image.shape), 0, 255).astype(np.uint8)
    box = np.zeros((160, 160), dtype=bool)
    box[60:100, 50:110] = True
    image[box] = (200, 30, 30)
    band = ~central_square((160, 160))
    distance, reach = table_colour_distance(image, band)
    table = distance <= reach
    assert not table[box].any() and table[~box].mean() > 0.9
    assert mask_iou(target_mask(central_object_mask(image)), box) > 0.9
    plain = np.full((160, 160, 3), 200, dtype=np.uint8)
    distance, reach = table_colour_distance(plain, band)
    assert (distance <= reach).all()


def test_the_target_is_the_object_nearest_the_middle_of_the_view():
    mask = np.zeros((100, 100), bool)
    mask[5:30, 5:95] = True  # a board at the back: the largest thing in view
    mask[55:62, 40:52] = True  # the object, just off the middle
    target = target_mask(mask)
    assert target.sum() == 7 * 12 and target[58, 45]
    mask[47:53, 47:53] = True  # another on the middle itself wins, whatever its size
    assert target_mask(mask).sum() == 36
    assert not target_mask(np.zeros((100, 100), bool)).any()
