import json
import shutil

import numpy as np
import pytest

from maskgd.data import read_cornell, read_jacquard
from maskgd.data.synthetic import SHAPES, SyntheticConfig, make_tables, render_scene
from maskgd.masks import label_dataset, label_mask, label_quality, mask_iou


def test_labeller_on_synthetic_scenes(synthetic_root):
    dataset = read_cornell(synthetic_root)
    for cues in ({"depth", "background"}, {"depth"}, {"background"}):
        ious = []
        for sample in dataset:
            label = label_mask(
                sample.rgb,
                sample.grasps,
                depth=sample.depth if "depth" in cues else None,
                background=sample.background if "background" in cues else None,
            )
            assert set(label.cues) == cues | {"grasps"}
            ious.append(mask_iou(label.mask, sample.mask))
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
