import shutil

import cv2
import numpy as np
import pytest

from maskgd.data import DatasetError, read_jacquard
from maskgd.data.jacquard import read_jacquard_grasps
from maskgd.grasp import Grasp, as_array, corners_from_array


def fingers_on_mask(mask: np.ndarray, grasps: list[Grasp]) -> float:
    """Fraction of finger positions (the middles of the jaw sides p1-p2 and p3-p0) on the object."""
    corners = corners_from_array(as_array(grasps))
    fingers = np.concatenate([(corners[:, 1] + corners[:, 2]) / 2, (corners[:, 3] + corners[:, 0]) / 2])
    x = np.clip(np.round(fingers[:, 0]).astype(int), 0, mask.shape[1] - 1)
    y = np.clip(np.round(fingers[:, 1]).astype(int), 0, mask.shape[0] - 1)
    return float(mask[y, x].mean())


def test_every_real_scene_is_read(jacquard_root):
    dataset = read_jacquard(jacquard_root)
    assert len(dataset) == 28 and dataset.skipped == []
    assert len({e.object_id for e in dataset.entries}) == 6
    lines = sum(len(p.read_text().split()) for p in jacquard_root.rglob("*_grasps.txt"))
    assert dataset.summary()["positive_rectangles"] + dataset.dropped_rectangles == lines == 3407
    sample = dataset[0]
    assert sample.rgb.shape == (1024, 1024, 3) and sample.mask.shape == (1024, 1024)
    assert sample.depth.dtype == np.float32 and 1.0 < float(np.median(sample.depth)) < 2.0
    assert sample.sample_id == "0_1a9fa4c269cfcc1b738e43095496b061"
    assert sample.object_id == "1a9fa4c269cfcc1b738e43095496b061"


def test_grasps_sit_on_the_object(jacquard_root):
    """Every real grasp closes across the object. Its centre is on the mask for 85% of them: the
    rest grasp two parts at once (two legs of a figure, both sides of a frame), so the centre falls
    in the gap between them, still inside the object's convex hull."""
    on_mask, in_hull, crossing = [], [], []
    for sample in read_jacquard(jacquard_root):
        mask = sample.mask.astype(np.uint8)
        hull = np.zeros_like(mask)
        cv2.fillPoly(hull, [cv2.convexHull(cv2.findNonZero(mask))], 1)
        for grasp in sample.grasps:
            x, y = int(round(grasp.x)), int(round(grasp.y))
            on_mask.append(sample.mask[y, x])
            in_hull.append(hull[y, x])
            p0, p1, p2, p3 = grasp.corners()
            line = (p0 + p3) / 2 + np.linspace(0, 1, 50)[:, None] * ((p1 + p2) / 2 - (p0 + p3) / 2)
            xs, ys = np.clip(np.round(line).astype(int), 0, 1023).T
            crossing.append(sample.mask[ys, xs].any())
    assert np.mean(crossing) >= 0.99
    assert np.mean(in_hull) >= 0.99
    assert np.mean(on_mask) >= 0.8


def test_angle_convention_puts_the_fingers_beside_the_object(jacquard_root):
    """The reader negates Jacquard's theta. With it, the fingers land off the object; read as
    given (mirrored), they land on it far more often. This is what fixes the sign."""
    ours, mirrored = [], []
    for sample in read_jacquard(jacquard_root):
        ours.append(fingers_on_mask(sample.mask, sample.grasps))
        flipped = [Grasp(g.x, g.y, -g.theta, g.w, g.h) for g in sample.grasps]
        mirrored.append(fingers_on_mask(sample.mask, flipped))
    assert np.mean(ours) < 0.2
    assert np.mean(mirrored) > np.mean(ours) + 0.15


def test_bad_grasp_lines_name_the_file(jacquard_root, tmp_path):
    scene = next(jacquard_root.rglob("*_RGB.png"))
    for path in scene.parent.glob(scene.name.replace("_RGB.png", "_*")):
        shutil.copy2(path, tmp_path / path.name)
    grasp_file = next(tmp_path.glob("*_grasps.txt"))
    grasp_file.write_text("10;20;30;40\n")
    with pytest.raises(DatasetError, match=f"{grasp_file.name}: line 1"):
        read_jacquard_grasps(grasp_file)
    dataset = read_jacquard(tmp_path)
    assert len(dataset) == 0 and grasp_file.name in dataset.skipped[0].reason
    grasp_file.write_text("10;20;30;nan;10\n100;100;0;20;10\n")
    grasps, dropped = read_jacquard_grasps(grasp_file)
    assert (len(grasps), dropped) == (1, 1)
