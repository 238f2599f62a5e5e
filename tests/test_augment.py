import cv2
import numpy as np
import pytest

from maskgd.augment import (
    AugmentConfig,
    ViewConfig,
    augment,
    build_augmenter,
    crop_box,
    grasp_in_frame,
    make_view,
    object_size,
    to_rgd,
    wider_framing,
)
from maskgd.data import read_cornell
from maskgd.data.prepared import MaskChoice, object_size_quantile, prepare_part, read_index, read_view
from maskgd.grasp import Grasp


def depth_inside(mask: np.ndarray, grasp: Grasp) -> float:
    return float(cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 3)[int(grasp.y), int(grasp.x)])


@pytest.fixture(scope="module")
def samples(synthetic_root):
    return list(read_cornell(synthetic_root))


def test_grasps_move_with_the_pixels(samples):
    """A grasp centre well inside the object stays on the augmented object (corners move with the
    pixels), and every grasp keeps its size under rotation and translation."""
    augmenter = build_augmenter(AugmentConfig(flip=True), seed=0)
    checked = 0
    for sample in samples:
        for _ in range(3):
            rgb, depth, mask, grasps = augment(augmenter, sample.rgb, sample.depth, sample.mask, sample.grasps)
            assert len(grasps) == len(sample.grasps) and rgb.shape == sample.rgb.shape and depth.dtype == np.float32
            for before, after in zip(sample.grasps, grasps, strict=True):
                assert after.w == pytest.approx(before.w, rel=1e-4) and after.h == pytest.approx(before.h, rel=1e-4)
                if depth_inside(sample.mask, before) >= 2 and 0 <= after.x < 640 and 0 <= after.y < 480:
                    assert mask[int(after.y), int(after.x)]
                    checked += 1
    assert checked > 50


def test_keypoints_and_pixels_use_the_same_geometry():
    mask = np.zeros((480, 640), bool)
    mask[200:203, 300:303] = True  # a 3x3 blob centred on (301, 201)
    grasp = Grasp(301, 201, 0, 2, 2)
    for seed in range(10):
        augmenter = build_augmenter(AugmentConfig(translate_px=40), seed=seed)
        _, _, moved, (moved_grasp,) = augment(augmenter, np.zeros((480, 640, 3), np.uint8), None, mask, [grasp])
        ys, xs = np.nonzero(moved)
        assert abs(xs.mean() - moved_grasp.x) < 0.8 and abs(ys.mean() - moved_grasp.y) < 0.8


def test_view_crops_at_the_centre_and_drops_grasps_that_leave(samples):
    sample = samples[0]
    assert crop_box((480, 640), 320) == (160, 80, 320)
    assert crop_box((480, 640), None) == (80, 0, 480)
    outside = Grasp(20, 20, 0, 30, 10)  # in the frame, outside the centre crop
    view = make_view(sample.rgb, sample.depth, sample.mask, [*sample.grasps, outside], ViewConfig(crop=320, size=160))
    assert view.image.shape == (160, 160, 3) and view.mask.shape == (160, 160) and view.depth.shape == (160, 160)
    assert len(view.grasps) == len(sample.grasps)
    first = sample.grasps[0]
    assert view.grasps[0].x == pytest.approx((first.x - 160) / 2) and view.grasps[0].w == pytest.approx(first.w / 2)
    assert view.grasps[0].theta == pytest.approx(first.theta)
    assert view.mask[int(view.grasps[0].y), int(view.grasps[0].x)]


def test_a_views_grasps_go_back_to_the_frame_exactly(samples):
    sample = samples[0]
    for crop in (320, (100, 60, 400)):
        view = make_view(sample.rgb, sample.depth, sample.mask, sample.grasps, ViewConfig(crop=crop, size=160))
        box = crop_box(sample.rgb.shape[:2], crop)
        back = [grasp_in_frame(g, box, 160).as_tuple() for g in view.grasps]
        kept = [
            g.as_tuple() for g in sample.grasps if box[0] <= g.x < box[0] + box[2] and box[1] <= g.y < box[1] + box[2]
        ]
        np.testing.assert_allclose(back, kept, atol=1e-9)


def disc(centre: tuple[int, int], radius: int, size: int = 160) -> np.ndarray:
    mask = np.zeros((size, size), np.uint8)
    cv2.circle(mask, centre, radius, 1, -1)
    return mask.astype(bool)


def test_an_object_larger_than_the_training_views_show_is_framed_wider_around_it():
    config = ViewConfig(crop=320, size=160, largest_object=40.0)
    box = (160, 80, 320)  # the centred crop of a 640x480 frame
    big = disc((80, 80), 30)  # size 53: framed 53/40 wider, centred where it lies
    left, top, side = wider_framing(box, big, config, (480, 640))
    assert side == round(320 * object_size(big) / 40)
    assert (left + side / 2, top + side / 2) == pytest.approx((320.5, 240.5), abs=1)
    # Near the frame's edge the square moves inside the frame; it never grows beyond the frame.
    edge = disc((150, 20), 30)
    left, top, side = wider_framing(box, edge, config, (480, 640))
    assert top == 0 and left + side <= 640 and side == round(320 * object_size(edge) / 40)
    assert wider_framing(box, disc((80, 80), 60), config, (480, 640))[2] == 480
    # Small enough, no wider square to be had, or no size learned: the view stays.
    assert wider_framing(box, disc((80, 80), 15), config, (480, 640)) is None
    assert wider_framing((0, 0, 480), big, config, (480, 640)) is None
    assert wider_framing(box, big, ViewConfig(crop=320, size=160), (480, 640)) is None


def test_the_largest_training_objects_size_is_a_quantile_of_the_parts_masks(synthetic_root, tmp_path):
    dataset = read_cornell(synthetic_root)
    prepare_part(dataset, dataset.sample_ids[:5], tmp_path / "train", ViewConfig(), MaskChoice(None, {}), workers=1)
    sizes = [object_size(read_view(tmp_path / "train", r).mask) for r in read_index(tmp_path / "train")]
    assert object_size_quantile(tmp_path / "train", 0.9) == round(float(np.quantile(sizes, 0.9)), 2)
    assert object_size_quantile(tmp_path / "train", 1.0) == round(max(sizes), 2)


def test_rgd_replaces_blue_with_depth(samples):
    sample = samples[0]
    rgd = make_view(
        sample.rgb, sample.depth, sample.mask, sample.grasps, ViewConfig(input="rgd", depth_range_m=(0.5, 1.2))
    )
    rgb = make_view(sample.rgb, sample.depth, sample.mask, sample.grasps, ViewConfig())
    np.testing.assert_array_equal(rgd.image[..., :2], rgb.image[..., :2])
    assert rgd.image[..., 2][rgd.mask].mean() > rgd.image[..., 2][~rgd.mask].mean()  # nearer is brighter
    np.testing.assert_array_equal(
        to_rgd(np.zeros((1, 2, 3), np.uint8), np.array([[0.5, 1.2]]), (0.5, 1.2))[..., 2], [[255, 0]]
    )
    with pytest.raises(ValueError, match="depth"):
        make_view(sample.rgb, None, sample.mask, sample.grasps, ViewConfig(input="rgd"))


def test_prepare_part_writes_training_ready_views(synthetic_root, tmp_path):
    dataset = read_cornell(synthetic_root)
    ids = dataset.sample_ids[:4] + ["9999"]
    report = prepare_part(
        dataset,
        ids,
        tmp_path / "train",
        ViewConfig(),
        MaskChoice(None, {}),
        copies=3,
        augment_config=AugmentConfig(),
        seed=1,
        workers=2,
    )
    assert report["samples"] == 4 and report["views"] == 12 and list(report["skipped"]) == ["9999"]
    records = read_index(tmp_path / "train")
    assert [r.key for r in records[:3]] == ["0100", "0100_a1", "0100_a2"]
    view = read_view(tmp_path / "train", records[1])
    assert view.image.shape == (160, 160, 3) and view.grasps and view.depth is not None
    again = prepare_part(
        dataset,
        ids,
        tmp_path / "again",
        ViewConfig(),
        MaskChoice(None, {}),
        copies=3,
        augment_config=AugmentConfig(),
        seed=1,
        workers=1,
    )
    assert again["views"] == 12
    for record in records:
        assert (tmp_path / "train/images" / f"{record.key}.png").read_bytes() == (
            tmp_path / "again/images" / f"{record.key}.png"
        ).read_bytes()
